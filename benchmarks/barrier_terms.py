"""Rows per second of ``dpcbf_terms`` / ``human_terms`` (compiled C, OpenMP over the available cores),
against CasADi's own virtual machine mapped over the same threads (``Function.map(n, 'thread', k)``),
in the same run. Prints JSON, then a one-line summary.

    python benchmarks/barrier_terms.py           # 1e6 rows
    python benchmarks/barrier_terms.py --quick   # 1e5 rows
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def _rate(fn, n: int, repeats: int = 3) -> float:
    fn()  # first use compiles (or loads the cache) outside the timing
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return n / best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="short run")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    from teacher_drake.cbf.barriers import DPCBFParams, dpcbf_terms, human_terms
    from teacher_drake.cbf.verification import random_states

    n = 100_000 if args.quick else 1_000_000
    s = random_states(np.random.default_rng(args.seed), n, DPCBFParams())
    x, p, v, r = s["x"], s["p_o"], s["v_o"], s["r"]
    result = {"rows": n, "threads": len(os.sched_getaffinity(0))}
    for label, call in (
        ("dpcbf_terms", lambda backend: dpcbf_terms(x, p, v, r, backend=backend)),
        ("human_terms", lambda backend: human_terms(x, p, v, r, 0.3, 0.1, 1.0, backend=backend)),
    ):
        result[f"{label}_rows_per_s"] = _rate(lambda: call("c"), n)
        result[f"{label}_casadi_vm_rows_per_s"] = _rate(lambda: call("casadi"), n, repeats=1)
    print(json.dumps(result, indent=2))
    print(
        f"{n} rows on {result['threads']} threads: dpcbf_terms {result['dpcbf_terms_rows_per_s']:.3g} rows/s "
        f"(CasADi VM {result['dpcbf_terms_casadi_vm_rows_per_s']:.3g}), human_terms {result['human_terms_rows_per_s']:.3g} rows/s "
        f"(CasADi VM {result['human_terms_casadi_vm_rows_per_s']:.3g})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
