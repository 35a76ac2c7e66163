"""Every nominal policy with filter none and with the teacher, over a fixed trial set per built-in scene.

Baseline (what the numbers are compared with): the published evaluation, where the
unfiltered nominal policies reach SR 31-65 % with 15-31 % human collisions, and the
privileged filter raises the averages from SR 48.9 % to 76.8 % and CFR 53.0 % to 91.5 %.
Here the expected pattern is: unfiltered policies reach goals often and hit the human
often; with the teacher, CFR and the margin m rise for every policy.

Policies: expert, forward, il, rl and vint:MODEL with --vint. il and rl resolve as
``dcbf eval`` resolves them (``nominal.registry``): runs/nominal/{il,rl}-<scene>.pt when
trained there, else the policy shipped with the package for a built-in scene, so a
fresh clone runs without training. With --train, a policy that resolves to nothing
(a scene of your own) is trained first: IL at its default budget, RL for --rl-steps
agent steps; without it, it is skipped. The JSON names each pair's policy file and hash.

  python benchmarks/nominal.py            # 20 trials per scene and filter, seed 0
  python benchmarks/nominal.py --quick    # 6 trials

Prints the results as JSON (metrics per scene, policy and filter), the markdown table on
stderr, then a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import replace

import numpy as np

from dcbf.evaluation.closed_loop import evaluate, markdown_table, write_json
from teacher_drake.nominal.files import default_path
from teacher_drake.nominal.il import ILConfig, train_il
from teacher_drake.nominal.registry import policy_file
from teacher_drake.nominal.rl import RLConfig, train_rl
from teacher_drake.world.scene import builtin_scenes

_log = logging.getLogger("benchmarks.nominal")


def trained_nominals(scene: str, *, train: bool, rl_steps: int, quiet: bool) -> list[str]:
    """'il' and 'rl' for the scene: the file each resolves to (runs/ or shipped), else trained into runs/ when ``train``, else skipped (logged)."""
    names = []
    for kind in ("il", "rl"):
        try:
            _log.info("%s: %s is %s", scene, kind, policy_file(kind, scene))
        except ValueError as err:
            if not train:
                _log.warning("%s: skipping %s (--train trains it): %s", scene, kind, err)
                continue
            path = default_path(kind, scene)
            start = time.perf_counter()
            if kind == "il":
                train_il(scene, path, ILConfig(), quiet=quiet)
            else:
                train_rl(scene, path, replace(RLConfig(), timesteps=rl_steps), quiet=quiet)
            _log.info("%s: trained %s in %.0f s -> %s", scene, kind, time.perf_counter() - start, path)
        names.append(kind)
    return names


def summary(results) -> str:
    """One line: mean SR/CFR/D/m unfiltered vs with the teacher, and for how many policies CFR and m rose."""
    pairs = {}
    for r in results:
        pairs.setdefault((r.scene, r.nominal), {})[r.filter] = r.metrics
    none = [p["none"] for p in pairs.values()]
    teacher = [p["teacher"] for p in pairs.values()]

    def mean(rows, key):
        return float(np.mean([m[key] for m in rows]))

    rose = sum(p["teacher"]["CFR"] > p["none"]["CFR"] and p["teacher"]["margin_m"] > p["none"]["margin_m"] for p in pairs.values())
    return (
        f"nominal: {len(pairs)} (scene, policy) pairs, {results[0].trials} trials each, seed {results[0].seed} | "
        f"none: SR {100 * mean(none, 'SR'):.1f}% CFR {100 * mean(none, 'CFR'):.1f}% D {100 * mean(none, 'D'):.1f}% m {mean(none, 'margin_m'):.2f} m | "
        f"teacher: SR {100 * mean(teacher, 'SR'):.1f}% CFR {100 * mean(teacher, 'CFR'):.1f}% D {100 * mean(teacher, 'D'):.1f}% m {mean(teacher, 'margin_m'):.2f} m | "
        f"CFR and m rose for {rose}/{len(pairs)} (published: SR 48.9->76.8%, CFR 53.0->91.5%)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="6 trials per scene")
    parser.add_argument("--train", action="store_true", help="train il/rl where neither runs/nominal/ nor the package has one (default: skip them)")
    parser.add_argument("--scenes", default=",".join(builtin_scenes()), help="comma-separated scenes (default: every built-in)")
    parser.add_argument("--trials", type=int, default=None, help="trials per scene and filter (default 20, quick 6)")
    parser.add_argument("--seed", type=int, default=0, help="trial seed (default 0)")
    parser.add_argument("--workers", type=int, default=None, help="episode workers (default: all cores)")
    parser.add_argument("--rl-steps", type=int, default=RLConfig().timesteps, help=f"agent steps for RL policies trained here (default {RLConfig().timesteps})")
    parser.add_argument("--vint", default=None, help="also evaluate this ViNT-style model (TorchScript or .onnx)")
    parser.add_argument("--json", default=None, help="also write the full results (per trial) here")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    trials = args.trials if args.trials is not None else 6 if args.quick else 20
    start = time.perf_counter()
    results = []
    for scene in [s for s in args.scenes.split(",") if s]:
        nominals = ["expert", "forward", *trained_nominals(scene, train=args.train, rl_steps=args.rl_steps, quiet=True)]
        if args.vint:
            nominals.append(f"vint:{args.vint}")
        results += evaluate(scene, nominals, ["none", "teacher"], trials=trials, seed=args.seed, num_workers=args.workers, quiet=True)
    if args.json:
        write_json(results, args.json)
    print(json.dumps([{k: v for k, v in r.to_json().items() if k != "per_trial"} for r in results], indent=1))
    print(markdown_table(results), file=sys.stderr)
    print(f"{summary(results)} | {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
