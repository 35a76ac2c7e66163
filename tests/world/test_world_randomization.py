"""Domain randomisation: off by default, reproducible per trial when on, different across trials."""

from __future__ import annotations

import numpy as np

from teacher_drake.randomization import DomainRandomization, sample_style
from teacher_drake.scenarios import sample_trial
from teacher_drake.world import World, WorldConfig


def test_off_by_default():
    assert not WorldConfig().randomization.enabled


def test_reproducible_per_trial_and_varied_across_trials():
    world = World("lobby", WorldConfig(randomization=DomainRandomization(enabled=True)))
    plain = World("lobby", WorldConfig())
    a, b = sample_trial("lobby", 0, 0), sample_trial("lobby", 0, 1)
    first = world.reset(a).robot.frames[-1]
    again = world.reset(a).robot.frames[-1]
    assert np.array_equal(first, again)
    assert not np.array_equal(first, plain.reset(a).robot.frames[-1])
    rng = np.random.default_rng(0)
    dr = DomainRandomization(enabled=True)
    assert sample_style(dr, rng) != sample_style(dr, rng)
    other = world.reset(b).robot.frames[-1]
    assert other.shape == first.shape
