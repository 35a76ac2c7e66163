"""Forward joystick, random baseline, command bounds and the learned policies' action scaling."""

from types import SimpleNamespace

import numpy as np
import pytest

from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.base import ForwardPolicy, RandomPolicy, frames_chw, state_features
from teacher_drake.nominal.networks import BCNet, command_to_unit, unit_to_command

LIMITS = RobotLimits()


@pytest.mark.parametrize(("v", "a"), [(0.0, 1.0), (0.7, 0.5), (0.75, 0.0), (0.9, -1.5), (1.0, -2.0)])
def test_nominal_forward_tracks_075_with_a_01s_time_constant(v, a):
    u = ForwardPolicy().act(SimpleNamespace(robot=SimpleNamespace(speed=v)))
    assert u == pytest.approx([a, 0.0])  # (0.75 - v) / 0.1 clipped to [-2, 1]


def test_nominal_random_policy_is_seeded_per_trial_and_inside_the_bounds():
    trial = SimpleNamespace(seed=3, index=7)
    runs = []
    for _ in range(2):
        policy = RandomPolicy(hold_steps=2)
        policy.reset(trial)
        runs.append(np.array([policy.act(None) for _ in range(20)]))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.all(runs[0][0::2] == runs[0][1::2])  # held for two steps
    assert runs[0][:, 0].min() >= LIMITS.a_min and runs[0][:, 0].max() <= LIMITS.a_max
    assert np.abs(runs[0][:, 1]).max() <= LIMITS.omega_max
    other = RandomPolicy()
    other.reset(SimpleNamespace(seed=3, index=8))
    assert not np.allclose(other.act(None), runs[0][0])


def test_nominal_unit_action_scaling_round_trips():
    assert unit_to_command(np.array([-1.0, -1.0]), LIMITS) == pytest.approx([LIMITS.a_min, -LIMITS.omega_max])
    assert unit_to_command(np.array([1.0, 1.0]), LIMITS) == pytest.approx([LIMITS.a_max, LIMITS.omega_max])
    u = np.array([[0.3, -0.7], [-1.2, 1.1]])
    np.testing.assert_allclose(unit_to_command(command_to_unit(u, LIMITS), LIMITS), u, atol=1e-6)


def test_nominal_state_features_and_frame_layout():
    f = state_features(0.5, np.array([0.0, 2.0]), LIMITS)
    assert f == pytest.approx([0.5, np.log(3.0), 0.0, 1.0], abs=1e-6)
    frames = np.zeros((3, 4, 5, 3), dtype=np.uint8)
    frames[1, :, :, 2] = 9  # blue channel of the middle frame
    chw = frames_chw(frames)
    assert chw.shape == (9, 4, 5) and np.all(chw[5] == 9) and chw.sum() == 9 * 20
    with pytest.raises(ValueError, match="uint8 frames"):
        frames_chw(np.zeros((2, 4, 5, 3), dtype=np.uint8))


def test_nominal_bc_net_outputs_unit_actions_for_any_image_size():
    import torch

    net = BCNet()
    for h, w in ((40, 80), (64, 96)):
        out = net(torch.zeros(2, 9, h, w, dtype=torch.uint8), torch.zeros(2, 4))
        assert out.shape == (2, 2) and out.abs().max() <= 1.0
