"""Evaluation throughput: control steps/s and CPU ms per step of `dcbf eval`'s episodes, the baseline commit and this tree.

Runs the same (nominal, filter, trial) episodes with ``closed_loop.TrialRunner`` (what ``evaluate``
runs per worker; scene loading, world construction and a warm-up episode per pair excluded), in
the order ``evaluate`` now runs them (trial-major), each tree in its own process, alternating
(baseline, new, baseline, new): wall steps/s and process CPU time per control step (the renderer's
threads included; on a loaded machine CPU time moves less than wall time). The outcomes of every
episode must agree between the trees. Baseline: ``--baseline`` (default dd8e449) checked out into a
temporary ``git worktree`` and run with its own PYTHONPATH.

    python benchmarks/evaluate.py [--scene lobby] [--nominals il,forward,expert] [--filters none,teacher] [--trials 3] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import baseline_tree  # benchmarks/, the script's own folder
from baseline_tree import BASELINE, ROOT


def measure(spec: dict) -> dict:
    """Steps/s and CPU ms per step of the episodes in ``spec`` with the ``teacher_drake`` on this process's path."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    from dcbf.evaluation.closed_loop import TrialRunner
    from teacher_drake.seeds import eval_trial_seed
    from teacher_drake.world.scenarios import sample_trials

    torch.set_num_threads(1)
    runner = TrialRunner(spec["scene"])
    pairs = [(n, f) for n in spec["nominals"] for f in spec["filters"]]
    warm = sample_trials(spec["scene"], eval_trial_seed(spec["seed"] + 1), 1)[0]
    for n, f in pairs:  # policies, filters, compiled code
        runner.run(n, f, warm)
    trials = sample_trials(spec["scene"], eval_trial_seed(spec["seed"]), spec["trials"])
    steps, outcomes = 0, []
    wall, cpu = time.perf_counter(), time.process_time()
    for trial in trials:
        for n, f in pairs:
            result = runner.run(n, f, trial)[3]
            steps += len(result.u_nom)
            outcomes.append(result.outcome)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return {"episodes": len(outcomes), "steps": steps, "steps_per_s": steps / wall, "cpu_ms_per_step": 1e3 * cpu / steps,
            "outcomes": outcomes, "load_average": os.getloadavg()}


def run_in(tree: Path, spec: dict) -> dict:
    """``measure(spec)`` in a fresh process whose ``teacher_drake`` is ``tree``'s."""
    return baseline_tree.run_in(__file__, tree, spec)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="lobby")
    parser.add_argument("--nominals", default="il,forward,expert")
    parser.add_argument("--filters", default="none,teacher")
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rounds", type=int, default=2, help="baseline/new alternations")
    parser.add_argument("--baseline", default=BASELINE, help="the commit measured as the baseline (default dd8e449)")
    parser.add_argument("--measure", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure is not None:
        print(json.dumps(measure(json.loads(args.measure))))
        return
    spec = {"scene": args.scene, "nominals": args.nominals.split(","), "filters": args.filters.split(","), "trials": args.trials, "seed": args.seed}
    commit = baseline_tree.head_commit()
    runs: dict[str, list] = {"baseline": [], "new": []}
    with baseline_tree.baseline_worktree(args.baseline) as base:
        for _ in range(args.rounds):
            runs["baseline"].append(run_in(base, spec))
            runs["new"].append(run_in(ROOT, spec))
    same = all(r["outcomes"] == runs["baseline"][0]["outcomes"] for r in runs["baseline"] + runs["new"])
    best = {k: {"steps_per_s": max(r["steps_per_s"] for r in v), "cpu_ms_per_step": min(r["cpu_ms_per_step"] for r in v)} for k, v in runs.items()}
    summary = {"scene": args.scene, "baseline_commit": args.baseline, "new_commit": commit, "runs": runs, "best": best, "same_outcomes": same,
               "speedup_wall": best["new"]["steps_per_s"] / best["baseline"]["steps_per_s"],
               "speedup_cpu": best["baseline"]["cpu_ms_per_step"] / best["new"]["cpu_ms_per_step"]}
    print(json.dumps(summary, indent=2))
    b, n = best["baseline"], best["new"]
    print(f"evaluate {args.scene} ({args.nominals} x {args.filters}, {args.trials} trials), baseline {args.baseline} -> {commit}, best of {args.rounds}: "
          f"{b['steps_per_s']:.0f} -> {n['steps_per_s']:.0f} steps/s (x{summary['speedup_wall']:.2f}), CPU {b['cpu_ms_per_step']:.2f} -> "
          f"{n['cpu_ms_per_step']:.2f} ms per step (x{summary['speedup_cpu']:.2f}); same outcomes: {same}")


if __name__ == "__main__":
    main()
