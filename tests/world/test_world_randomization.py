"""Domain randomisation: off by default, reproducible per trial when on, different across trials."""

from __future__ import annotations

import numpy as np

from teacher_drake.world.randomization import DomainRandomization, sample_style
from teacher_drake.world.scenarios import sample_trial
from teacher_drake.world.simulation import World, WorldConfig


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


def test_two_trials_get_different_styles_and_one_trial_the_same_style_twice():
    """Same pose, same human, no pixel noise: frames differ only by the trial's style (seeded by its seed and index)."""
    import dataclasses

    world = World("lobby", WorldConfig(randomization=DomainRandomization(enabled=True, camera_noise_std=0.0)))
    a = sample_trial("lobby", 0, 0)
    twin = dataclasses.replace(a, index=7)  # the same set-up under another trial index
    other_seed = dataclasses.replace(a, seed=1)
    first = world.reset(a).robot.frames[-1].astype(int)
    for different in (twin, other_seed):
        frame = world.reset(different).robot.frames[-1].astype(int)
        assert np.abs(frame - first).mean() > 2.0  # another light, tint and background: a visibly other image
    # Back to trial a after other trials (the renderer was rebuilt in between): the same style, the same image.
    assert np.array_equal(world.reset(a).robot.frames[-1].astype(int), first)
