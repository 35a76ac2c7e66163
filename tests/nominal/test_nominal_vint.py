"""The ViNT adapter: waypoint-to-command mapping by hand, model loading (TorchScript, ONNX), frame context."""

import math
import warnings
from types import SimpleNamespace

import numpy as np
import onnx
import pytest
import torch

from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.vint import (
    VintConfig,
    VintPolicy,
    goal_pose,
    load_waypoint_model,
    preprocess,
    waypoint_to_velocity,
    waypoints_to_command,
)

CFG = VintConfig()  # max_v 0.8 m/s, rate 4 Hz: waypoint spacing 0.2 m, dt 0.25 s
LIMITS = RobotLimits()  # omega_max 1.5 rad/s, a in [-2, 1]


@pytest.mark.parametrize(
    ("waypoint", "v", "omega"),
    [
        ((0.5, 0.0), 0.4, 0.0),  # dx = 0.1 m -> v = 0.1 / 0.25
        ((1.0, 0.1), 0.8, math.atan(0.1) / 0.25),  # dx = 0.2 m, dy = 0.02 m
        ((2.0, 0.0), 0.8, 0.0),  # v = 1.6 clipped to max_v
        ((0.0, 0.3), 0.0, 1.5),  # sideways: pi / (2 dt) = 6.28 clipped to omega_max
        ((0.0, -0.3), 0.0, -1.5),
        ((0.0, 0.0, math.cos(0.2), math.sin(0.2)), 0.0, 0.2 / 0.25),  # turn on the spot to the heading
        ((0.0, 0.0), 0.0, 0.0),
        ((-1.0, 0.0), 0.0, 0.0),  # behind: v = -0.8 clipped to 0, atan(0) = 0
    ],
)
def test_nominal_vint_waypoint_to_velocity_matches_hand_computed_values(waypoint, v, omega):
    assert waypoint_to_velocity(np.array(waypoint), CFG, LIMITS) == pytest.approx((v, omega), abs=1e-12)


def test_nominal_vint_third_waypoint_becomes_an_acceleration_reference():
    waypoints = np.zeros((5, 2))
    waypoints[2] = (0.5, 0.0)  # v_cmd = 0.4 m/s
    waypoints[0] = (9.0, 9.0)  # must be ignored
    u = waypoints_to_command(waypoints, speed=0.5, config=CFG, limits=LIMITS)
    assert u == pytest.approx([(0.4 - 0.5) / CFG.speed_tau_s, 0.0])
    u = waypoints_to_command(waypoints, speed=0.0, config=CFG, limits=LIMITS)
    assert u == pytest.approx([LIMITS.a_max, 0.0])  # 0.4 / 0.3 = 1.33 clipped to a_max
    with pytest.raises(ValueError, match="expected waypoints"):
        waypoints_to_command(np.zeros((4, 2)), 0.0, CFG, LIMITS)


def test_nominal_vint_preprocess_normalises_like_imagenet():
    white = np.full((2, 40, 80, 3), 255, dtype=np.uint8)
    x = preprocess(white, CFG)
    assert x.shape == (1, 6, CFG.image_height, CFG.image_width) and x.dtype == np.float32
    expected = (1.0 - np.array([0.485, 0.456, 0.406])) / np.array([0.229, 0.224, 0.225])
    assert x[0, :3, 10, 10] == pytest.approx(expected, rel=1e-6)
    assert x[0, 3:, 10, 10] == pytest.approx(expected, rel=1e-6)


def _inputs(seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(1, 18, 64, 85)).astype(np.float32)
    goal = rng.normal(size=(1, 3, 64, 85)).astype(np.float32)
    return obs, goal


def test_nominal_vint_loads_torchscript_and_onnx_with_the_same_answer(tmp_path, tiny_vint_model):
    model = tiny_vint_model
    obs, goal = _inputs()
    with torch.no_grad():
        reference = model(torch.from_numpy(obs), torch.from_numpy(goal))[1][0].numpy()
    ts_path = tmp_path / "vint.ts"
    onnx_path = tmp_path / "vint.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # TorchScript and the legacy ONNX exporter (needs no onnxscript)
        torch.jit.script(model).save(str(ts_path))
        torch.onnx.export(
            model, (torch.from_numpy(obs), torch.from_numpy(goal)), str(onnx_path), dynamo=False,
            input_names=["obs_images", "goal_image"], output_names=["dist", "waypoints"],
        )
    onnx.checker.check_model(str(onnx_path))
    for path in (ts_path, onnx_path):
        waypoints = load_waypoint_model(path)(obs, goal)
        assert waypoints.shape == (5, 4)
        np.testing.assert_allclose(waypoints, reference, atol=1e-5)
    # An ONNX graph with fixed sizes that disagree with the config is refused.
    with pytest.raises(ValueError, match="config expects"):
        load_waypoint_model(onnx_path, VintConfig(image_width=96))


def test_nominal_vint_rejects_files_that_are_not_models(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a TorchScript model"):
        load_waypoint_model(junk)
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a loadable ONNX model"):
        load_waypoint_model(tmp_path / "junk.onnx")
    with pytest.raises(ValueError, match="no such"):
        load_waypoint_model(tmp_path / "missing.onnx")


def test_nominal_vint_policy_context_and_goal_image():
    """Frames t = 0..N carry their step number; the context must pick t, t-3, ..., t-15, the oldest repeating."""
    seen = {}

    def model(obs_images, goal_image):
        seen["obs"], seen["goal"] = obs_images, goal_image
        w = np.zeros((5, 2))
        w[2] = (0.5, 0.0)
        return w

    rendered = []

    def renderer(trial, pose):
        rendered.append(pose)
        return np.zeros((40, 80, 3), dtype=np.uint8)

    policy = VintPolicy(model, renderer)
    trial = SimpleNamespace(scene="s", start=(0.0, 0.0, 0.0), goal=(3.0, 4.0), seed=0, index=0)
    policy.reset(trial)
    assert rendered[0] == pytest.approx([3.0, 4.0, math.atan2(4.0, 3.0)])
    assert goal_pose(trial) == pytest.approx(rendered[0])
    for t in range(8):
        frames = np.full((3, 40, 80, 3), t, dtype=np.uint8)
        u = policy.act(SimpleNamespace(robot=SimpleNamespace(frames=frames, speed=0.4)))
    assert u == pytest.approx([0.0, 0.0])  # v_cmd 0.4 = v
    assert [int(f[0, 0, 0]) for f in policy.context()] == [0, 0, 0, 1, 4, 7]
    assert seen["obs"].shape == (1, 18, 64, 85) and seen["goal"].shape == (1, 3, 64, 85)
