"""Check the teacher's barriers and QP: symbolic printout, finite differences, reference solver, closed loop.

Prints CasADi's symbolic h, Lf h and Lg h of the DP-CBF (x_0..x_3 = px, py, psi, v;
p_o, v_o the obstacle's position and velocity; r the combined radius), then, on a
seeded random set of states including the singular ones (robot at rest by a static
obstacle, inside R_s, on top of the obstacle):

  - every symbolic derivative (dh/dx, Lf h, Lg h of both barriers, sigma_h, h~)
    against fourth-order central finite differences of the barrier value;
  - finiteness and continuity at the singular states;
  - the exact batched CBF-QP against Clarabel (feasibility flags, optimum, row violation);
  - closed-loop invariance: the exact unicycle under the CBF-QP among constant-velocity
    obstacles keeps h >= -tolerance while the QP is feasible.

Exits 1 if any check fails (also with --json), 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import sys

HELP = "check barrier derivatives, the CBF-QP and closed-loop invariance; print the symbolic barrier"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=0, help="random seed of the test states (default 0)")
    parser.add_argument("--samples", type=int, default=2000, help="random states per derivative check (default 2000)")
    parser.add_argument("--codegen", metavar="DIR", help="also write the barriers' generated C code into DIR")
    parser.add_argument("--json", action="store_true", help="print the results as JSON only")
    parser.add_argument("--quiet", action="store_true", help="print only the table (or the JSON)")


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from teacher_drake.cbf import barriers, compiled, verification

    if args.samples < 1:
        print(f"dcbf verify-barrier: error: --samples must be >= 1, got {args.samples}", file=sys.stderr)
        return 2
    report = verification.verify(seed=args.seed, samples=args.samples)
    written = []
    if args.codegen:
        out = Path(args.codegen)
        out.mkdir(parents=True, exist_ok=True)
        for fn in (barriers.dpcbf_function(), barriers.human_function()):
            path = out / f"{fn.name()}.c"
            path.write_text(compiled.c_source(fn))
            written.append(str(path))
    if args.json:
        extra = {"seed": args.seed, "samples": args.samples, "codegen": written, "symbolic": verification.symbolic_printout()}
        print(json.dumps({**report.as_dict(), **extra}, indent=2))
        return 0 if report.passed else 1
    if not args.quiet:
        for name, text in verification.symbolic_printout().items():
            print(f"{name} =\n  {text}\n")
        for path in written:
            print(f"wrote {path}")
    width = max(len(c.name) for c in report.checks)
    print(f"{'check':<{width}}  {'samples':>7}  {'max error':>10}  {'tolerance':>9}  result")
    for c in report.checks:
        print(f"{c.name:<{width}}  {c.samples:>7}  {c.max_error:>10.3e}  {c.tolerance:>9.1e}  {'ok' if c.passed else 'FAIL'}")
    print("all checks passed" if report.passed else "SOME CHECKS FAILED")
    return 0 if report.passed else 1
