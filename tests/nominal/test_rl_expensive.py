"""Expensive tier: SAC at a small budget beats a random policy's goal progress (``pytest -m expensive``)."""

import pytest
import torch

from teacher_drake.nominal.base import RandomPolicy
from teacher_drake.nominal.rl import RLConfig, RLPolicy, train_rl
from teacher_drake.world.scenarios import sample_trials
from teacher_drake.world.simulation import World, WorldConfig
from test_nominal_il import PROGRESS_MARGIN, SCENE, _goal_progress

LEARNABLE = RLConfig(timesteps=4000, validate_every=1000, validation_episodes=8)
"""About 5 min on two cores: 40 demonstrations, 3000 gradient steps, four validations."""


@pytest.mark.expensive
def test_nominal_rl_small_budget_beats_random_goal_progress(tmp_path):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        path = train_rl(SCENE, tmp_path / "rl.pt", LEARNABLE, quiet=True)
        world = World(SCENE, WorldConfig(time_limit_s=15.0))
        trials = sample_trials(SCENE, 99, 4)  # not a training, demonstration or validation trial
        rl = _goal_progress(world, RLPolicy.load(path, world.config), trials)
        rand = _goal_progress(world, RandomPolicy(), trials)
    finally:
        torch.set_num_threads(threads)
    assert rl > rand + PROGRESS_MARGIN, (rl, rand)
