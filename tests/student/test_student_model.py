"""The student network: shapes, dtypes, architecture, preprocessing, the action box, the visibility head's inputs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from student_edge.model import N_FRAMES, ResidualBlock, StudentConfig, StudentNet, default_student

SMALL = StudentConfig(image_height=16, image_width=32, width=8, hidden=32, vis_hidden=16)


def _random_weights(net: StudentNet, seed: int = 0, std: float = 0.1) -> StudentNet:
    """Every parameter random (the zero-initialised last layers too), so outputs depend on every input."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * std)
    return net.eval()


def _inputs(cfg: StudentConfig, batch: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    frames = torch.randint(0, 256, (batch, N_FRAMES, cfg.image_height, cfg.image_width, 3), dtype=torch.uint8, generator=g)
    speed = torch.rand(batch, 1, generator=g) * cfg.v_max
    u_nom = torch.stack([torch.rand(batch, generator=g) * (cfg.a_max - cfg.a_min) + cfg.a_min, (torch.rand(batch, generator=g) * 2 - 1) * cfg.omega_max], 1)
    return frames, speed, u_nom


def test_shapes_and_dtypes_follow_the_contract():
    net = default_student(0)
    frames, speed, u_nom = _inputs(net.config, 5)
    u = net(frames, speed, u_nom)
    assert u.shape == (5, 2) and u.dtype == torch.float32
    feats = net.encode(frames)
    assert feats.shape == (5, 3 * 20) and feats.dtype == torch.float32
    assert net.visibility_logit(feats).shape == (5,)
    # (B, 1, 60) features serve K candidates each
    cand = u_nom[:, None, :].expand(5, 7, 2)
    assert net.act(feats[:, None], speed[:, None], cand).shape == (5, 7, 2)


def test_cnn_has_ten_conv_layers_four_residual_blocks_and_a_20d_feature():
    net = default_student(0)
    convs = [m for m in net.encoder.modules() if isinstance(m, torch.nn.Conv2d)]
    assert len(convs) == 10
    assert sum(isinstance(m, ResidualBlock) for m in net.encoder.modules()) == 4
    assert convs[0].stride == (2, 2)  # stride-2 stem
    assert net.encoder(torch.zeros(2, 3, 40, 80)).shape == (2, 20)
    assert all(isinstance(m, torch.nn.Conv2d) for m in net.modules() if "Conv" in type(m).__name__)


def test_residual_block_adds_its_input():
    """With the second conv's weights zero (its initial state) a block is relu(skip(x)); with x >= 0 that is skip(x)."""
    torch.manual_seed(0)
    x = torch.rand(2, 8, 10, 20)
    assert torch.equal(ResidualBlock(8, 1)(x), x)
    pooled = ResidualBlock(8, 2)(x)
    assert torch.allclose(pooled, torch.nn.functional.avg_pool2d(x, 2, ceil_mode=True))
    block = _random_weights(ResidualBlock(8, 1))
    inner = block.conv2(torch.relu(block.conv1(x)))
    assert torch.allclose(block(x), torch.relu(x + inner))


def test_preprocessing_is_hwc_rgb_to_normalised_nchw():
    net = default_student(0, SMALL)
    frames, _, _ = _inputs(SMALL, 2)
    x = net.preprocess(frames)
    assert x.shape == (6, 3, 16, 32)
    raw = frames.numpy().astype(np.float64)
    expect = (raw[1, 2, 5, 7, :] / 255.0 - SMALL.pixel_mean) / SMALL.pixel_std  # state 1, frame t, pixel (5, 7), RGB
    assert np.allclose(x[1 * 3 + 2, :, 5, 7].numpy(), expect, atol=1e-6)


def test_encoding_is_per_frame_and_shared():
    """Feature block k of a state is the shared encoder applied to frame k alone."""
    net = _random_weights(StudentNet(SMALL))
    frames, _, _ = _inputs(SMALL, 3)
    feats = net.encode(frames)
    for k in range(3):
        alone = net.encoder(net.preprocess(frames[:, k : k + 1].expand(-1, 3, -1, -1, -1))[::3])
        assert torch.allclose(feats[:, 20 * k : 20 * (k + 1)], alone, atol=1e-5)


def test_act_broadcast_equals_one_call_per_candidate():
    net = _random_weights(StudentNet(SMALL))
    frames, speed, u_nom = _inputs(SMALL, 4)
    feats = net.encode(frames)
    cand = torch.stack([_inputs(SMALL, 4, seed=s)[2] for s in range(1, 6)], 1)  # (4, 5, 2)
    batched = net.act(feats[:, None], speed[:, None], cand)
    for k in range(5):
        assert torch.allclose(batched[:, k], net(frames, speed, cand[:, k]), atol=1e-6)


def test_visibility_head_sees_no_speed_or_command():
    """The head's input is the image features only: its gradient w.r.t. v and u_nom is absent, and it ignores them."""
    net = _random_weights(StudentNet(SMALL))
    frames, speed, u_nom = _inputs(SMALL, 4)
    speed.requires_grad_(True)
    u_nom.requires_grad_(True)
    feats = net.encode(frames)
    logit = net.visibility_logit(feats)
    grads = torch.autograd.grad(logit.sum(), [speed, u_nom], allow_unused=True)
    assert grads == (None, None)
    assert net.vis_head[0].in_features == 3 * SMALL.feature_dim
    # while the action output does depend on both
    out = net.act(feats, speed, u_nom).sum()
    g_speed, g_u = torch.autograd.grad(out, [speed, u_nom])
    assert g_speed.abs().sum() > 0 and g_u.abs().sum() > 0


def test_untrained_student_passes_realisable_commands_through():
    net = default_student(3)
    frames, speed, u_nom = _inputs(net.config, 6)
    speed = torch.full((6, 1), 0.5)  # at 0.5 m/s the realisable box is the whole box
    assert torch.allclose(net(frames, speed, u_nom), u_nom, atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**16), st.floats(-1.0, 2.0), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0))
def test_output_lies_in_the_realisable_box(seed, v, a, omega):
    """For any weights and input: a in [max(a_min, -v/T), min(a_max, (v_max - v)/T)], |omega| <= omega_max."""
    net = _random_weights(StudentNet(SMALL), seed, std=1.0)
    frames, _, _ = _inputs(SMALL, 1, seed)
    u = net(frames, torch.tensor([[v]]), torch.tensor([[a, omega]])).detach().numpy()[0]
    vc = min(max(v, 0.0), SMALL.v_max)
    lo = max(SMALL.a_min, -vc / SMALL.control_period_s)
    hi = min(SMALL.a_max, (SMALL.v_max - vc) / SMALL.control_period_s)
    assert lo - 1e-6 <= u[0] <= hi + 1e-6 and abs(u[1]) <= SMALL.omega_max + 1e-6
    assert np.all(np.isfinite(u))


def test_config_round_trip_and_errors():
    cfg = StudentConfig(width=12, image_height=24, image_width=48)
    assert StudentConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown StudentConfig key"):
        StudentConfig.from_dict({**cfg.to_dict(), "widht": 3})
    with pytest.raises(ValueError, match="at least 8x8"):
        StudentConfig(image_height=4)
    with pytest.raises(ValueError, match="a_min < 0 < a_max"):
        StudentConfig(a_min=1.0)


def test_default_student_is_seeded_and_leaves_the_global_rng_alone():
    state = torch.random.get_rng_state()
    a, b, c = default_student(1), default_student(1), default_student(2)
    assert torch.equal(torch.random.get_rng_state(), state)
    assert torch.equal(a.encoder.stem.weight, b.encoder.stem.weight)
    assert not torch.equal(a.encoder.stem.weight, c.encoder.stem.weight)


def test_deadzone_zeroes_small_corrections_in_the_deployed_output_only():
    """Last layer set by hand: the correction is (0.02, 0.3) for every input; a dead zone of 0.05 drops the first."""
    cfg = StudentConfig(image_height=16, image_width=32, width=8, hidden=32, vis_hidden=16, deadzone=0.05)
    net = StudentNet(cfg).eval()
    with torch.no_grad():
        net.mlp[-1].bias.copy_(torch.tensor([0.02, 0.3]) / net.u_half)
    frames, _, _ = _inputs(cfg, 4)
    speed = torch.full((4, 1), 0.5)
    u_nom = torch.tensor([[0.0, 0.0], [-1.0, 0.5], [0.5, -1.0], [0.2, 1.4]])
    feats = net.encode(frames)
    assert torch.allclose(net.act(feats, speed, u_nom, clip=False) - u_nom, torch.tensor([0.02, 0.3]).expand(4, 2), atol=1e-6)
    expect = torch.stack([u_nom[:, 0], torch.clamp(u_nom[:, 1] + 0.3, max=1.5)], 1)
    assert torch.allclose(net(frames, speed, u_nom), expect, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(
    limits=st.tuples(st.floats(-3.0, -0.2), st.floats(0.2, 2.0), st.floats(0.3, 2.0), st.floats(0.3, 2.0), st.floats(0.05, 0.5)),
    v=st.floats(-0.5, 2.5),
    u=st.tuples(st.floats(-4.0, 3.0), st.floats(-3.0, 3.0)),
)
def test_graph_box_mirrors_the_robot_limits_formula(limits, v, u):
    """``StudentNet.clip_to_box`` (torch, inside the exported graph) equals clipping to ``RobotLimits.action_box``."""
    from teacher_drake.limits import RobotLimits

    a_min, a_max, omega_max, v_max, period = limits
    cfg = StudentConfig(image_height=16, image_width=32, width=8, hidden=32, vis_hidden=16, a_min=a_min, a_max=a_max, omega_max=omega_max, v_max=v_max, control_period_s=period)
    net = StudentNet(cfg)
    lo, hi = RobotLimits(a_min=a_min, a_max=a_max, omega_max=omega_max, v_max=v_max).action_box(np.array([v]), period)
    got = net.clip_to_box(torch.tensor([u], dtype=torch.float64), torch.tensor([[v]], dtype=torch.float64)).numpy()
    np.testing.assert_allclose(got, np.clip(np.array([u]), lo, hi), rtol=0, atol=1e-12)


def test_rest_hold_brakes_a_small_acceleration_at_rest_in_torch_and_in_the_onnx_file(tmp_path):
    """Correction set to zero by hand, so the deployed a is u_nom's clipped to the box: at rest (< 0.05 m/s) an a below
    rest_hold = 0.1 m/s^2 becomes the box's lowest (0 at rest, -v/T at 0.03 m/s), a larger one and a moving robot's
    are kept, omega always; the exported graph does the same."""
    import onnxruntime as ort

    from export.writer import filter_spec, write_onnx
    from student_edge.checkpoint import default_meta

    cfg = StudentConfig(image_height=16, image_width=32, width=8, hidden=32, vis_hidden=16, rest_hold=0.1)
    net = StudentNet(cfg).eval()
    with torch.no_grad():
        net.mlp[-1].weight.zero_()
        net.mlp[-1].bias.zero_()
    frames, _, _ = _inputs(cfg, 5)
    speed = torch.tensor([[0.0], [0.0], [0.03], [0.5], [0.0]])
    u_nom = torch.tensor([[0.05, 0.3], [0.5, -0.2], [0.05, 0.1], [0.05, 0.0], [-1.0, 1.0]])
    expect = torch.tensor([[0.0, 0.3], [0.5, -0.2], [-0.3, 0.1], [0.05, 0.0], [0.0, 1.0]])
    assert torch.allclose(net(frames, speed, u_nom), expect, atol=1e-6)
    off = StudentNet(StudentConfig(image_height=16, image_width=32, width=8, hidden=32, vis_hidden=16)).eval()
    off.load_state_dict(net.state_dict())
    assert torch.allclose(off(frames, speed, u_nom)[[0, 2], 0], torch.tensor([0.05, 0.05]), atol=1e-6)
    path = write_onnx(net, filter_spec(default_meta(cfg), cfg), tmp_path / "hold.onnx")
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]
    got = session.run(None, dict(zip(names, (frames.numpy(), speed.numpy(), u_nom.numpy()))))[0]
    np.testing.assert_allclose(got, expect.numpy(), atol=1e-5)
    with pytest.raises(ValueError, match="rest_hold"):
        StudentConfig(rest_hold=-0.1)
