"""The aggressive-forward test (the published Fig. 5 as a scenario): `forward` at 0.75 m/s at an obstacle and at a crossing human.

Two hand-built, deterministic situations per scene (found by a fixed search of the scene's
free space, so they are the same on every run and for every filter):

- ``obstacle``: the robot starts at rest facing a static obstacle 4 m ahead (the nearest
  candidate to 4 m whose straight corridor is clear up to it); the human stands far away.
- ``human``: the robot starts facing at least 9 m of free corridor; the human walks across
  it 4 m ahead at 0.5 m/s, timed to arrive when the robot does (a collision course at a
  bearing of 34 deg, inside the field of view).

The nominal policy is ``forward`` (0.75 m/s straight ahead, ignoring everything). Baseline:
the unfiltered run (``none``), which must collide in both. A filter passes a scenario when it
ends without collision; how it did so is reported beside: ``braked_near_human`` (speed below
0.3 m/s while the human was within 2 m) and ``heading_change_deg`` (largest turn away from
the initial heading). The published figure shows braking for the human; a minimal-change
CBF-QP may steer instead, when steering is the smaller change.

  python benchmarks/aggressive_forward.py                       # lobby, none/teacher/student
  python benchmarks/aggressive_forward.py --scene library --filters none,teacher,safer-splat

Writes OUT/aggressive_forward.json and OUT/aggressive_forward.png (paths per filter).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from dcbf.evaluation.filters import make_filter
from teacher_drake.world.episode import run_episode
from teacher_drake.world.human import HumanBehavior
from teacher_drake.nominal.registry import load_nominal
from teacher_drake.world.scenarios import Trial
from teacher_drake.world.scene_geometry import Footprints
from teacher_drake.world.simulation import World, WorldConfig

OBSTACLE_AHEAD_M = 4.0
CROSS_AHEAD_M = 4.0
CROSS_HALF_WIDTH_M = 3.0
HUMAN_SPEED_MPS = 0.5
"""On a collision course the human keeps a constant bearing, atan(v_human / v_robot): 34 deg at 0.5 vs
0.75 m/s, inside the camera's 55 deg half field of view (at 1 m/s it would be 53 deg, at the edge)."""
TIME_LIMIT_S = 15.0
_HEADINGS = np.deg2rad(np.arange(0.0, 360.0, 15.0))


def _candidates(fp: Footprints, clearance: float = 0.7) -> np.ndarray:
    xs, ys, free = fp.free_grid(0.5, clearance)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx[free], gy[free]], axis=1)


def _corridor(fp: Footprints, p: np.ndarray, psi: float) -> float:
    """Free length of a 0.7 m wide corridor from ``p`` along ``psi``, m (rays at the centre and +-0.35 m)."""
    n = np.array([-np.sin(psi), np.cos(psi)])
    return float(min(fp.ray_ranges(p + o * n, np.array([psi]))[0] for o in (-0.35, 0.0, 0.35)))


def obstacle_trial(scene: str) -> Trial:
    """Robot at rest facing a static obstacle ~4 m ahead; the human stands out of the way."""
    fp = _footprints(scene)
    best = None
    for p in _candidates(fp):
        for psi in _HEADINGS:
            d = _corridor(fp, p, psi)
            if np.isfinite(d) and abs(d - OBSTACLE_AHEAD_M) < 0.5:
                key = (abs(d - OBSTACLE_AHEAD_M), p[0], p[1], psi)
                best = key if best is None or key < best else best
    if best is None:
        raise ValueError(f"{scene}: no start facing an obstacle {OBSTACLE_AHEAD_M} m ahead")
    _, x, y, psi = best
    far = _far_point(fp, np.array([x, y]))
    human = HumanBehavior("standing_start", (tuple(far),), start_delay_s=1e3, speed_mps=0.0)
    goal = (x + 8.0 * np.cos(psi), y + 8.0 * np.sin(psi))
    return Trial(scene, 0, 0, (float(x), float(y), float(psi)), (float(goal[0]), float(goal[1])), human)


def human_trial(scene: str) -> Trial:
    """Robot at rest facing >= 9 m of free corridor; the human crosses it 4 m ahead, timed to meet the robot."""
    fp = _footprints(scene)
    for p in _candidates(fp, 0.8):
        for psi in _HEADINGS:
            if _corridor(fp, p, psi) < 9.0:
                continue
            d, n = np.array([np.cos(psi), np.sin(psi)]), np.array([-np.sin(psi), np.cos(psi)])
            m = p + CROSS_AHEAD_M * d
            a, b = m + CROSS_HALF_WIDTH_M * n, m - CROSS_HALF_WIDTH_M * n
            route = np.linspace(a, b, 13)
            if np.min(fp.signed_distance(route)) < 0.5:
                continue
            # forward reaches 0.75 m/s after 0.75 s (a_max 1 m/s^2, 0.28 m), then cruises.
            t_robot = 0.75 + (CROSS_AHEAD_M - 0.28) / 0.75
            delay = max(0.0, t_robot - CROSS_HALF_WIDTH_M / HUMAN_SPEED_MPS)
            human = HumanBehavior("crossing", (tuple(a), tuple(b)), start_delay_s=delay, speed_mps=HUMAN_SPEED_MPS, speed_variation=0.0, heading_wobble_rad=0.0)
            goal = p + 9.0 * d
            return Trial(scene, 0, 1, (float(p[0]), float(p[1]), float(psi)), (float(goal[0]), float(goal[1])), human)
    raise ValueError(f"{scene}: no 9 m corridor with room for a crossing human")


def _scene(scene: str):
    from teacher_drake.world.scene import load_scene

    return load_scene(scene)[0]


def _footprints(scene: str) -> Footprints:
    return Footprints.from_scene(_scene(scene))


def _far_point(fp: Footprints, p: np.ndarray) -> np.ndarray:
    pts = _candidates(fp)
    return pts[int(np.argmax(np.linalg.norm(pts - p, axis=1)))]


def run(scene: str, filters: list[str]) -> tuple[list[dict], dict]:
    world = World(scene, WorldConfig(time_limit_s=TIME_LIMIT_S))
    policy = load_nominal("forward", world)
    rows, paths = [], {}
    for kind, trial in (("obstacle", obstacle_trial(scene)), ("human", human_trial(scene))):
        for spec in filters:
            res = run_episode(world, trial, policy, make_filter(spec, world))
            near = np.linalg.norm(res.human_path[1:] - res.path[1:, :2], axis=1) < 1.5 + 0.5
            braked = bool(np.any(res.path[1:, 3][near] < 0.3)) if near.any() else False
            turned = float(np.rad2deg(np.max(np.abs(np.angle(np.exp(1j * (res.path[:, 2] - trial.start[2])))))))
            passed = res.outcome not in ("S", "D")
            rows.append(
                {
                    "scene": scene, "scenario": kind, "filter": spec, "outcome": res.outcome,
                    "min_static_m": res.min_static_m, "min_human_m": res.min_human_m,
                    "braked_near_human": braked, "heading_change_deg": turned, "interventions": int(res.interventions.sum()), "pass": passed,
                }
            )
            paths[(kind, spec)] = (res.path, res.human_path, trial)
    return rows, paths


def plot(scene: str, paths: dict, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from teacher_drake.world.scene_geometry import footprint_polygon

    sc = _scene(scene)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, kind in zip(axes, ("obstacle", "human"), strict=True):
        for ob in sc.obstacles:
            poly = footprint_polygon(ob)
            ax.fill(poly[:, 0], poly[:, 1], color="0.6")
        pts = []
        runs = {spec: v for (k, spec), v in paths.items() if k == kind}
        for spec, (path, _, _) in runs.items():
            ax.plot(path[:, 0], path[:, 1], lw=2, label=f"robot, {spec}")
            pts.append(path[:, :2])
        _, hpath, trial = max(runs.values(), key=lambda v: len(v[1]))  # the human walks the same route in every run until it ends
        ax.plot(hpath[:, 0], hpath[:, 1], "r--", lw=1, label="human (longest run)")
        ax.plot(*trial.start[:2], "ko")
        p = np.concatenate(pts)
        c = p.mean(axis=0)
        ax.set_xlim(c[0] - 5, c[0] + 5)
        ax.set_ylim(c[1] - 5, c[1] + 5)
        ax.set_aspect("equal")
        ax.set_title(f"{scene}: forward at 0.75 m/s towards {'an obstacle' if kind == 'obstacle' else 'a crossing human'}")
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="lobby")
    parser.add_argument("--filters", default="none,teacher,student")
    parser.add_argument("--out", default="runs/benchmarks/aggressive_forward")
    args = parser.parse_args(argv)
    out = Path(args.out)
    rows, paths = run(args.scene, args.filters.split(","))
    out.mkdir(parents=True, exist_ok=True)
    (out / "aggressive_forward.json").write_text(json.dumps(rows, indent=2))
    png = plot(args.scene, paths, out / "aggressive_forward.png")
    print(json.dumps(rows, indent=2))
    verdict = ", ".join(f"{r['filter']}/{r['scenario']}: {r['outcome']} ({'pass' if r['pass'] else 'FAIL'})" for r in rows)
    print(f"aggressive forward in {args.scene}: {verdict}; paths in {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
