"""Collection throughput: transitions/s with rendering, teacher labelling and the store, on 1 and 2 workers.

Collects the same seeded episodes (``dcbf collect``'s code path, into a temporary folder)
three ways and prints JSON, then a one-line summary:

- ``bare`` (baseline): the same episodes through ``episode.run_episode`` with the nominal
  policy alone, no teacher, no store, one worker: what labelling and storing add;
- ``collect_1``: ``dataset.collect.collect(workers=1)``, in this process;
- ``collect_2``: ``collect(workers=2)``, two Ray actors.

Rates are steady-state (``CollectReport.steady_transitions_per_s``: after every worker committed
its first episode, so world construction, Ray start-up and compiled-code loading are excluded);
the start-up time and the rate including it are reported beside them. The machine's load
average is printed too: on a shared machine it moves the numbers more than anything else.

Reported: transitions/s of each, the 2-worker scaling ratio, and the projected wall time for
the published 1.5 M transitions per scene at the 2-worker rate.

    python benchmarks/collect.py [--scene lobby] [--nominal expert,forward] [--episodes 4] [--time-limit 20]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

from teacher_drake.dataset.collect import CollectConfig, CollectRunner, collect  # noqa: E402
from teacher_drake.world.simulation import WorldConfig  # noqa: E402

PUBLISHED_TRANSITIONS = 1_500_000


def bare(config: CollectConfig) -> dict[str, float]:
    """The nominal policies alone over the same trials (one warm-up episode excluded)."""
    from teacher_drake.world.episode import run_episode
    from teacher_drake.world.scenarios import sample_trial
    from teacher_drake.seeds import collect_trial_seed

    runner = CollectRunner(config)
    jobs = config.jobs()
    runner.run(jobs[0])  # warm caches (planner map, compiled teacher) as collect's first episode does
    steps, started = 0, time.perf_counter()
    for index, nominal, _ in jobs[1:]:
        trial = sample_trial(runner.world.scene, collect_trial_seed(config.seed), index, config.world.limits)
        steps += len(run_episode(runner.world, trial, runner.nominal(nominal)).u_nom)
    elapsed = time.perf_counter() - started
    return {"transitions": steps, "time_s": elapsed, "transitions_per_s": steps / elapsed}


def timed_collect(config: CollectConfig, workers: int) -> dict[str, float]:
    """``collect`` into a fresh folder; the steady rate skips each worker's first episode (start-up)."""
    with tempfile.TemporaryDirectory() as tmp:
        report = collect(config, Path(tmp) / "data", workers=workers, quiet=True)
    return {
        "workers": workers, "episodes": report.episodes, "transitions": report.transitions, "time_s": report.time_s,
        "startup_s": report.startup_s, "transitions_per_s_incl_startup": report.transitions_per_s,
        "transitions_per_s": report.steady_transitions_per_s, "intervention_rate": report.intervention_rate, "infeasible": report.infeasible,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="lobby")
    parser.add_argument("--nominal", default="expert,forward")
    parser.add_argument("--episodes", type=int, default=4, help="episodes per (nominal, rollout) source")
    parser.add_argument("--time-limit", type=float, default=20.0, help="episode time limit, s (shorter than 50 s keeps the run short)")
    parser.add_argument("--seed", type=int, default=900)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = CollectConfig(scene=args.scene, nominals=tuple(args.nominal.split(",")), episodes=args.episodes, seed=args.seed,
                           world=WorldConfig(time_limit_s=args.time_limit))
    results = {"bare": bare(config), "collect_1": timed_collect(config, 1), "collect_2": timed_collect(config, 2)}
    one, two = results["collect_1"]["transitions_per_s"], results["collect_2"]["transitions_per_s"]
    summary = {
        "scene": args.scene, "nominals": args.nominal, "cpu_count": os.cpu_count(), "results": results,
        "scaling_2_workers": two / one if one else 0.0,
        "labelling_and_store_overhead": results["bare"]["transitions_per_s"] / one - 1.0 if one else 0.0,
        "projected_hours_1_5M_2_workers": PUBLISHED_TRANSITIONS / two / 3600 if two else None,
        "load_average": os.getloadavg(),
    }
    print(json.dumps(summary, indent=2))
    print(
        f"collect {args.scene}: 1 worker {one:.0f} transitions/s, 2 workers {two:.0f}/s (x{summary['scaling_2_workers']:.2f}); "
        f"bare rollouts {results['bare']['transitions_per_s']:.0f}/s; 1.5 M transitions at 2 workers: "
        f"{summary['projected_hours_1_5M_2_workers']:.1f} h"
    )


if __name__ == "__main__":
    main()
