"""SAFER-Splat-like filter: rows against finite differences of the true motion, the QP against Clarabel,
the range cut-off exact, the braking fallback, fail-safe inputs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from teacher_drake.baselines.ellipses import cover_scene
from teacher_drake.baselines.safer_splat import SaferSplatConfig, SaferSplatFilter, barrier_rows, rows_beyond_range_slack
from teacher_drake.policy import SafetyFilter
from teacher_drake.cbf.qp import braking_fallback, solve_cbf_qp, solve_cbf_qp_reference
from teacher_drake.world.robot import integrate
from teacher_drake.world.scene import load_scene
from teacher_drake.world.scene_geometry import Footprints

CFG = SaferSplatConfig()


@pytest.fixture(scope="module")
def lobby():
    scene, _ = load_scene("lobby")
    return scene, SaferSplatFilter(scene), Footprints.from_scene(scene)


def _free_states(fp: Footprints, rng: np.random.Generator, n: int, clearance: float = 0.3) -> np.ndarray:
    """n robot states with the centre inside the boundary and ``clearance`` m clear of every obstacle."""
    lo, hi = fp.boundary.min(axis=0), fp.boundary.max(axis=0)
    out = []
    while len(out) < n:
        p = rng.uniform(lo, hi, (4 * n, 2))
        ok = fp.inside_boundary(p) & (fp.signed_distance(p) > clearance)
        out.extend(p[ok].tolist())
    p = np.array(out[:n])
    return np.column_stack([p, rng.uniform(-np.pi, np.pi, n), rng.uniform(0.0, 1.0, n)])


def test_is_a_safety_filter(lobby):
    assert isinstance(lobby[1], SafetyFilter)


def test_rows_are_the_second_order_condition_along_the_true_motion(lobby):
    """G u - b = h'' + (alpha1 + alpha2) h' + alpha1 alpha2 h along the exact unicycle motion under constant u."""
    scene, filt, fp = lobby
    rng = np.random.default_rng(0)
    x0 = _free_states(fp, rng, 30)
    x0[:, 3] = rng.uniform(0.2, 0.8, 30)  # speed stays inside (0, v_max) over the difference steps
    eps = 1e-4
    for x in x0:
        u = np.array([rng.uniform(-2.0, 1.0), rng.uniform(-1.5, 1.5)])
        prims = filt.visible_primitives(x[:2], np.array([x[0] + 1.5, x[1]]), 0.25)
        G, b, h0 = barrier_rows(x, prims, CFG)
        h1 = barrier_rows(integrate(x, u, eps, 1.0), prims, CFG)[2]
        h2 = barrier_rows(integrate(x, u, 2 * eps, 1.0), prims, CFG)[2]
        dh = (-3 * h0 + 4 * h1 - h2) / (2 * eps)
        ddh = (h0 - 2 * h1 + h2) / eps**2
        expected = ddh + (CFG.alpha1 + CFG.alpha2) * dh + CFG.alpha1 * CFG.alpha2 * h0
        # the forward second difference is first-order accurate: O(eps |h'''|)
        np.testing.assert_allclose(G @ u - b, expected, atol=2e-3)


def test_qp_matches_clarabel_on_random_rows(lobby):
    scene, filt, fp = lobby
    rng = np.random.default_rng(1)
    xs = _free_states(fp, rng, 120, clearance=0.15)
    rows = [barrier_rows(x, filt.visible_primitives(x[:2], x[:2] + rng.uniform(-3, 3, 2), 0.25), CFG) for x in xs]
    n = max(len(r[1]) for r in rows)
    G = np.zeros((len(xs), n, 2))
    b = np.full((len(xs), n), -np.inf)
    for k, (g, bb, _) in enumerate(rows):
        G[k, : len(bb)], b[k, : len(bb)] = g, bb
    u_nom = np.column_stack([rng.uniform(-3.0, 2.0, len(xs)), rng.uniform(-2.5, 2.5, len(xs))])
    ours = solve_cbf_qp(u_nom, G, b, CFG.limits.u_min, CFG.limits.u_max)
    ref = solve_cbf_qp_reference(u_nom, G, b, CFG.limits.u_min, CFG.limits.u_max, "clarabel")
    assert np.array_equal(ours.ok, ref.ok) and 0.5 < ours.ok.mean() < 1.0
    np.testing.assert_allclose(ours.u[ours.ok], ref.u[ours.ok], atol=1e-6)
    slack = np.einsum("bnk,bk->bn", G[ours.ok], ours.u[ours.ok]) - b[ours.ok]
    assert slack.min() >= -1e-9  # every row met by the answer


def test_range_cut_off_changes_nothing(lobby, obs_at):
    """Rows beyond range_m can never bind at the defaults, so the filter equals one that sees the whole map."""
    scene, filt, fp = lobby
    assert rows_beyond_range_slack(CFG)
    whole = SaferSplatFilter(scene, replace(CFG, range_m=1e6))
    rng = np.random.default_rng(2)
    for x in _free_states(fp, rng, 40):
        obs = obs_at(x, p_WH=x[:2] + rng.uniform(-2, 2, 2))
        u_nom = np.array([rng.uniform(-2.0, 1.0), rng.uniform(-1.5, 1.5)])
        a, b = filt.step(obs, u_nom), whole.step(obs, u_nom)
        assert a.rows < b.rows
        np.testing.assert_allclose(a.u_safe, b.u_safe, atol=1e-12)


def test_human_row_uses_its_true_position_without_velocity(yard, obs_at):
    filt = SaferSplatFilter(yard)
    x = np.array([-2.0, 0.0, 0.0, 0.8])
    step = filt.step(obs_at(x, p_WH=np.array([-0.9, 0.0])), np.array([1.0, 0.0]))
    # h = |p - p_H| - r_H - r = 1.1 - 0.25 - 0.25
    assert step.min_h == pytest.approx(0.6, abs=1e-12) and step.intervened and step.u_safe[0] < 0.0


def test_safe_command_passes_unchanged(yard, obs_at):
    filt = SaferSplatFilter(yard)
    step = filt.step(obs_at([-4.0, 0.0, np.pi, 0.3]), np.array([0.2, 0.1]))  # driving away from the block
    assert step.feasible and not step.intervened and np.array_equal(step.u_safe, [0.2, 0.1])


def test_infeasible_brakes_like_the_teacher(yard, obs_at):
    filt = SaferSplatFilter(yard)
    x = np.array([1.2, 0.0, 0.0, 1.0])  # 0.5 m from the block's face at full speed: braking cannot hold h
    step = filt.step(obs_at(x), np.array([0.5, 0.3]))
    assert not step.feasible and step.reason == "infeasible"
    G, b, _ = barrier_rows(x, filt.visible_primitives(x[:2], np.array([-5.0, 3.5]), 0.25), CFG)
    np.testing.assert_array_equal(step.u_safe, braking_fallback(G, b, CFG.limits.u_min, CFG.limits.u_max, omega_nom=0.3))
    assert step.u_safe[0] == CFG.limits.a_min


def test_non_finite_input_brakes_and_bad_shape_raises(yard, obs_at):
    filt = SaferSplatFilter(yard)
    u, info = filt.filter(obs_at([0.0, 0.0, 0.0, 0.5]), np.array([np.nan, 0.0]))
    assert np.array_equal(u, [CFG.limits.a_min, 0.0]) and not info["feasible"] and info["reason"] == "non-finite input: u_nom"
    u, info = filt.filter(obs_at([0.0, np.inf, 0.0, 0.5]), np.array([0.0, 0.0]))
    assert info["reason"] == "non-finite input: x"
    with pytest.raises(ValueError, match="shape"):
        filt.filter(obs_at([0.0, 0.0, 0.0, 0.5]), np.zeros(3))


def test_primitives_are_the_scene_cover(yard):
    filt = SaferSplatFilter(yard)
    ref = cover_scene(yard)
    assert len(filt.primitives) == len(ref) == 6  # the 0.6 x 1.2 block in 2 x 3 cells of 0.3 x 0.4 m
    np.testing.assert_array_equal(filt.primitives.centers, ref.centers)
