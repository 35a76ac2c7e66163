"""The SAC navigation environment: Gymnasium's checker, 5 Hz holding, shaped reward arithmetic, seeding."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from teacher_drake.nominal.planner import GridMap, PlannerConfig
from teacher_drake.nominal.rl import NavigationEnv, RewardConfig, RLConfig, RLPolicy
from teacher_drake.scenarios import sample_trial
from teacher_drake.world import WorldConfig

SCENE = "lobby"  # the built-in scene of the conftest fixtures


@pytest.fixture(scope="module")
def env():
    return NavigationEnv(SCENE, trial_seed=500)


def test_nominal_rl_env_passes_gymnasium_check_env(env):
    check_env(env, skip_render_check=True)


def test_nominal_rl_env_holds_each_command_for_four_physics_steps(env):
    env.reset(seed=0)
    assert env.control_steps == 2  # 4 physics steps at 20 Hz = 2 control steps at 10 Hz
    before = env.world.steps
    env.step(np.array([1.0, 0.0], np.float32))
    assert env.world.steps - before == 2
    with pytest.raises(ValueError, match="not a multiple"):
        NavigationEnv(SCENE, hold_physics_steps=3)


def test_nominal_rl_env_same_seed_same_episode(env):
    first, _ = env.reset(seed=4)
    second, _ = env.reset(seed=4)
    np.testing.assert_array_equal(first["image"], second["image"])
    np.testing.assert_array_equal(first["state"], second["state"])
    # The trial is trial_seed + seed, index 0: the same start the scenario sampler gives.
    trial = sample_trial(SCENE, 504, 0)
    assert env.world.x[:2] == pytest.approx(trial.start[:2])


def test_nominal_rl_shaped_return_telescopes():
    """The shaping terms telescope: return = Phi(end) - Phi(start) - steps * penalty + terminal ."""
    reward = RewardConfig(success=3.0, collision=-7.0, time_penalty=0.01, progress_gain=1.0)
    env = NavigationEnv(SCENE, reward=reward, trial_seed=900, world_config=WorldConfig(time_limit_s=6.0))
    env.reset(seed=0)
    trial = sample_trial(SCENE, 900, 0)
    field = GridMap(env.world.scene, env.limits.radius, PlannerConfig()).plan_to(np.asarray(trial.goal))
    phi_start = -field.geodesic_distance(np.asarray(trial.start[:2]))
    total, steps = 0.0, 0
    while True:
        _, r, terminated, truncated, info = env.step(np.array([0.0, 0.2], np.float32))
        total += r
        steps += 1
        if terminated or truncated:
            break
    phi_end = -field.geodesic_distance(env.world.x[:2])
    terminal = {"success": 3.0, "S": -7.0, "D": -7.0, "TO": 0.0}[info["outcome"]]
    assert total == pytest.approx(phi_end - phi_start - 0.01 * steps + terminal, abs=1e-9)
    assert truncated == (info["outcome"] == "TO")


def test_nominal_rl_policy_acts_at_5hz_from_its_file(tiny_rl_file, lobby_world):
    policy = RLPolicy.load(tiny_rl_file, lobby_world.config.limits, lobby_world.config.substeps)
    assert policy.hold_steps == 2
    trial = sample_trial(SCENE, 0, 0)
    obs = lobby_world.reset(trial)
    policy.reset(trial)
    commands = []
    for _ in range(6):
        u = policy.act(obs)
        commands.append(u)
        obs = lobby_world.step(u).observation
    commands = np.array(commands)
    np.testing.assert_array_equal(commands[0::2], commands[1::2])


def test_nominal_rl_config_rejects_bad_budgets():
    with pytest.raises(ValueError, match="budget"):
        RLConfig(timesteps=0)
