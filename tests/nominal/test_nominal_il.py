"""Behaviour cloning: a tiny budget must beat a random policy's goal progress (a learnability test)."""

import numpy as np
import pytest
import torch

from teacher_drake.world.episode import run_episode
from teacher_drake.nominal.base import RandomPolicy
from teacher_drake.nominal.il import ILConfig, ILPolicy, train_il
from teacher_drake.nominal.rl import RLPolicy
from teacher_drake.world.scenarios import sample_trials
from teacher_drake.world.simulation import World, WorldConfig

SCENE = "lobby"  # the built-in scene of the conftest fixtures

LEARNABLE = ILConfig(expert_episodes=6, dagger_iterations=1, dagger_episodes=3, epochs=15, width=8, features=32, batch_size=32)
PROGRESS_MARGIN = 0.25
"""IL's mean goal progress must exceed the random policy's by this (measured: ~0.57 vs ~0.10)."""


def _goal_progress(world, policy, trials):
    """Mean over trials of (d_start - d_end) / d_start, straight-line distances to the goal."""
    progress = []
    for trial in trials:
        path = run_episode(world, trial, policy).path
        d0 = np.linalg.norm(np.asarray(trial.start[:2]) - trial.goal)
        progress.append((d0 - np.linalg.norm(path[-1, :2] - trial.goal)) / d0)
    return float(np.mean(progress))


def test_nominal_il_tiny_budget_beats_random_goal_progress(tmp_path):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # deterministic and fair to the other engineers' cores
    try:
        path = train_il(SCENE, tmp_path / "il.pt", LEARNABLE, world_config=WorldConfig(time_limit_s=20.0), quiet=True)
        world = World(SCENE, WorldConfig(time_limit_s=15.0))
        trials = sample_trials(SCENE, 99, 4)  # not the training seed
        il = _goal_progress(world, ILPolicy.load(path), trials)
        rand = _goal_progress(world, RandomPolicy(), trials)
    finally:
        torch.set_num_threads(threads)
    assert il > rand + PROGRESS_MARGIN, (il, rand)


def test_nominal_il_file_round_trip_gives_the_same_actions(tiny_il_file, lobby_world):
    a, b = ILPolicy.load(tiny_il_file), ILPolicy.load(tiny_il_file)
    obs = lobby_world.reset(sample_trials(SCENE, 0, 1)[0])
    np.testing.assert_array_equal(a.act(obs), b.act(obs))
    for p, q in zip(a.net.parameters(), b.net.parameters()):
        assert torch.equal(p, q)
    with pytest.raises(ValueError, match="not 'rl'"):
        RLPolicy.load(tiny_il_file)


def test_nominal_il_rejects_frames_of_another_size(tiny_il_file, lobby_world):
    obs = lobby_world.reset(sample_trials(SCENE, 0, 1)[0])
    policy = ILPolicy.load(tiny_il_file)
    policy.image_shape = (20, 40)
    with pytest.raises(ValueError, match="trained on"):
        policy.act(obs)


def test_nominal_il_config_rejects_an_empty_budget():
    with pytest.raises(ValueError, match="budget"):
        ILConfig(expert_episodes=0)


def test_nominal_il_act_equals_the_module_forward_bit_for_bit(lobby_world):
    # act calls the network's kernels directly (no module overhead); the shipped lobby policy and random
    # frames must give exactly the command BCNet's own forward gives.
    from dataclasses import replace

    from teacher_drake.nominal.registry import load_nominal

    policy = load_nominal("il", lobby_world)
    obs = lobby_world.reset(sample_trials(SCENE, 0, 1)[0])
    rng = np.random.default_rng(3)
    for _ in range(20):
        robot = replace(obs.robot, frames=rng.integers(0, 256, obs.robot.frames.shape, dtype=np.uint8),
                        speed=float(rng.uniform(0.0, 1.0)), goal_R=rng.uniform(-8.0, 8.0, 2))
        o = replace(obs, robot=robot)
        np.testing.assert_array_equal(policy.act(o), policy.act_reference(o))
