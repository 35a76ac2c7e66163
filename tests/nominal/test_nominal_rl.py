"""The SAC navigation environment: Gymnasium's checker, 5 Hz holding, shaped reward arithmetic, seeding."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from teacher_drake.nominal.planner import GridMap, PlannerConfig
from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.rl import (
    DEMO_SEED_OFFSET,
    NavigationEnv,
    RewardConfig,
    RLConfig,
    RLPolicy,
    add_demonstrations,
    speed_command_to_unit,
    unit_to_speed_command,
)
from teacher_drake.world.scenarios import sample_trial
from teacher_drake.world.simulation import WorldConfig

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
    policy = RLPolicy.load(tiny_rl_file, lobby_world.config)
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


def test_nominal_rl_action_map_golden_values():
    """v_ref = v_max (x0 + 1) / 2 reached after the 0.2 s hold, a clipped to [-2, 1]; omega = 1.5 x1."""
    limits = RobotLimits()
    np.testing.assert_allclose(unit_to_speed_command(np.array([0.0, 0.0]), 0.3, 0.2, limits), [1.0, 0.0])  # (0.5 - 0.3) / 0.2
    np.testing.assert_allclose(unit_to_speed_command(np.array([0.0, 0.0]), 0.0, 0.2, limits), [1.0, 0.0])  # 2.5 clipped to a_max
    np.testing.assert_allclose(unit_to_speed_command(np.array([-1.0, 1.0]), 0.5, 0.2, limits), [-2.0, 1.5])  # -2.5 clipped to a_min
    np.testing.assert_allclose(unit_to_speed_command(np.array([0.6, -0.4]), 0.7, 0.2, limits), [0.5, -0.6])  # (0.8 - 0.7) / 0.2
    np.testing.assert_allclose(unit_to_speed_command(np.array([5.0, -5.0]), 1.0, 0.2, limits), [0.0, -1.5])  # outside the box: clipped


def test_nominal_rl_action_map_inverse_round_trips_unclipped_commands():
    limits = RobotLimits()
    rng = np.random.default_rng(0)
    for _ in range(50):
        speed, x = rng.uniform(0, 1), rng.uniform(-1, 1, 2)
        u = unit_to_speed_command(x, speed, 0.2, limits)
        if limits.a_min < u[0] < limits.a_max:
            np.testing.assert_allclose(speed_command_to_unit(u, speed, 0.2, limits), x, atol=1e-6)


def test_nominal_rl_centre_of_the_action_box_drives(env):
    """Random exploration must move the robot: the centre action cruises at v_max / 2 (the old affine map braked)."""
    env.reset(seed=1)
    for _ in range(3):
        obs, *_ = env.step(np.zeros(2, np.float32))
    assert env.world.x[3] == pytest.approx(0.5, abs=1e-9)
    assert obs["state"][0] == pytest.approx(0.5, abs=1e-6)


def test_nominal_rl_demonstrations_fill_the_replay_buffer_with_what_the_env_returned():
    from stable_baselines3.common.buffers import DictReplayBuffer

    env = NavigationEnv(SCENE, trial_seed=300, world_config=WorldConfig(time_limit_s=8.0))
    buffer = DictReplayBuffer(2000, env.observation_space, env.action_space, device="cpu")
    outcomes = add_demonstrations(buffer, env, 3, quiet=True)
    assert sum(outcomes.values()) == 3
    n = buffer.size()
    assert n > 20
    actions = buffer.actions[:n, 0]
    assert np.all(np.abs(actions) <= 1.0)
    assert np.mean(actions[:, 0]) > -0.5  # the expert drives (v_ref > v_max / 4 on average)
    # Episode ends: one per episode, time-limit ends flagged as truncations, not terminals.
    ends = np.flatnonzero(buffer.dones[:n, 0])
    assert len(ends) == 3 and ends[-1] == n - 1
    assert np.sum(buffer.timeouts[:n, 0]) == outcomes.get("TO", 0)
    # Consecutive transitions chain: next_obs of one step is obs of the next within an episode.
    np.testing.assert_array_equal(buffer.next_observations["state"][0], buffer.observations["state"][1])
    # The first episode is the demonstration trial, apart from SAC's own trials.
    trial = sample_trial(SCENE, 300 + DEMO_SEED_OFFSET, 0)
    np.testing.assert_array_equal(buffer.observations["image"][0, 0], env.reset(seed=DEMO_SEED_OFFSET)[0]["image"])
    assert env.trial == trial


def test_nominal_rl_train_command_writes_checkpoints_that_load(tmp_path, lobby_world, capsys):
    from dcbf.cli import main
    from teacher_drake.nominal.registry import load_nominal

    out = tmp_path / "rl.pt"
    argv = ["train-nominal", "rl", "--scene", SCENE, "--budget", "8", "--demos", "1", "--checkpoint-every", "4", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}" in printed and "no validation point reached: kept the final policy (step 8)" in printed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rl-4.pt", "rl-8.pt", "rl.pt"]
    policy = load_nominal(str(tmp_path / "rl-4.pt"), lobby_world)
    assert isinstance(policy, RLPolicy) and policy.hold_s == pytest.approx(0.2)
    assert main(["train-nominal", "il", "--scene", SCENE, "--demos", "3"]) == 2
    assert "for rl only" in capsys.readouterr().err


def test_nominal_rl_file_keeps_the_best_validated_policy(tiny_rl_file):
    from teacher_drake.nominal.files import read_policy_file

    training = read_policy_file(tiny_rl_file)["training"]
    history = training["validation"]
    assert [h["step"] for h in history] == [12, 24]
    best = max(history, key=lambda h: (h["SR"], h["return"]))
    assert training["step"] == best["step"] and training["return"] == best["return"]
    from dcbf.commands.train_nominal import _validation_table

    table = _validation_table(tiny_rl_file).splitlines()
    assert len(table) == 4 and sum(line.endswith(" kept") for line in table) == 1
    assert [line for line in table if line.endswith(" kept")][0].startswith(f"| {best['step']} |")


def test_nominal_rl_validation_runs_the_same_episodes_every_time(tiny_rl_file):
    """Two validations of one policy agree exactly; they are the episodes after reset(seed=VALIDATION_SEED_OFFSET)."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    from teacher_drake.nominal.rl import VALIDATION_SEED_OFFSET, validate

    world_config = WorldConfig(time_limit_s=4.0)
    vec = DummyVecEnv([lambda: NavigationEnv(SCENE, trial_seed=77, world_config=world_config)])
    model = SAC("MultiInputPolicy", vec, buffer_size=10, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    first, second = validate(model, vec, 2), validate(model, vec, 2)
    assert first == second
    # The first validation episode is trial (trial_seed + VALIDATION_SEED_OFFSET, 0); its return by hand:
    env = NavigationEnv(SCENE, trial_seed=77, world_config=world_config)
    obs, _ = env.reset(seed=VALIDATION_SEED_OFFSET)
    returns, total = [], 0.0
    while len(returns) < 2:
        action, _ = model.predict(obs, deterministic=True)
        obs, r, terminated, truncated, info = env.step(action)
        total += r
        if terminated or truncated:
            returns.append(total)
            total = 0.0
            obs, _ = env.reset()
    assert first["return"] == pytest.approx(np.mean(returns), rel=1e-6)


def test_nominal_rl_policy_refuses_a_world_whose_control_step_does_not_divide_its_hold(tiny_rl_file):
    with pytest.raises(ValueError, match="trained for another world: hold_physics_steps=4 is not a multiple of the world's 3"):
        RLPolicy.load(tiny_rl_file, WorldConfig(physics_dt_s=0.1 / 3))
    assert RLPolicy.load(tiny_rl_file, WorldConfig(physics_dt_s=0.1)).hold_s == pytest.approx(0.4)  # 4 physics steps of 0.1 s
