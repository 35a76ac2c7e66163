"""The safe-set head's projection and set loss: a reference QP (Clarabel) for random polygons, the projection's
properties, the ONNX graph of the same function, and the set loss against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from student_edge.model import StudentConfig, default_student
from student_edge.safe_set import SET_TEMPERATURE, admissibility_logit, physical_rows, project, set_loss
from teacher_drake.cbf.qp import solve_cbf_qp_reference
from teacher_drake.limits import RobotLimits

LIMITS = RobotLimits()
PERIOD = 0.1


@st.composite
def problems(draw, max_rows: int = 5):
    """K half-planes G u >= b (physical units), a realisable box at a drawn speed, a command, a fallback yaw rate."""
    k = draw(st.integers(0, max_rows))
    angles = draw(st.lists(st.floats(0.0, 2 * math.pi), min_size=k, max_size=k))
    scales = draw(st.lists(st.floats(0.2, 2.0), min_size=k, max_size=k))
    b = draw(st.lists(st.floats(-2.5, 1.5), min_size=k, max_size=k))
    G = np.array([[s * math.cos(a), s * math.sin(a)] for a, s in zip(angles, scales)]).reshape(k, 2)
    v = draw(st.floats(0.0, 1.0))
    lo, hi = LIMITS.action_box(np.array(v), PERIOD)
    u = np.array([draw(st.floats(-3.0, 2.0)), draw(st.floats(-2.5, 2.5))])
    omega = draw(st.floats(-2.0, 2.0))
    return u, G, np.array(b, dtype=np.float64).reshape(k), lo, hi, omega


def _torch_project(u, G, b, lo, hi, omega, dtype=torch.float64):
    t = lambda x: torch.as_tensor(np.asarray(x), dtype=dtype)  # noqa: E731
    return project(t(u), t(G), t(b), t(lo), t(hi), t([omega])).numpy()


def _reference(u, G, b, lo, hi):
    res = solve_cbf_qp_reference(u[None], G[None], b[None], lo, hi)
    return res.ok[0], res.u[0]


def _decided(G, b, lo, hi, margin: float = 1e-6) -> bool:
    """Whether emptiness is clear beyond solver tolerance: the set stays (non-)empty with every row and box side
    moved by ``margin`` either way. A set thinner than that (two near-parallel rows meeting at a box edge) is
    empty in exact arithmetic where the reference QP, at its 1e-8 tolerance, may call it feasible."""
    tight = _reference(np.zeros(2), G, b + margin, lo + margin, hi - margin)[0] if np.all(hi - lo > 2 * margin) else False
    loose = _reference(np.zeros(2), G, b - margin, lo - margin, hi + margin)[0]
    return bool(tight) == bool(loose)


def _expected_fallback(lo, hi, omega):
    return np.array([lo[0], min(max(omega, lo[1]), hi[1])])


@settings(max_examples=300, deadline=None)
@given(problems())
def test_projection_equals_the_reference_qp(problem):
    u, G, b, lo, hi, omega = problem
    assume(_decided(G, b, lo, hi))
    ok, ref = _reference(u, G, b, lo, hi)
    out = _torch_project(u, G, b, lo, hi, omega)
    if ok:
        np.testing.assert_allclose(out, ref, atol=1e-5)
    else:  # an empty set brakes at the box's lowest a with the given yaw rate
        np.testing.assert_array_equal(out, _expected_fallback(lo, hi, omega))


@settings(max_examples=200, deadline=None)
@given(problems(), st.floats(-3.0, 2.0), st.floats(-2.5, 2.5))
def test_projection_is_idempotent_and_non_expansive(problem, a2, w2):
    u, G, b, lo, hi, omega = problem
    p1 = _torch_project(u, G, b, lo, hi, omega)
    assert np.array_equal(_torch_project(p1, G, b, lo, hi, omega), p1)  # P(P(u)) = P(u), bit for bit
    u2 = np.array([a2, w2])
    p2 = _torch_project(u2, G, b, lo, hi, omega)
    assert np.linalg.norm(p1 - p2) <= np.linalg.norm(u - u2) + 1e-9


@settings(max_examples=200, deadline=None)
@given(problems(), st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_a_command_inside_the_set_passes_bit_exactly(problem, s, t):
    u, G, b, lo, hi, omega = problem
    ok, _ = _reference(u, G, b, lo, hi)
    assume(ok)
    inner = _torch_project(u, G, b, lo, hi, omega)  # a feasible point; move it towards another by (s, t)
    corner = _torch_project(np.array([lo[0] + s * (hi[0] - lo[0]), lo[1] + t * (hi[1] - lo[1])]), G, b, lo, hi, omega)
    mid = (0.5 * (inner + corner)).astype(np.float32)
    margin = G @ mid.astype(np.float64) - b
    assume(np.all(margin > 1e-6) and np.all(mid >= lo + 1e-6) and np.all(mid <= hi - 1e-6))
    for dtype in (torch.float32, torch.float64):
        assert np.array_equal(_torch_project(mid, G, b, lo, hi, omega, dtype), mid.astype(np.float32 if dtype == torch.float32 else np.float64))


def test_a_float32_command_1e_3_outside_a_row_is_moved_onto_it():
    """Row 2a + omega >= 1.5 and u = (0.4995, 0.5): G u - b = -1e-3. The rounding tolerance in float32 is
    64 eps (1 + |b| + |G_a u_a| + |G_omega u_omega|) = 64 * 1.19e-7 * 4.0 = 3.0e-5, thirty times smaller, so u is
    moved along G onto the line, by (b - G u) / |G|^2 = 2e-4 times G: to (0.4999, 0.5002), on the line to float32
    rounding. (A tolerance a hundred times looser, 3.0e-3, would let u pass untouched.)"""
    G, b = np.array([[2.0, 1.0]]), np.array([1.5])
    lo, hi = LIMITS.action_box(np.array(0.6), PERIOD)
    u = np.array([0.4995, 0.5], np.float32)
    assert G @ u.astype(np.float64) - b == pytest.approx(-1e-3, abs=1e-7)
    out = _torch_project(u, G, b, lo, hi, 0.0, torch.float32)
    np.testing.assert_allclose(out, [0.4999, 0.5002], atol=2e-6)
    assert abs(float(G[0] @ out.astype(np.float64) - b[0])) < 5e-6
    np.testing.assert_allclose(_torch_project(u, G, b, lo, hi, 0.0), [0.4999, 0.5002], atol=1e-7)  # float64 alike


def test_an_empty_set_brakes_with_the_fallback_yaw_rate():
    """Two half-planes a >= 0.5 and a <= -0.5 cannot both hold: full braking (the box's lowest a), the given yaw rate."""
    G = np.array([[1.0, 0.0], [-1.0, 0.0]])
    b = np.array([0.5, 0.5])
    for v in (0.0, 0.05, 0.6):
        lo, hi = LIMITS.action_box(np.array(v), PERIOD)
        out = _torch_project(np.array([0.3, 0.2]), G, b, lo, hi, 0.7)
        assert out[0] == lo[0] == max(-2.0, -v / PERIOD) and out[1] == 0.7
    lo, hi = LIMITS.action_box(np.array(0.6), PERIOD)
    assert _torch_project(np.array([0.3, 0.2]), G, b, lo, hi, 9.0)[1] == 1.5  # the yaw rate is clipped to the box


class _Projection(torch.nn.Module):
    def forward(self, u_nom, G, b, u_lo, u_hi, omega):
        return project(u_nom, G, b, u_lo, u_hi, omega)


@pytest.fixture(scope="module")
def projection_session(tmp_path_factory):
    """The projection alone as an ONNX graph (K = 4 rows, dynamic batch), run by onnxruntime."""
    import onnxruntime as ort

    path = tmp_path_factory.mktemp("proj") / "projection.onnx"
    n = 3
    example = (torch.zeros(n, 2), torch.ones(n, 4, 2), torch.zeros(n, 4), -torch.ones(n, 2), torch.ones(n, 2), torch.zeros(n, 1))
    names = ["u_nom", "G", "b", "u_lo", "u_hi", "omega"]
    batch = torch.export.Dim("batch")
    torch.onnx.export(_Projection().eval(), example, str(path), input_names=names, output_names=["u_safe"], dynamic_shapes={k: {0: batch} for k in names}, dynamo=True, opset_version=18, verbose=False)
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def _well_conditioned(G: np.ndarray) -> bool:
    """Every pair of lines (the box's included) crosses at more than ~3 degrees: float32 vertices stay within 1e-5."""
    normals = np.vstack([G / np.linalg.norm(G, axis=1, keepdims=True), [[1.0, 0.0], [0.0, 1.0]]])
    cross = np.abs(normals[:, None, 0] * normals[None, :, 1] - normals[:, None, 1] * normals[None, :, 0])
    return bool(np.all(cross[np.triu_indices(len(normals), 1)] > 0.05))


@settings(max_examples=150, deadline=None)
@given(problems(max_rows=4))
def test_onnx_projection_equals_the_reference_qp(projection_session, problem):
    u, G, b, lo, hi, omega = problem
    assume(_well_conditioned(G) and _decided(G, b, lo, hi))
    # pad to the graph's four rows with rows that always hold (0 . u >= -1)
    pad = 4 - G.shape[0]
    Gp = np.vstack([G, np.zeros((pad, 2))]).astype(np.float32)
    bp = np.concatenate([b, -np.ones(pad)]).astype(np.float32)
    f32 = [np.float32(x) for x in (u, lo, hi)]
    # A command within float32 rounding of a row's line (the graph's tolerance, at most ~7e-5 in slack here) is
    # inside to the graph and may be outside to the float64 reference, which then moves it by slack / |G|: up to
    # 4e-4 for the weakest rows drawn. Either answer is right there, so such commands are not compared.
    assume(np.all(np.abs(G.astype(np.float32).astype(np.float64) @ f32[0].astype(np.float64) - b.astype(np.float32)) > 1e-4))
    ok, ref = _reference(f32[0].astype(np.float64), Gp.astype(np.float64), bp.astype(np.float64), f32[1].astype(np.float64), f32[2].astype(np.float64))
    feed = {"u_nom": f32[0][None], "G": Gp[None], "b": bp[None], "u_lo": f32[1][None], "u_hi": f32[2][None], "omega": np.float32([[omega]])}
    out = projection_session.run(["u_safe"], feed)[0][0]
    if ok:
        np.testing.assert_allclose(out, ref, atol=1e-5)
    else:
        np.testing.assert_allclose(out, _expected_fallback(f32[1], f32[2], np.float32(omega)), atol=0)


def test_the_set_loss_equals_hand_computed_values():
    """One state, two half-planes in normalised units, three grid points: margins, smooth minimum, BCE by hand."""
    normal = torch.tensor([[[1.0, 0.0], [0.0, 1.0]]], dtype=torch.float64)  # a >= -0.5 (normalised), omega >= 0
    offset = torch.tensor([[-0.5, 0.0]], dtype=torch.float64)
    z = torch.tensor([[0.0, 0.1], [-1.0, 0.5], [0.5, -0.2]], dtype=torch.float64)
    admissible = torch.tensor([[True, False, False]])
    tau = SET_TEMPERATURE
    # margins (n . z - c): point 0: (0.5, 0.1); point 1: (-0.5, 0.5); point 2: (1.0, -0.2)
    logits = [-math.log(math.exp(-0.5 / tau) + math.exp(-0.1 / tau)), -math.log(math.exp(0.5 / tau) + math.exp(-0.5 / tau)), -math.log(math.exp(-1.0 / tau) + math.exp(0.2 / tau))]
    np.testing.assert_allclose(admissibility_logit(normal, offset, z)[0].numpy(), logits, rtol=1e-12)
    bce = [math.log1p(math.exp(-logits[0])), math.log1p(math.exp(logits[1])), math.log1p(math.exp(logits[2]))]
    all_points = torch.ones(1, 3, dtype=torch.bool)
    assert set_loss(normal, offset, z, admissible, all_points).item() == pytest.approx(sum(bce) / 3, rel=1e-12)
    # a point outside the state's realisable box (mask False) does not count
    assert set_loss(normal, offset, z, admissible, torch.tensor([[True, False, True]])).item() == pytest.approx((bce[0] + bce[2]) / 2, rel=1e-12)


def test_physical_rows_are_the_normalised_half_planes():
    """n . (u - mid) / half >= c  <=>  G u >= b, checked at random points with a box whose axes differ in range."""
    rng = np.random.default_rng(0)
    normal = torch.tensor(rng.normal(size=(6, 2)))
    normal = normal / normal.norm(dim=1, keepdim=True)
    offset = torch.tensor(rng.uniform(-1, 1, 6))
    mid, half = torch.tensor([-0.5, 0.0], dtype=torch.float64), torch.tensor([1.5, 0.75], dtype=torch.float64)
    G, b = physical_rows(normal, offset, mid, half)
    u = torch.tensor(rng.uniform(-3, 3, (50, 2)))
    lhs = ((u[:, None, :] - mid) / half * normal).sum(-1) - offset
    np.testing.assert_allclose((u[:, None, :] * G).sum(-1) - b, lhs, atol=1e-12)


def test_untrained_safe_set_student_is_the_box_clip_and_never_sees_u_nom_in_its_head():
    net = default_student(0, StudentConfig(image_height=16, image_width=32, width=8, hidden=32, vis_hidden=16, head="safe-set"))
    g = torch.Generator().manual_seed(1)
    frames = torch.randint(0, 256, (6, 3, 16, 32, 3), dtype=torch.uint8, generator=g)
    speed = torch.rand(6, 1, generator=g)
    u = torch.rand(6, 2, generator=g) * 4 - 2
    assert torch.equal(net(frames, speed, u), net.clip_to_box(u, speed))
    feats = net.encode(frames)
    assert net.set_head[0].in_features == feats.shape[1] + 1  # 60 image features and v, no u_nom
    pred = net.safe_set(feats, speed)
    assert pred.normal.shape == (6, 4, 2) and pred.offset.shape == (6, 4) and pred.omega_fallback.shape == (6, 1)
