"""Exact batched CBF-QP: cases solvable by hand, Clarabel on random batches, invariants, the fallback."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teacher_drake.cbf import verification
from teacher_drake.cbf.qp import braking_fallback, solve_cbf_qp, solve_cbf_qp_indexed, solve_cbf_qp_reference

LO = np.array([-2.0, -1.5])
HI = np.array([1.0, 1.5])


def solve(u_nom, G, b):
    return solve_cbf_qp(np.atleast_2d(u_nom), np.asarray(G, float)[None], np.asarray(b, float)[None], LO, HI)


def test_unconstrained_returns_u_nom():
    res = solve([0.3, -0.4], [[1.0, 0.0], [0.0, 0.0]], [-1.0, -np.inf])
    assert res.ok[0] and np.array_equal(res.u[0], [0.3, -0.4])


def test_box_clips():
    res = solve([3.0, -2.0], [[0.0, 0.0]], [-np.inf])
    assert np.array_equal(res.u[0], [1.0, -1.5])


def test_one_active_row_is_the_projection():
    # a + omega >= 1 from u_nom = 0: projection onto the line is (0.5, 0.5).
    res = solve([0.0, 0.0], [[1.0, 1.0]], [1.0])
    np.testing.assert_allclose(res.u[0], [0.5, 0.5], atol=1e-15)


def test_vertex_of_two_rows():
    # a - omega >= 0.5 and a + omega >= 0.5 from u_nom = (-1, 0): projections onto either line violate the
    # other, so the answer is their crossing (0.5, 0).
    res = solve([-1.0, 0.0], [[1.0, -1.0], [1.0, 1.0]], [0.5, 0.5])
    np.testing.assert_allclose(res.u[0], [0.5, 0.0], atol=1e-15)


def test_vertex_of_row_and_box():
    # a + omega >= 2 with a <= 1: projection (1.15, 0.85) leaves the box, optimum (1, 1).
    res = solve([0.5, 0.2], [[1.0, 1.0]], [2.0])
    np.testing.assert_allclose(res.u[0], [1.0, 1.0], atol=1e-15)


def test_infeasible_is_flagged_not_u_nom():
    res = solve([0.0, 0.0], [[1.0, 0.0]], [1.5])  # a >= 1.5 > a_max
    assert not res.ok[0] and np.all(np.isnan(res.u[0]))
    res = solve([0.0, 0.0], [[1.0, 0.0], [-1.0, 0.0]], [0.5, 0.0])  # a >= 0.5 and a <= 0
    assert not res.ok[0]
    res = solve([0.0, 0.0], [[0.0, 0.0]], [0.1])  # 0 >= 0.1
    assert not res.ok[0]
    assert solve([0.0, 0.0], [[0.0, 0.0]], [-0.1]).ok[0]


def test_random_batch_matches_clarabel():
    rng = np.random.default_rng(7)
    u_nom, G, b = verification.random_qp_rows(rng, 300, 10)
    G[:100] = rng.normal(size=(100, 10, 2))
    b[:100] = rng.normal(size=(100, 10)) - 1.0
    ours = solve_cbf_qp(u_nom, G, b, LO, HI)
    ref = solve_cbf_qp_reference(u_nom, G, b, LO, HI)
    assert np.array_equal(ours.ok, ref.ok)
    assert 0 < ours.ok.sum() < 300
    assert np.max(np.abs(ours.u[ours.ok] - ref.u[ours.ok])) < 1e-7
    slack = np.einsum("bnk,bk->bn", G[ours.ok], ours.u[ours.ok]) - b[ours.ok]
    assert slack.min() >= -1e-9
    assert np.all(ours.u[ours.ok] >= LO) and np.all(ours.u[ours.ok] <= HI)


def test_per_state_boxes_match_clarabel():
    # Each problem has its own box (the teacher's realisable acceleration range at the state's speed).
    rng = np.random.default_rng(17)
    u_nom, G, b = verification.random_qp_rows(rng, 200, 8)
    v = rng.uniform(0.0, 1.0, 200)
    lo = np.stack([np.maximum(LO[0], -v / 0.1), np.full(200, LO[1])], axis=1)
    hi = np.stack([np.minimum(HI[0], (1.0 - v) / 0.1), np.full(200, HI[1])], axis=1)
    ours = solve_cbf_qp(u_nom, G, b, lo, hi)
    ref = solve_cbf_qp_reference(u_nom, G, b, lo, hi)
    assert np.array_equal(ours.ok, ref.ok) and 0 < ours.ok.sum() < 200
    assert np.max(np.abs(ours.u[ours.ok] - ref.u[ours.ok])) < 1e-7
    assert np.all(ours.u[ours.ok] >= lo[ours.ok] - 1e-12) and np.all(ours.u[ours.ok] <= hi[ours.ok] + 1e-12)
    # Indexed: problem p uses the box of its state.
    index = rng.integers(0, 200, 300)
    cand = rng.uniform(-3, 3, (300, 2))
    ind = solve_cbf_qp_indexed(cand, G, b, index, lo, hi)
    gat = solve_cbf_qp(cand, G[index], b[index], lo[index], hi[index])
    assert np.array_equal(ind.ok, gat.ok) and np.array_equal(ind.u[ind.ok], gat.u[gat.ok])
    # One box per state broadcast equals the shared box.
    same = solve_cbf_qp(u_nom, G, b, np.tile(LO, (200, 1)), np.tile(HI, (200, 1)))
    shared = solve_cbf_qp(u_nom, G, b, LO, HI)
    assert np.array_equal(same.ok, shared.ok) and np.array_equal(same.u[same.ok], shared.u[shared.ok])
    with pytest.raises(ValueError, match=r"\(B, 2\)"):
        solve_cbf_qp(u_nom, G, b, lo[:5], hi[:5])
    bad = lo.copy()
    bad[3, 0] = hi[3, 0] + 1.0
    with pytest.raises(ValueError, match="state 3"):
        solve_cbf_qp(u_nom, G, b, bad, hi)


def test_osqp_reference_agrees():
    u_nom, G, b = verification.random_qp_rows(np.random.default_rng(8), 40, 6)
    ours = solve_cbf_qp(u_nom, G, b, LO, HI)
    ref = solve_cbf_qp_reference(u_nom, G, b, LO, HI, "osqp")
    both = ours.ok & ref.ok
    assert both.sum() > 20
    assert np.max(np.abs(ours.u[both] - ref.u[both])) < 1e-5


def test_the_reference_answers_a_problem_clarabel_stalls_on():
    """Rows hypothesis found (a >= 0, a tilted pair, and the redundant a >= -1 beside the box's a >= -2): Clarabel
    runs out of iterations on them, though the set is far from empty. The reference solves it again with OSQP and
    gives the exact QP's answer, where it used to report the set empty."""
    G = np.array([[[1.0, 0.0], [0.8459245, 0.53330267], [1.0, 0.0], [0.53867279, -0.84251506]]])
    b = np.array([[0.0, 0.0, -1.0, 1.0]])
    u_nom = np.array([[-0.375, 1.0]])
    ours = solve_cbf_qp(u_nom, G, b, LO, HI)
    ref = solve_cbf_qp_reference(u_nom, G, b, LO, HI)
    assert ours.ok[0] and ref.ok[0]
    assert np.max(np.abs(ref.u - ours.u)) < 1e-6


def test_padding_changes_nothing_and_indexing_equals_gathering():
    rng = np.random.default_rng(9)
    u_nom, G, b = verification.random_qp_rows(rng, 50, 5)
    G_pad = np.concatenate([G, np.zeros((50, 3, 2))], axis=1)
    b_pad = np.concatenate([b, np.full((50, 3), -np.inf)], axis=1)
    a, p = solve_cbf_qp(u_nom, G, b, LO, HI), solve_cbf_qp(u_nom, G_pad, b_pad, LO, HI)
    assert np.array_equal(a.ok, p.ok) and np.array_equal(a.u[a.ok], p.u[p.ok])
    index = rng.integers(0, 50, 200)
    cand = rng.uniform(-3, 3, (200, 2))
    ind = solve_cbf_qp_indexed(cand, G, b, index, LO, HI)
    gat = solve_cbf_qp(cand, G[index], b[index], LO, HI)
    assert np.array_equal(ind.ok, gat.ok) and np.array_equal(ind.u[ind.ok], gat.u[gat.ok])


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), shift=st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
def test_projection_is_nonexpansive_in_u_nom(seed, shift):
    # The optimum is the projection of u_nom onto a convex set: 1-Lipschitz, hence continuous.
    u_nom, G, b = verification.random_qp_rows(np.random.default_rng(seed), 1, 6)
    a = solve_cbf_qp(u_nom, G, b, LO, HI)
    c = solve_cbf_qp(u_nom + np.asarray(shift), G, b, LO, HI)
    if a.ok[0]:
        assert c.ok[0]
        assert np.linalg.norm(a.u - c.u) <= np.linalg.norm(shift) + 1e-12


def test_bad_input_named():
    G, b = np.zeros((1, 2, 2)), np.full((1, 2), -np.inf)
    with pytest.raises(ValueError, match="G must have shape"):
        solve_cbf_qp(np.zeros((1, 2)), np.zeros((1, 2, 3)), b, LO, HI)
    with pytest.raises(ValueError, match="b must have shape"):
        solve_cbf_qp(np.zeros((1, 2)), G, np.zeros((1, 3)), LO, HI)
    with pytest.raises(ValueError, match="u_nom contains NaN"):
        solve_cbf_qp(np.array([[np.nan, 0.0]]), G, b, LO, HI)
    with pytest.raises(ValueError, match=r"\+inf"):
        solve_cbf_qp(np.zeros((1, 2)), G, np.array([[np.inf, 0.0]]), LO, HI)
    with pytest.raises(ValueError, match="u_min <= u_max"):
        solve_cbf_qp(np.zeros((1, 2)), G, b, HI, LO)
    with pytest.raises(ValueError, match="index must lie"):
        solve_cbf_qp_indexed(np.zeros((1, 2)), G, b, np.array([3]), LO, HI)


def test_fallback_brakes_and_steers_least_violating():
    # omega >= 2 cannot be met (omega_max = 1.5): brake, steer fully left.
    u = braking_fallback(np.array([[0.0, 1.0]]), np.array([2.0]), LO, HI, omega_nom=-1.0)
    np.testing.assert_array_equal(u, [-2.0, 1.5])
    # a >= 1.5 cannot be met whatever omega: brake, keep the nominal yaw rate.
    u = braking_fallback(np.array([[1.0, 0.0]]), np.array([1.5]), LO, HI, omega_nom=0.4)
    np.testing.assert_array_equal(u, [-2.0, 0.4])
    # Two rows pulling omega apart, -a + omega >= 2.5 and -a - omega >= 2.5 at a = -2: violations
    # 0.5 - omega and 0.5 + omega; the least worst violation is at omega = 0.
    u = braking_fallback(np.array([[-1.0, 1.0], [-1.0, -1.0], [0.0, 0.0]]), np.array([2.5, 2.5, -np.inf]), LO, HI, 1.0)
    np.testing.assert_allclose(u, [-2.0, 0.0], atol=1e-15)


def test_fallback_asymmetric_rows_meet_where_their_violations_cross():
    # -a + 2 omega >= 3 and -a - omega >= 2.5 (infeasible: omega >= 0.5 and omega <= -0.5 at best a = -2).
    # At a = -2 the violations are 1 - 2 omega and 0.5 + omega; the worst of them is least where they are
    # equal: omega = 1/6, worst violation 2/3 (straight ahead, omega = 0, leaves 1; the nominal 1.0 leaves 1.5).
    G, b = np.array([[-1.0, 2.0], [-1.0, -1.0]]), np.array([3.0, 2.5])
    assert not solve_cbf_qp(np.array([[0.0, 1.0]]), G[None], b[None], LO, HI).ok[0]
    u = braking_fallback(G, b, LO, HI, omega_nom=1.0)
    np.testing.assert_allclose(u, [-2.0, 1.0 / 6.0], atol=1e-12)
    worst = np.max(b - G @ u)
    assert worst == pytest.approx(2.0 / 3.0)


def test_fallback_takes_the_minimiser_nearest_the_nominal_yaw_rate():
    # a >= 1.5 is violated by 3.5 whatever omega; 2 omega >= 5 is violated by 5 - 2 omega, below 3.5 from
    # omega = 0.75 on. Every omega in [0.75, 1.5] is a minimiser: the one nearest omega_nom is kept.
    G, b = np.array([[1.0, 0.0], [0.0, 2.0]]), np.array([1.5, 5.0])
    np.testing.assert_allclose(braking_fallback(G, b, LO, HI, omega_nom=-1.0), [-2.0, 0.75], atol=1e-12)
    np.testing.assert_allclose(braking_fallback(G, b, LO, HI, omega_nom=1.2), [-2.0, 1.2], atol=1e-12)
    np.testing.assert_allclose(braking_fallback(G, b, LO, HI, omega_nom=9.0), [-2.0, 1.5], atol=1e-12)
