"""The walking human: steers around static geometry by itself, varies speed, pauses, waits for its start."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_drake.world.human import HumanBehavior, HumanWalker
from teacher_drake.world.scene import Obstacle, Scene
from teacher_drake.world.scene_geometry import Footprints

FP = Footprints.from_scene(
    Scene(
        name="h",
        boundary=((-6.0, -4.0), (6.0, -4.0), (6.0, 4.0), (-6.0, 4.0)),
        obstacles=(Obstacle("pole", "cylinder", 1.0, center=(0.0, 0.0), radius=0.5), Obstacle("crate", "box", 1.0, center=(2.5, 0.1), size=(0.6, 0.6))),
    )
)


def _walk(behavior: HumanBehavior, seconds: float, dt: float = 0.05) -> np.ndarray:
    walker = HumanWalker(behavior, FP)
    return np.array([walker.step(dt).p_WH for _ in range(int(round(seconds / dt)))])


def test_walks_around_obstacles_on_its_route():
    path = _walk(HumanBehavior(kind="crossing", waypoints=((-4.0, 0.0), (4.5, 0.0)), start_delay_s=0.0, speed_mps=1.2), 20.0)
    assert FP.signed_distance(path).min() > 0.25 - 1e-3  # its 0.25 m disc never enters the pole or the crate
    assert np.linalg.norm(path[-1] - [4.5, 0.0]) < 0.5  # and it still gets there


def test_start_delay_pauses_and_speed_changes():
    b = HumanBehavior(kind="standing_start", waypoints=((-5.0, 3.0), (5.0, 3.0)), start_delay_s=2.0, speed_mps=1.0, pauses=((5.0, 1.5),), speed_variation=0.2)
    path = _walk(b, 10.0)
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.05
    assert np.allclose(path[:38], [-5.0, 3.0])  # stands until 2 s
    assert speed[121:129].max() < 0.05  # the pause starts at 5 s; braking at 1 m/s^2 it stands from ~6 s to 6.5 s
    moving = speed[60:95]
    assert moving.std() > 0.01 and 0.6 < moving.mean() < 1.3
    assert np.all(np.abs(np.diff(speed)) <= 1.0 * 0.05 + 1e-6)  # bounded acceleration


def test_bad_behaviour_is_rejected():
    with pytest.raises(ValueError, match="behaviour"):
        HumanBehavior(kind="dancing", waypoints=((0.0, 0.0),), start_delay_s=0.0, speed_mps=1.0)
    with pytest.raises(ValueError, match="speed"):
        HumanBehavior(kind="crossing", waypoints=((0.0, 0.0),), start_delay_s=0.0, speed_mps=9.0)
