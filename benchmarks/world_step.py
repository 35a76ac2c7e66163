"""World control steps per second on one core, the baseline commit and this tree, and what the renderer costs.

Runs the same seeded trials with a go-to-goal driver and prints JSON, then a one-line summary.
Each measurement runs in its own process pinned to one core, alternating between the trees:

- ``render``: the world as used for data collection (80x40 RGB each control step, exact
  footprint distances, the walking human), for ``--baseline`` (default dd8e449, checked out into a
  temporary ``git worktree`` with its own PYTHONPATH) and this tree;
- ``no_render``: the same loop without rendering, both trees: what is left once the renderer is
  taken away (the part this tree made faster);
- ``renderer``: the time of one 80x40 frame (``World.render_frame``) with Drake's RenderEngineVtk
  as configured, with Mesa's llvmpipe limited to one thread (``LP_NUM_THREADS=1``: a software GL
  spreads a frame over the cores, which on a machine with one collection worker per core only
  adds contention), and whether the other engines would start here: RenderEngineGl and
  RenderEngineVtk with the GLX backend (both need an X display).

    python benchmarks/world_step.py [--scene lobby] [--steps 1500] [--quick] [--baseline dd8e449]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import baseline_tree  # benchmarks/, the script's own folder
from baseline_tree import BASELINE, ROOT


def _drive(obs):
    import numpy as np

    g = obs.robot.goal_R
    return np.array([1.0 if obs.robot.speed < 0.8 else 0.0, float(np.clip(2.0 * np.arctan2(g[1], g[0]), -1.5, 1.5))])


def measure(spec: dict) -> dict:
    """Control steps per second over ``spec['steps']`` steps (resets excluded), and the time of one frame."""
    from teacher_drake.world.scenarios import sample_trial
    from teacher_drake.world.simulation import World, WorldConfig

    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    config = WorldConfig(render=spec["render"])
    world = World(spec["scene"], config)
    index, done, busy = 0, 0, 0.0
    while done < spec["steps"]:
        obs = world.reset(sample_trial(world.scene, 0, index))
        index += 1
        for _ in range(min(200, spec["steps"] - done)):
            t0 = time.perf_counter()
            rec = world.step(_drive(obs))
            busy += time.perf_counter() - t0
            obs = rec.observation
            done += 1
            if rec.collision_static or rec.collision_human or rec.goal_distance_m < 1.0:
                break
    render_s = 0.0
    if config.render:
        t0 = time.perf_counter()
        for _ in range(200):
            world.render_frame()
        render_s = (time.perf_counter() - t0) / 200
    return {"steps": done, "episodes": index, "steps_per_s": done / busy, "ms_per_step": 1e3 * busy / done, "render_ms": 1e3 * render_s,
            "load_average": os.getloadavg()}


def engines() -> dict:
    """Whether RenderEngineGl and RenderEngineVtk's GLX backend start here (the reason when not)."""
    from pydrake.geometry import MakeRenderEngineGl, MakeRenderEngineVtk, RenderEngineGlParams, RenderEngineVtkParams

    out = {}
    for name, make in (("RenderEngineGl", lambda: MakeRenderEngineGl(RenderEngineGlParams())),
                       ("RenderEngineVtk_GLX", lambda: MakeRenderEngineVtk(RenderEngineVtkParams(backend="GLX")))):
        try:
            make()
            out[name] = "available"
        except Exception as err:  # noqa: BLE001 - the reason is the measurement
            out[name] = f"unavailable: {str(err).splitlines()[0][:160]}"
    return out


def run_in(tree: Path, spec: dict, env: dict | None = None) -> dict:
    """``measure`` (or ``engines``) in a fresh process whose ``teacher_drake`` is ``tree``'s."""
    return baseline_tree.run_in(__file__, tree, spec, env)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="lobby")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--quick", action="store_true", help="300 steps per variant")
    parser.add_argument("--baseline", default=BASELINE, help="the commit measured as the baseline (default dd8e449)")
    parser.add_argument("--measure", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure is not None:
        spec = json.loads(args.measure)
        print(json.dumps(engines() if spec.get("engines") else measure(spec)))
        return
    steps = 300 if args.quick else args.steps
    commit = baseline_tree.head_commit()
    results: dict = {}
    with baseline_tree.baseline_worktree(args.baseline) as base:
        for variant, render in (("render", True), ("no_render", False)):
            spec = {"scene": args.scene, "steps": steps, "render": render}
            results[f"baseline_{variant}"] = run_in(base, spec)
            results[f"new_{variant}"] = run_in(ROOT, spec)
    one_thread = run_in(ROOT, {"scene": args.scene, "steps": min(steps, 300), "render": True}, env={"LP_NUM_THREADS": "1"})
    renderer = {"render_ms": results["new_render"]["render_ms"], "render_ms_llvmpipe_1_thread": one_thread["render_ms"],
                "steps_per_s_llvmpipe_1_thread": one_thread["steps_per_s"], **run_in(ROOT, {"engines": True})}
    new, old = results["new_render"], results["baseline_render"]
    summary = {
        "scene": args.scene, "baseline_commit": args.baseline, "new_commit": commit, "results": results, "renderer": renderer,
        "speedup_render": new["steps_per_s"] / old["steps_per_s"],
        "speedup_no_render": results["new_no_render"]["steps_per_s"] / results["baseline_no_render"]["steps_per_s"],
        "render_share_new": new["render_ms"] / new["ms_per_step"],
    }
    print(json.dumps(summary, indent=2))
    print(
        f"world_step[{args.scene}, one core], baseline {args.baseline} -> {commit}: {old['steps_per_s']:.0f} -> {new['steps_per_s']:.0f} steps/s with "
        f"80x40 rendering (x{summary['speedup_render']:.2f}); without rendering {results['baseline_no_render']['steps_per_s']:.0f} -> "
        f"{results['new_no_render']['steps_per_s']:.0f} (x{summary['speedup_no_render']:.2f}); a frame {new['render_ms']:.2f} ms "
        f"({100 * summary['render_share_new']:.0f} % of a step), {one_thread['render_ms']:.2f} ms with LP_NUM_THREADS=1; "
        f"RenderEngineGl: {renderer['RenderEngineGl'].split(':')[0]}"
    )


if __name__ == "__main__":
    main()
