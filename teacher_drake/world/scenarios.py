"""Seeded trials: start-goal pairs in free space and a human whose behaviour meets the robot's route.

A trial is fully determined by (scene, seed, index): the random stream is seeded
from exactly those three (the scene by a CRC of its name, never Python's salted
``hash``), so every nominal policy and filter faces the same trials.

The encounter is timed on the robot's straight-line route S -> G: a meeting
point M on it is chosen, the robot's arrival time at M is estimated at
``ROBOT_SPEED_GUESS`` of v_max, and the human's start delay is set so that it
reaches M about then. Behaviours (by ``index % 4``, so any run of four trials
has one of each):

- ``crossing``: the human crosses the route at M at 60-120 degrees.
- ``head_on``: the human walks from beyond M towards S along the route.
  (Both hesitate once on the way in with probability 0.3.)
- ``overtaking``: either a slow, pausing walker ahead of the robot on the route
  (the robot must overtake), or a fast walker from behind S (it overtakes the robot).
- ``standing_start``: the human stands 1-2 m beside the route near M and starts
  across when the robot comes close.
"""

from __future__ import annotations

import functools
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from teacher_drake.world.human import BEHAVIOURS, HumanBehavior
from teacher_drake.world.human_body import HumanBody
from teacher_drake.limits import RobotLimits
from teacher_drake.world.scene import Scene, SceneError, load_scene
from teacher_drake.world.scene_geometry import Footprints

GRID_RESOLUTION_M = 0.1
START_CLEARANCE_M = 0.6
"""Start and goal lie at least this far from any obstacle and the boundary, m."""
HUMAN_CLEARANCE_M = 0.45
"""Human route points lie at least this far from any obstacle, m."""
ROUTE_LENGTH_M = (5.0, 14.0)
"""Preferred straight-line start-goal distance, m (relaxed in small scenes)."""
ROBOT_SPEED_GUESS = 0.8
"""Fraction of v_max at which the robot is assumed to travel when timing the encounter."""
HUMAN_RADIUS_M = 0.25
_TRIES = 200


@dataclass(frozen=True)
class Trial:
    """One episode's set-up, identical for every policy and filter."""

    scene: str
    """Scene name."""
    seed: int
    index: int
    start: tuple[float, float, float]
    """Robot start (x m, y m, psi rad) in W; it starts at rest."""
    goal: tuple[float, float]
    """Goal (x, y) in W, m."""
    human: HumanBehavior


@dataclass(frozen=True)
class _FreeSpace:
    footprints: Footprints
    points: np.ndarray
    """(M, 2) free cell centres of the largest connected free region, m."""


@functools.lru_cache(maxsize=16)
def _free_space(scene: Scene) -> _FreeSpace:
    footprints = Footprints.from_scene(scene)
    xs, ys, free = footprints.free_grid(GRID_RESOLUTION_M, START_CLEARANCE_M)
    labels, n = ndimage.label(free)
    if n == 0:
        raise SceneError(f"scene {scene.name!r}: no free space with {START_CLEARANCE_M} m clearance for a start or goal")
    largest = 1 + int(np.argmax(ndimage.sum(free, labels, index=range(1, n + 1))))
    iy, ix = np.nonzero(labels == largest)
    return _FreeSpace(footprints, np.column_stack([xs[ix], ys[iy]]))


def _rng(scene_name: str, seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index), zlib.crc32(scene_name.encode())]))


def _ok_point(fp: Footprints, p: np.ndarray) -> bool:
    return bool(fp.inside_boundary(p[None, :])[0] and fp.signed_distance(p[None, :])[0] > HUMAN_CLEARANCE_M)


def _ok_route(fp: Footprints, route: list[np.ndarray]) -> bool:
    return all(_ok_point(fp, p) for p in route) and all(fp.segment_clear(a, b, HUMAN_RADIUS_M) for a, b in zip(route[:-1], route[1:], strict=False))


def _sample_start_goal(rng: np.random.Generator, free: _FreeSpace) -> tuple[np.ndarray, np.ndarray]:
    pts = free.points
    lo, hi = ROUTE_LENGTH_M
    for _ in range(_TRIES):
        s = pts[rng.integers(len(pts))]
        d = np.linalg.norm(pts - s, axis=1)
        candidates = np.nonzero((d >= lo) & (d <= hi))[0]
        if len(candidates):
            return s, pts[candidates[rng.integers(len(candidates))]]
    # a small scene: take the farthest pair from a random start
    s = pts[rng.integers(len(pts))]
    return s, pts[int(np.argmax(np.linalg.norm(pts - s, axis=1)))]


def _behavior(kind: str, rng: np.random.Generator, fp: Footprints, s: np.ndarray, g: np.ndarray, limits: RobotLimits) -> HumanBehavior | None:
    """One attempt at a behaviour of ``kind`` meeting the route s -> g; None if its route is not clear."""
    length = float(np.linalg.norm(g - s))
    d = (g - s) / length
    n = np.array([-d[1], d[0]])
    v_robot = ROBOT_SPEED_GUESS * limits.v_max
    f = rng.uniform(0.3, 0.7)
    m = s + f * length * d
    t_meet = f * length / v_robot + v_robot / (2.0 * limits.a_max)
    speed = float(rng.uniform(0.8, 1.6))
    pauses: tuple[tuple[float, float], ...] = ()
    side = float(rng.choice([-1.0, 1.0]))
    if kind == "crossing":
        theta = rng.uniform(np.pi / 3, 2 * np.pi / 3)
        dir_h = np.cos(theta) * d + side * np.sin(theta) * n
        approach = min(rng.uniform(3.0, 6.0), speed * max(t_meet - 0.5, 0.5))
        route = [m - approach * dir_h, m, m + rng.uniform(3.0, 6.0) * dir_h]
        delay = t_meet - approach / speed - speed / (2 * 1.0)
    elif kind == "head_on":
        offset = rng.uniform(-0.3, 0.3) * n
        approach = min(rng.uniform(3.0, 8.0), max(length - f * length, 1.5))
        route = [m + approach * d + offset, m + offset, s + offset - 1.0 * d]
        delay = t_meet - approach / speed
    elif kind == "overtaking":
        offset = rng.uniform(-0.2, 0.2) * n
        if rng.random() < 0.5:
            speed = float(rng.uniform(0.8, 0.95))
            ahead = rng.uniform(1.5, 3.0)
            route = [s + ahead * d + offset, g + 2.0 * d + offset]
            t0 = rng.uniform(1.0, 4.0)
            pauses = ((t0, float(rng.uniform(1.0, 3.0))), (t0 + rng.uniform(5.0, 9.0), float(rng.uniform(1.0, 2.5))))
            delay = 0.0
        else:
            speed = float(rng.uniform(1.4, 1.6))
            behind = rng.uniform(2.0, 4.0)
            route = [s - behind * d + offset, g + 2.0 * d + offset]
            delay = rng.uniform(0.0, 2.0)
    else:  # standing_start
        stand = rng.uniform(1.0, 2.0)
        route = [m + side * stand * n, m, m - side * rng.uniform(2.5, 5.0) * n]
        delay = t_meet - stand / speed - rng.uniform(0.5, 1.5)
    if kind in ("crossing", "head_on") and rng.random() < 0.3:
        # a hesitation on the way in, with the start brought forward so the encounter keeps its timing
        walk = float(np.linalg.norm(np.asarray(route[1]) - np.asarray(route[0]))) / speed
        hold = float(rng.uniform(0.5, 1.5))
        delay -= hold
        pauses = ((max(0.0, delay) + rng.uniform(0.2, 0.8) * walk, hold),)
    route = [np.asarray(p, float) for p in route]
    if not _ok_route(fp, route):
        return None
    return HumanBehavior(
        kind=kind,
        waypoints=tuple((float(p[0]), float(p[1])) for p in route),
        start_delay_s=float(max(0.0, delay)),
        speed_mps=speed,
        speed_variation=float(rng.uniform(0.08, 0.2)),
        pauses=tuple((float(a), float(b)) for a, b in pauses),
        heading_wobble_rad=float(rng.uniform(0.05, 0.2)),
        motion_seed=int(rng.integers(2**31)),
        body=HumanBody.sample(rng, HUMAN_RADIUS_M),
    )


def _resolve(scene: str | Path | Scene) -> Scene:
    return scene if isinstance(scene, Scene) else load_scene(scene)[0]


def sample_trial(scene: str | Path | Scene, seed: int, index: int, limits: RobotLimits = RobotLimits()) -> Trial:
    """Trial ``index`` of the stream ``seed`` in ``scene`` (a built-in name, a scene folder or a Scene)."""
    scene = _resolve(scene)
    rng = _rng(scene.name, seed, index)
    free = _free_space(scene)
    kind = BEHAVIOURS[index % len(BEHAVIOURS)]
    for attempt in range(_TRIES):
        s, g = _sample_start_goal(rng, free)
        heading = np.arctan2(*(g - s)[::-1]) + rng.uniform(-np.pi / 4, np.pi / 4)
        # after many failures any behaviour will do, so dense scenes still get trials
        kinds = (kind,) if attempt < _TRIES // 2 else BEHAVIOURS
        for k in kinds:
            human = _behavior(k, rng, free.footprints, s, g, limits)
            if human is not None:
                return Trial(
                    scene=scene.name,
                    seed=int(seed),
                    index=int(index),
                    start=(float(s[0]), float(s[1]), float(np.angle(np.exp(1j * heading)))),
                    goal=(float(g[0]), float(g[1])),
                    human=human,
                )
    raise SceneError(f"scene {scene.name!r}: no start, goal and clear human route found in {_TRIES} tries (seed {seed}, index {index})")


def sample_trials(scene: str | Path | Scene, seed: int, n: int, limits: RobotLimits = RobotLimits()) -> list[Trial]:
    """Trials 0..n-1 of the stream ``seed`` (each the same as ``sample_trial(scene, seed, i)``)."""
    scene = _resolve(scene)
    return [sample_trial(scene, seed, i, limits) for i in range(n)]
