"""World control steps per second on one core, with rendering at the default image size.

Runs the same seeded trials with a go-to-goal driver three ways and prints JSON,
then a one-line summary:

- ``render``: the world as used for data collection (80x40 RGB each control step,
  exact footprint distances);
- ``no_render`` (baseline): the same loop without rendering; the difference is
  the share of time spent rendering;
- ``drake_distances`` (baseline): rendering plus Drake's SceneGraph
  ComputeSignedDistancePairwiseClosestPoints at every physics step instead of the
  footprint distances.

    python benchmarks/world_step.py [--scene lobby] [--steps 1500] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from teacher_drake.world.scenarios import sample_trial  # noqa: E402
from teacher_drake.world.simulation import World, WorldConfig  # noqa: E402


def _drive(obs) -> np.ndarray:
    g = obs.robot.goal_R
    return np.array([1.0 if obs.robot.speed < 0.8 else 0.0, float(np.clip(2.0 * np.arctan2(g[1], g[0]), -1.5, 1.5))])


def measure(scene: str, config: WorldConfig, steps: int, seed: int = 0) -> dict[str, float]:
    """Control steps per second over ``steps`` steps (resets excluded from the timing)."""
    world = World(scene, config)
    index, done, busy = 0, 0, 0.0
    render_s = 0.0
    while done < steps:
        obs = world.reset(sample_trial(world.scene, seed, index))
        index += 1
        for _ in range(min(200, steps - done)):
            t0 = time.perf_counter()
            rec = world.step(_drive(obs))
            busy += time.perf_counter() - t0
            obs = rec.observation
            done += 1
            if rec.collision_static or rec.collision_human or rec.goal_distance_m < 1.0:
                break
    if config.render:
        t0 = time.perf_counter()
        for _ in range(200):
            world.render_frame()
        render_s = (time.perf_counter() - t0) / 200
    return {"steps": done, "episodes": index, "steps_per_s": done / busy, "ms_per_step": 1e3 * busy / done, "render_ms": 1e3 * render_s,
            "image": f"{world.camera.width}x{world.camera.height}" if config.render else "none"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="lobby")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--quick", action="store_true", help="300 steps per variant")
    args = parser.parse_args()
    steps = 300 if args.quick else args.steps
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    results = {
        "render": measure(args.scene, WorldConfig(), steps),
        "no_render": measure(args.scene, WorldConfig(render=False), steps),
        "drake_distances": measure(args.scene, WorldConfig(distances="drake"), steps),
    }
    share = 1.0 - results["no_render"]["ms_per_step"] / results["render"]["ms_per_step"]
    summary = {"scene": args.scene, "results": results, "render_share": share, "target_steps_per_s": 300}
    print(json.dumps(summary, indent=2))
    r = results["render"]
    print(
        f"world_step[{args.scene}, one core]: {r['steps_per_s']:.0f} steps/s with {r['image']} rendering "
        f"({share:.0%} of the time rendering; baseline without rendering {results['no_render']['steps_per_s']:.0f} steps/s, "
        f"with Drake distance queries {results['drake_distances']['steps_per_s']:.0f} steps/s; target >= 300)"
    )


if __name__ == "__main__":
    main()
