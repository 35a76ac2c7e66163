"""What a trained policy file holds: RL keeps the best validated network (checked on the weights, not the
metadata), and an IL file acts exactly as the network that training left in memory."""

import numpy as np
import pytest
import torch

from teacher_drake.nominal import il as il_module
from teacher_drake.nominal.files import read_policy_file
from teacher_drake.nominal.il import ILConfig, ILPolicy, train_il
from teacher_drake.nominal.rl import NavigationEnv, RLConfig, RLPolicy, train_rl, validate
from teacher_drake.world.scenarios import sample_trials
from teacher_drake.world.simulation import WorldConfig

SCENE = "lobby"  # the built-in scene of the conftest fixtures
WORLD = WorldConfig(time_limit_s=3.0)
RL = RLConfig(
    timesteps=24, learning_starts=8, batch_size=8, buffer_size=256, width=8, features=16, net_arch=(32,),
    demo_episodes=1, validate_every=8, validation_episodes=1, seed=1,
)
"""Validations at steps 8, 16 and 24; with this seed the best is step 16 (returns 0.267, 0.279, 0.267 when written)."""


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # deterministic, and fair to the other engineers' cores
    yield
    torch.set_num_threads(threads)


def _actions(policy, world, trials, steps=4):
    """Commands of ``policy`` along a fixed rollout of zero commands (the same observations for every policy)."""
    out = []
    for trial in trials:
        obs = world.reset(trial)
        policy.reset(trial)
        for _ in range(steps):
            out.append(policy.act(obs))
            obs = world.step(np.zeros(2)).observation
    return np.array(out)


def test_rl_file_holds_the_weights_of_the_best_validation(tmp_path, lobby_world, one_thread):
    from stable_baselines3.common.vec_env import DummyVecEnv

    out = train_rl(SCENE, tmp_path / "rl.pt", RL, world_config=WORLD, checkpoint_every=RL.validate_every, quiet=True)
    # The checkpoint of step k is the network validated at step k (both happen after the same agent step).
    steps = [8, 16, 24]
    checkpoints = {k: RLPolicy.load(tmp_path / f"rl-{k}.pt", WORLD) for k in steps}
    vec = DummyVecEnv([lambda: NavigationEnv(SCENE, world_config=WORLD, reward=RL.reward, hold_physics_steps=RL.hold_physics_steps, trial_seed=RL.trial_seed)])
    scores = {k: validate(policy.sac_policy, vec, RL.validation_episodes) for k, policy in checkpoints.items()}
    best = max(steps, key=lambda k: (scores[k]["SR"], scores[k]["return"]))  # first of equals, as training keeps it
    assert best != steps[-1], f"this seed's best validation is the final policy, so the test cannot tell them apart: {scores}"

    saved = RLPolicy.load(out, WORLD)
    saved_weights = read_policy_file(out)["weights"]
    best_weights = read_policy_file(tmp_path / f"rl-{best}.pt")["weights"]
    assert saved_weights.keys() == best_weights.keys()
    assert all(torch.equal(saved_weights[k], best_weights[k]) for k in saved_weights)
    trials = sample_trials(SCENE, 0, 2)
    acted = _actions(saved, lobby_world, trials)
    np.testing.assert_array_equal(acted, _actions(checkpoints[best], lobby_world, trials))
    assert not np.array_equal(acted, _actions(checkpoints[steps[-1]], lobby_world, trials))
    # The file's history is what the checkpoints score.
    history = read_policy_file(out)["training"]["validation"]
    assert [h["step"] for h in history] == steps
    for h in history:
        assert (h["SR"], h["return"]) == pytest.approx((scores[h["step"]]["SR"], scores[h["step"]]["return"]), rel=1e-9)


def test_il_file_acts_as_the_trained_network_in_memory(tmp_path, lobby_world, monkeypatch, one_thread):
    trained = []
    fit = il_module._fit

    def keep_the_network(net, *args, **kwargs):  # the real training step; only remembers which network it trained
        trained.append(net)
        return fit(net, *args, **kwargs)

    monkeypatch.setattr(il_module, "_fit", keep_the_network)
    config = ILConfig(expert_episodes=2, dagger_iterations=0, epochs=2, width=8, features=16, batch_size=32)
    path = train_il(SCENE, tmp_path / "il.pt", config, world_config=WorldConfig(time_limit_s=4.0), quiet=True)
    assert len(trained) == 1
    in_memory = ILPolicy(trained[0], tuple(read_policy_file(path)["image_shape"]))
    loaded = ILPolicy.load(path)
    for p, q in zip(loaded.net.parameters(), in_memory.net.parameters(), strict=True):
        assert torch.equal(p, q)
    trials = sample_trials(SCENE, 0, 2)
    np.testing.assert_array_equal(_actions(loaded, lobby_world, trials), _actions(in_memory, lobby_world, trials))
