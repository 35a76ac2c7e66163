"""Trials: determined by (scene, seed, index) alone, in free space, with a human that meets the route."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_drake.world.human import BEHAVIOURS, HumanWalker
from teacher_drake.world.scenarios import START_CLEARANCE_M, sample_trial, sample_trials
from teacher_drake.world.scene import Obstacle, Scene, SceneError, load_scene
from teacher_drake.world.scene_geometry import Footprints


def test_same_scene_seed_index_gives_the_same_trial():
    assert sample_trial("lobby", 7, 3) == sample_trial("lobby", 7, 3)
    assert sample_trials("lobby", 7, 4)[3] == sample_trial("lobby", 7, 3)
    assert sample_trial("lobby", 7, 3) != sample_trial("lobby", 7, 4)
    assert sample_trial("lobby", 7, 3) != sample_trial("lobby", 8, 3)


@pytest.mark.parametrize("name", ["outside", "lobby", "library"])
def test_trials_are_in_free_space_and_cycle_behaviours(name):
    scene, _ = load_scene(name)
    fp = Footprints.from_scene(scene)
    trials = sample_trials(scene, 0, 8)
    assert [t.human.kind for t in trials] == list(BEHAVIOURS) * 2
    for t in trials:
        pts = np.array([t.start[:2], t.goal])
        assert np.all(fp.signed_distance(pts) > START_CLEARANCE_M - 1e-9) and np.all(fp.inside_boundary(pts))
        assert 0.8 <= t.human.speed_mps <= 1.6 and 1.55 <= t.human.body.height_m <= 1.95


def test_the_human_comes_close_to_the_straight_route():
    """Walking its behaviour, the human passes within 1.5 m of the robot's straight-line route."""
    scene, _ = load_scene("outside")
    fp = Footprints.from_scene(scene)
    for trial in sample_trials(scene, 1, 4):
        s, g = np.array(trial.start[:2]), np.array(trial.goal)
        walker = HumanWalker(trial.human, fp)
        path = np.array([walker.step(0.05).p_WH for _ in range(600)])
        d = g - s
        t = np.clip((path - s) @ d / (d @ d), 0.0, 1.0)
        gap = np.linalg.norm(path - (s + t[:, None] * d), axis=1).min()
        assert gap < 1.5, trial.human.kind
        speeds = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.05
        assert speeds.max() <= 1.6 * 1.3 and speeds.std() > 0.05  # varies: not constant velocity


def test_no_free_space_is_a_clear_error():
    blocked = Scene(name="full", boundary=((0, 0), (2, 0), (2, 2), (0, 2)), obstacles=(Obstacle("block", "box", 1.0, center=(1.0, 1.0), size=(2.0, 2.0)),))
    with pytest.raises(SceneError, match="free space"):
        sample_trial(blocked, 0, 0)
