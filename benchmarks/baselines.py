"""Per-step latency of the visual-CBF baselines against the teacher (and the student runtime), one core;
with --eval, their closed-loop rows on the three built-in scenes.

Latency: the expert drives seeded trials of a scene with the teacher filtering (so the
episodes are realistic and collision-poor); every observation and nominal command is
kept, then each filter is replayed open-loop over the same steps and its
``filter(obs, u_nom)`` call timed (median, p90, max in ms):

- ``teacher`` (baseline, always measured): the privileged DP-CBF teacher;
- ``safer-splat``: ellipse-primitive second-order CBF-QP (``teacher_drake.baselines.safer_splat``);
- ``nerf-cbf``: sampled commands, one depth render per tested candidate
  (``teacher_drake.baselines.nerf_cbf``);
- ``student`` (when ``student_edge.runtime`` and the untrained export exist): the robot-side
  ``student_edge.runtime.SafetyFilter.step`` on an untrained export of the default student
  (one frame in, command out, onnxruntime on one thread): the latency of the deployed filter.

    python benchmarks/baselines.py                  # latency, lobby, 2 trials
    python benchmarks/baselines.py --eval --trials 20   # + dcbf eval rows: expert (and il) x none/teacher/safer-splat/nerf-cbf

Prints JSON, then a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

FILTERS = ("teacher", "safer-splat", "nerf-cbf")
EVAL_FILTERS = ("none", "teacher", "safer-splat", "nerf-cbf")


def record_steps(scene: str, trials: int, seed: int, max_steps: int):
    """(world, [(trial, [(obs, u_nom), ...]), ...]): expert + teacher episodes of ``scene``, every step kept."""
    from dcbf.evaluation.filters import make_filter
    from teacher_drake.world.episode import run_episode
    from teacher_drake.nominal.registry import load_nominal
    from teacher_drake.world.scenarios import sample_trials
    from teacher_drake.seeds import eval_trial_seed
    from teacher_drake.world.simulation import World, WorldConfig

    world = World(scene, WorldConfig())
    expert, teacher = load_nominal("expert", world), make_filter("teacher", world)
    episodes = []
    for trial in sample_trials(scene, eval_trial_seed(seed), trials):
        observations = [world.reset(trial)]  # reset is deterministic: run_episode's own reset gives this observation again
        result = run_episode(world, trial, expert, teacher, on_step=lambda rec: observations.append(rec.observation))
        steps = list(zip(observations[:-1], result.u_nom, strict=True))[:max_steps]
        episodes.append((trial, steps))
    return world, episodes


def time_filter(filt, episodes) -> tuple[np.ndarray, dict]:
    """Seconds per ``filter`` call over every recorded step, and the share of steps it intervened / was infeasible."""
    times, intervened, infeasible, tried = [], 0, 0, []
    for trial, steps in episodes:
        filt.reset(trial)
        for obs, u_nom in steps:
            t0 = time.perf_counter()
            _, info = filt.filter(obs, u_nom)
            times.append(time.perf_counter() - t0)
            intervened += bool(info["intervened"])
            infeasible += not info["feasible"]
            if "tried" in info:
                tried.append(info["tried"])
    n = len(times)
    extra = {"intervened": intervened / n, "infeasible": infeasible / n}
    if tried:
        extra["renders_per_step_mean"] = float(np.mean(tried)) + 1.0  # the current state's render too
    return np.array(times), extra


def time_student(episodes, period_s: float) -> tuple[np.ndarray | None, str]:
    """Seconds per ``student_edge.runtime.SafetyFilter.step`` on an untrained export, or (None, why not)."""
    try:
        from export.writer import export_student
        from student_edge.runtime import SafetyFilter
    except ImportError as err:
        return None, f"student runtime or export not importable: {err}"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "student.onnx"
        export_student(None, path, untrained=True, seed=0)
        student = SafetyFilter(path, threads=1)
        times = []
        for _, steps in episodes:
            student.reset()
            for k, (obs, u_nom) in enumerate(steps):
                frame = np.ascontiguousarray(obs.robot.frames[-1])
                t0 = time.perf_counter()
                student.step(frame, obs.robot.speed, u_nom, stamp_s=k * period_s)
                times.append(time.perf_counter() - t0)
    return np.array(times), "untrained export of the default student (random weights: latency only)"


def stats(times: np.ndarray) -> dict[str, float]:
    ms = 1e3 * times
    return {"steps": int(len(ms)), "median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)), "mean_ms": float(ms.mean()), "max_ms": float(ms.max())}


def latency(scene: str, trials: int, seed: int, max_steps: int) -> dict:
    from dcbf.evaluation.filters import make_filter
    from teacher_drake.baselines.ellipses import cover_scene

    world, episodes = record_steps(scene, trials, seed, max_steps)
    out: dict = {"scene": scene, "trials": trials, "seed": seed, "cpu_threads": 1, "image": f"{world.camera.width}x{world.camera.height}",
                 "safer_splat_primitives": len(cover_scene(world.scene)), "filters": {}}
    for spec in FILTERS:
        filt = make_filter(spec, world)
        time_filter(filt, [(episodes[0][0], episodes[0][1][:3])])  # warm-up: numba caches, VTK pipelines
        times, extra = time_filter(filt, episodes)
        out["filters"][spec] = {**stats(times), **extra}
    times, note = time_student(episodes, world.config.history.control_period_s)
    out["filters"]["student"] = {**stats(times), "note": note} if times is not None else {"skipped": note}
    return out


def run_eval(trials: int, seed: int, workers: int | None) -> list:
    from dcbf.evaluation.closed_loop import evaluate
    from teacher_drake.nominal.registry import check_nominal
    from teacher_drake.world.scene import builtin_scenes

    results = []
    for scene in builtin_scenes():
        nominals = ["expert"]
        try:
            check_nominal("il", scene)
            nominals.append("il")
        except ValueError:
            pass
        results += evaluate(scene, nominals, EVAL_FILTERS, trials=trials, seed=seed, num_workers=workers, quiet=True)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="lobby", help="scene of the latency episodes (default lobby)")
    parser.add_argument("--trials", type=int, default=2, help="latency: expert episodes replayed; --eval: trials per pair (default 2)")
    parser.add_argument("--max-steps", type=int, default=150, help="latency: steps kept per episode (default 150)")
    parser.add_argument("--seed", type=int, default=0, help="trial seed (default 0)")
    parser.add_argument("--eval", action="store_true", help="also run dcbf eval's rows on the three built-in scenes")
    parser.add_argument("--workers", type=int, default=None, help="--eval: episode workers (default: all cores)")
    args = parser.parse_args(argv)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    start = time.perf_counter()
    result: dict = {"latency": latency(args.scene, min(args.trials, 2) if args.eval else args.trials, args.seed, args.max_steps)}
    if args.eval:
        from dcbf.evaluation.closed_loop import markdown_table

        rows = run_eval(args.trials, args.seed, args.workers)
        result["eval"] = [{k: v for k, v in r.to_json().items() if k != "per_trial"} for r in rows]
        print(markdown_table(rows), file=sys.stderr)
    result["wall_s"] = time.perf_counter() - start
    print(json.dumps(result, indent=1))
    f = result["latency"]["filters"]
    base = f["teacher"]["median_ms"]
    parts = [f"teacher {base:.2f} ms (baseline)"]
    for spec in ("safer-splat", "nerf-cbf", "student"):
        if "median_ms" in f[spec]:
            parts.append(f"{spec} {f[spec]['median_ms']:.2f} ms ({f[spec]['median_ms'] / base:.1f}x)")
        else:
            parts.append(f"{spec} skipped")
    line = f"per-step latency, median, one core, {args.scene}: " + ", ".join(parts)
    if args.eval:
        line += " | eval: " + "; ".join(f"{r['scene']}/{r['nominal']}/{r['filter']} SR {100 * r['SR']:.0f}% CFR {100 * r['CFR']:.0f}%" for r in result["eval"])
    print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
