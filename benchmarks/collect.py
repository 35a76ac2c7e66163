"""Collection throughput: transitions/s of `dcbf collect`'s code path, the baseline commit and this tree, 1 and 2 workers.

Collects the same seeded episodes (lobby, expert + il, nominal + teacher rollouts by default:
the issue-22 profile) into temporary folders, each run in its own Python process:

- ``baseline_1``, ``baseline_2`` (the baseline): the code of ``--baseline`` (default dd8e449, the
  commit before the throughput work), checked out into a temporary ``git worktree`` and run with
  its own PYTHONPATH, with 1 worker (in the process) and 2 (Ray actors);
- ``new_1``, ``new_2``: this tree on the same episodes (``CollectConfig.rest_stop_s = None``: the
  baseline has no at-rest ending, so both collect exactly the same transitions);
- ``new_1_at_rest``: this tree with the default at-rest ending (3 s), which collects fewer,
  more useful transitions from the same trials: its rate, and the share of steps it drops.

Runs alternate between the two trees (baseline, new, ``--rounds`` times with one worker, the best
of each reported with every round beside it; then baseline and new with two) so a change in the
machine's load hits both alike. Rates are steady-state. One worker: ``collect``'s loop
(``CollectRunner.run`` and the store's writer, buffered as ``collect`` buffers it where the tree
can) timed after one warm-up episode per source, with the process's CPU time per transition
beside the wall rate (CPU time is what a loaded machine does not move). Two workers:
``collect(workers=2)``, ``CollectReport.steady_transitions_per_s`` (after every worker committed
its first episode, so world construction, Ray start-up and compiled code loading are excluded),
with the start-up time and the rate including it beside it. The load average is printed too: on
a shared machine it moves the wall-clock numbers more than anything.

Reported: transitions/s of each, speed-ups per worker count, the 2-worker scaling, the projected
wall time for the published 1.5 M transitions per scene at 1 and 2 workers, and per idle core
from the CPU time (what one worker on an unloaded core would take).

    python benchmarks/collect.py [--scene lobby] [--nominal expert,il] [--episodes 3] [--time-limit 20] [--rounds 3] [--baseline dd8e449]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path

import baseline_tree  # benchmarks/, the script's own folder
from baseline_tree import BASELINE, ROOT

PUBLISHED_TRANSITIONS = 1_500_000


def _config(spec: dict):
    from teacher_drake.dataset.collect import CollectConfig
    from teacher_drake.world.simulation import WorldConfig

    kwargs = dict(scene=spec["scene"], nominals=tuple(spec["nominals"]), rollouts=tuple(spec["rollouts"]), episodes=spec["episodes"],
                  seed=spec["seed"], world=WorldConfig(time_limit_s=spec["time_limit_s"]))
    if "rest_stop_s" in {f.name for f in dataclasses.fields(CollectConfig)}:  # absent before the at-rest ending
        kwargs["rest_stop_s"] = spec["rest_stop_s"]
    return CollectConfig(**kwargs)


def measure_one_worker(spec: dict) -> dict:
    """``collect``'s one-worker loop (``CollectRunner.run`` + the store's writer) after one warm-up episode per source:
    wall rate and CPU time per transition (process CPU, the renderer's threads included: robust to a loaded machine)."""
    import inspect

    from teacher_drake.dataset.collect import CollectRunner, dataset_meta
    from teacher_drake.dataset.store import DatasetWriter

    config = _config(spec)
    runner = CollectRunner(config)
    jobs = config.jobs()
    warm = len(config.sources)
    for job in jobs[:warm]:  # world caches, compiled code, the planner's map
        runner.run(job)
    buffered = "commit_s" in inspect.signature(DatasetWriter.open).parameters  # collect's buffered commits, where they exist
    with tempfile.TemporaryDirectory() as tmp:
        writer = DatasetWriter.open(Path(tmp) / "data", dataset_meta(config, runner), **({"commit_s": 10.0} if buffered else {}))
        rows, wall, cpu = 0, time.perf_counter(), time.process_time()
        for job in jobs[warm:]:
            _, episode = runner.run(job)
            writer.append_episode(episode)
            rows += episode.n_steps
        writer.close()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return {"workers": 1, "episodes": len(jobs) - warm, "transitions": rows, "time_s": wall, "transitions_per_s": rows / wall,
            "cpu_ms_per_transition": 1e3 * cpu / rows, "load_average": os.getloadavg()}


def measure(spec: dict) -> dict:
    """One collection run with the ``teacher_drake`` on this process's path (the baseline's or this tree's)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    from teacher_drake.dataset.collect import collect

    torch.set_num_threads(1)
    if spec["workers"] == 1:
        return measure_one_worker(spec)
    with tempfile.TemporaryDirectory() as tmp:
        report = collect(_config(spec), Path(tmp) / "data", workers=spec["workers"], quiet=True)
    return {
        "workers": spec["workers"], "episodes": report.episodes, "transitions": report.transitions, "time_s": report.time_s,
        "startup_s": report.startup_s, "transitions_per_s_incl_startup": report.transitions_per_s,
        "transitions_per_s": report.steady_transitions_per_s, "intervention_rate": report.intervention_rate, "infeasible": report.infeasible,
        "load_average": os.getloadavg(),
    }


def run_in(tree: Path, spec: dict) -> dict:
    """``measure(spec)`` in a fresh process whose ``teacher_drake`` is ``tree``'s."""
    return baseline_tree.run_in(__file__, tree, spec)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="lobby")
    parser.add_argument("--nominal", default="expert,il")
    parser.add_argument("--episodes", type=int, default=3, help="episodes per (nominal, rollout) source, >= 2 (the first of each source warms up)")
    parser.add_argument("--time-limit", type=float, default=20.0, help="episode time limit, s (shorter than 50 s keeps the run short)")
    parser.add_argument("--seed", type=int, default=900)
    parser.add_argument("--baseline", default=BASELINE, help="the commit measured as the baseline (default dd8e449)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating baseline/new one-worker runs; the best of each is reported")
    parser.add_argument("--measure", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.episodes < 2:
        parser.error("--episodes must be >= 2: the first episode of each source warms the caches up and is not timed")
    if args.measure is not None:
        print(json.dumps(measure(json.loads(args.measure))))
        return
    spec = {"scene": args.scene, "nominals": args.nominal.split(","), "rollouts": ["nominal", "teacher"], "episodes": args.episodes,
            "seed": args.seed, "time_limit_s": args.time_limit, "rest_stop_s": None}
    commit = baseline_tree.head_commit()
    results = {}
    with baseline_tree.baseline_worktree(args.baseline) as base:
        rounds: dict[str, list] = {"baseline_1": [], "new_1": []}
        for _ in range(args.rounds):  # one worker: best of the rounds (the machine's load moves single runs)
            rounds["baseline_1"].append(run_in(base, {**spec, "workers": 1}))
            rounds["new_1"].append(run_in(ROOT, {**spec, "workers": 1}))
        for key, runs in rounds.items():
            results[key] = {**min(runs, key=lambda r: r["cpu_ms_per_transition"]), "transitions_per_s": max(r["transitions_per_s"] for r in runs),
                            "rounds": [(r["transitions_per_s"], r["cpu_ms_per_transition"]) for r in runs]}
        results["baseline_2"] = run_in(base, {**spec, "workers": 2})
        results["new_2"] = run_in(ROOT, {**spec, "workers": 2})
    results["new_1_at_rest"] = run_in(ROOT, {**spec, "workers": 1, "rest_stop_s": 3.0})
    rate = {k: v["transitions_per_s"] for k, v in results.items()}
    cpu = {k: v["cpu_ms_per_transition"] for k, v in results.items() if "cpu_ms_per_transition" in v}
    hours = {k: PUBLISHED_TRANSITIONS / r / 3600 if r else None for k, r in rate.items()}
    summary = {
        "scene": args.scene, "nominals": args.nominal, "episodes_per_source": args.episodes, "time_limit_s": args.time_limit,
        "baseline_commit": args.baseline, "new_commit": commit, "cpu_count": os.cpu_count(), "results": results,
        "speedup_1_worker": rate["new_1"] / rate["baseline_1"], "speedup_2_workers": rate["new_2"] / rate["baseline_2"],
        "cpu_ms_per_transition": cpu, "speedup_cpu_1_worker": cpu["baseline_1"] / cpu["new_1"],
        "scaling_2_workers": {"baseline": rate["baseline_2"] / rate["baseline_1"], "new": rate["new_2"] / rate["new_1"]},
        "at_rest_dropped_share": 1.0 - results["new_1_at_rest"]["transitions"] / results["new_1"]["transitions"],
        "projected_hours_1_5M": hours,
        "projected_hours_1_5M_per_idle_core": {k: PUBLISHED_TRANSITIONS * c / 3.6e6 for k, c in cpu.items()},
    }
    print(json.dumps(summary, indent=2))
    print(
        f"collect {args.scene} ({args.nominal}, both rollouts), baseline {args.baseline} -> {commit}: 1 worker {rate['baseline_1']:.0f} -> "
        f"{rate['new_1']:.0f} transitions/s (x{summary['speedup_1_worker']:.2f}; CPU {cpu['baseline_1']:.2f} -> {cpu['new_1']:.2f} ms per transition, "
        f"x{summary['speedup_cpu_1_worker']:.2f}), 2 workers {rate['baseline_2']:.0f} -> {rate['new_2']:.0f}/s "
        f"(x{summary['speedup_2_workers']:.2f}); 1.5 M transitions per scene at 2 workers: {hours['baseline_2']:.1f} h -> {hours['new_2']:.1f} h; "
        f"the at-rest ending drops {100 * summary['at_rest_dropped_share']:.0f} % of these steps ({rate['new_1_at_rest']:.0f}/s)"
    )


if __name__ == "__main__":
    main()
