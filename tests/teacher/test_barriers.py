"""DP-CBF and human barrier: hand-computed values, finite differences, singular states, input checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teacher_drake.cbf import verification
from teacher_drake.cbf.barriers import DPCBFParams, dpcbf_terms, human_terms

P = DPCBFParams()


def paper_h(x, p_o, v_o, r, s=1.05, k_lambda=0.1, k_mu=0.5):
    """The unregularised DP-CBF of the paper, by hand (valid outside R_s with v_rel != 0)."""
    p_rel = np.asarray(p_o) - x[:2]
    v_rel = np.asarray(v_o) - x[3] * np.array([np.cos(x[2]), np.sin(x[2])])
    e = p_rel / np.linalg.norm(p_rel)
    vx = v_rel @ e
    vy = v_rel[1] * e[0] - v_rel[0] * e[1]
    r_s = s * r
    d = p_rel @ p_rel - r_s**2
    c = np.sqrt(s**2 - 1) / r_s
    return vx + k_lambda * np.sqrt(d) * c / np.linalg.norm(v_rel) * vy**2 + k_mu * np.sqrt(d) * c


def test_golden_head_on_static_obstacle():
    # Robot at the origin driving +x at 0.5 m/s, static disc at (2, 0), r = 0.5: vy~ = 0, so by hand
    # h = -0.5 + mu, dh/dv = -1, dh/dpsi = 0, Lf h = v * dmu/dpx = v * k_mu c / (2 sqrt d) * (-2 * 2).
    x = np.array([0.0, 0.0, 0.0, 0.5])
    d = 4.0 - 0.525**2
    c = np.sqrt(1.05**2 - 1) / 0.525
    mu = 0.5 * np.sqrt(d) * c
    t = dpcbf_terms(x, [2.0, 0.0], [0.0, 0.0], 0.5)
    assert t.h == pytest.approx(-0.5 + mu, rel=1e-4)
    assert t.lg_h == pytest.approx([-1.0, 0.0], abs=1e-4)
    assert t.lf_h == pytest.approx(0.5 * 0.5 * c / (2 * np.sqrt(d)) * -4.0, rel=1e-4)
    assert t.dh_dx[1] == pytest.approx(0.0, abs=1e-12)


def test_golden_human_margin():
    # Same robot; the human at (2, 0) walks at the robot at 1 m/s. grad_{v^} h = line-of-sight (1, 0) and
    # Sigma's long axis is along v^, so sigma_h = s_par and h~ = (-1.5 + mu) - beta s_par.
    x = np.array([0.0, 0.0, 0.0, 0.5])
    mu = 0.5 * np.sqrt(4.0 - 0.525**2) * np.sqrt(1.05**2 - 1) / 0.525
    t = human_terms(x, [2.0, 0.0], [-1.0, 0.0], 0.5, sigma_par=0.3, sigma_perp=0.1, beta=2.0)
    assert t.sigma_h == pytest.approx(0.3, rel=1e-4)
    assert t.h == pytest.approx(-1.5 + mu - 2.0 * 0.3, rel=1e-4)
    # Walking across the line of sight instead, the velocity error along the line of sight is s_perp.
    across = human_terms(x, [2.0, 0.0], [0.0, 1.0], 0.5, sigma_par=0.3, sigma_perp=0.1, beta=2.0)
    assert across.sigma_h < 0.2


def test_regularisation_is_negligible_at_regular_points():
    rng = np.random.default_rng(3)
    s = verification.random_states(rng, 50, P)
    t = dpcbf_terms(s["x"], s["p_o"], s["v_o"], s["r"])
    ref = np.array([paper_h(*(s[k][i] for k in ("x", "p_o", "v_o", "r"))) for i in range(50)])
    assert np.max(np.abs(t.h - ref)) < 1e-3


@pytest.mark.parametrize("check", ["dh/dx", "Lf h", "Lg h", "sigma_h", "h~"])
def test_derivatives_match_finite_differences(check):
    checks = verification.check_derivatives(np.random.default_rng(0), 400)
    checks += verification.check_derivatives(np.random.default_rng(1), 100, singular=True)
    selected = [c for c in checks if check in c.name]
    assert selected
    for c in selected:
        assert c.max_error < 1e-6, c


def test_lf_includes_obstacle_motion():
    # A robot at rest has f(x) = 0: all of Lf h is dh/dp_o . v_o. An obstacle closing in lowers h.
    x = np.array([0.0, 0.0, 0.3, 0.0])
    p_o, v_o = np.array([2.0, 1.0]), np.array([-0.7, -0.2])
    t = dpcbf_terms(x, p_o, v_o, 0.4)
    step = 1e-6
    fd = (dpcbf_terms(x, p_o + step * v_o, v_o, 0.4).h - dpcbf_terms(x, p_o - step * v_o, v_o, 0.4).h) / (2 * step)
    assert t.lf_h == pytest.approx(fd, rel=1e-6)
    assert t.lf_h < 0.0


def test_singular_states_finite_and_continuous():
    """This test's own bounds (not the checker's constants): the regularised barrier moves by < 1e-5 under a
    1e-10 perturbation (measured 8e-7), except dh~/dx exactly on top of the human (measured 5e-4)."""
    checks = verification.check_singular(np.random.default_rng(1), 100)
    assert [c.name for c in checks] == [
        "dpcbf: singular states finite and continuous",
        "human h~: singular states finite and continuous",
        "human h~: dh/dx finite and continuous at singular states",
    ]
    smooth, steep = checks[:2], checks[2]
    for c in smooth:
        assert c.max_error < 1e-5, c
    assert steep.max_error < 1e-3, steep


@settings(max_examples=60, deadline=None)
@given(
    psi=st.floats(-np.pi, np.pi),
    v=st.sampled_from([0.0, 1e-12, 1e-6, 0.3]),
    offset=st.floats(0.0, 2.0),
    angle=st.floats(-np.pi, np.pi),
    v_hat=st.sampled_from([(0.0, 0.0), (1e-9, 0.0), (0.5, -0.5)]),
)
def test_finite_and_continuous_near_singular_points(psi, v, offset, angle, v_hat):
    # offset in units of R_s: 0 is on top of the obstacle, < 1 inside R_s, 1 on its boundary.
    r = 0.35
    x = np.array([0.0, 0.0, psi, v])
    p_o = offset * P.s * r * np.array([np.cos(angle), np.sin(angle)])
    for fn in (
        lambda x_, p_: dpcbf_terms(x_, p_, np.zeros(2), r),
        lambda x_, p_: human_terms(x_, p_, np.asarray(v_hat), r, 0.3, 0.1, 1.0),
    ):
        a = fn(x, p_o)
        b = fn(x + 1e-10 * np.array([1.0, -1.0, 1.0, 1.0]), p_o + 1e-10)
        for name in a.__dataclass_fields__:
            va, vb = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
            assert np.all(np.isfinite(va)), name
            assert np.max(np.abs(va - vb)) < 1e-3, name


def test_broadcasting_matches_row_by_row():
    rng = np.random.default_rng(2)
    x = np.array([0.1, -0.2, 0.4, 0.6])
    p_o = rng.uniform(-3, 3, (5, 3, 2)) + 1.5
    v_o = rng.normal(size=(3, 2))
    t = dpcbf_terms(x, p_o, v_o, 0.4)
    assert t.h.shape == (5, 3) and t.dh_dx.shape == (5, 3, 4) and t.lg_h.shape == (5, 3, 2)
    one = dpcbf_terms(x, p_o[4, 2], v_o[2], 0.4)
    assert t.h[4, 2] == one.h and np.array_equal(t.lg_h[4, 2], one.lg_h)
    hu = human_terms(x[None], p_o, v_o, np.full((5, 3), 0.4), 0.3, 0.1, np.full(3, 1.0))
    assert hu.sigma_h.shape == (5, 3) and hu.dh_dx.dtype == np.float64


def test_compiled_and_casadi_backends_agree():
    s = verification.random_states(np.random.default_rng(4), 64, P)
    args = (s["x"], s["p_o"], s["v_o"], s["r"], 0.3, 0.1, 1.0)
    a, b = human_terms(*args, backend="c"), human_terms(*args, backend="casadi")
    for name in a.__dataclass_fields__:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-12, atol=1e-14)


def test_margin_grows_with_beta_and_sigma():
    x, p, v = np.array([0.0, 0.0, 0.0, 0.5]), np.array([2.0, 0.5]), np.array([-0.5, 0.2])
    h0 = human_terms(x, p, v, 0.5, 0.3, 0.1, 0.0).h
    h1 = human_terms(x, p, v, 0.5, 0.3, 0.1, 1.0).h
    h2 = human_terms(x, p, v, 0.5, 0.6, 0.1, 1.0).h
    assert h0 == pytest.approx(dpcbf_terms(x, p, v, 0.5).h, abs=1e-15)
    assert h2 < h1 < h0


def test_bad_input_named():
    with pytest.raises(ValueError, match="x must have shape"):
        dpcbf_terms(np.zeros(3), np.zeros(2), np.zeros(2), 0.4)
    with pytest.raises(ValueError, match="p_o contains NaN"):
        dpcbf_terms(np.zeros(4), [np.nan, 0.0], np.zeros(2), 0.4)
    with pytest.raises(ValueError, match="do not broadcast"):
        dpcbf_terms(np.zeros((3, 4)), np.ones((2, 2)), np.zeros(2), 0.4)
    with pytest.raises(ValueError, match="combined radius"):
        dpcbf_terms(np.zeros(4), np.ones(2), np.zeros(2), 0.0)
    with pytest.raises(ValueError, match="sigma_perp <= sigma_par"):
        human_terms(np.zeros(4), np.ones(2), np.zeros(2), 0.4, 0.1, 0.3, 1.0)
    with pytest.raises(ValueError, match="DPCBFParams.s"):
        DPCBFParams(s=1.0)


def test_without_a_compiler_casadi_evaluates(monkeypatch, tmp_path):
    from teacher_drake.cbf.barriers import dpcbf_function
    from teacher_drake.cbf.compiled import BatchFunction

    monkeypatch.setenv("CC", "no-such-compiler")
    monkeypatch.setenv("DCBF_CACHE_DIR", str(tmp_path))
    fallback = BatchFunction(dpcbf_function(), "auto")
    assert fallback.backend == "casadi" and not list(tmp_path.iterdir())
    with pytest.raises(RuntimeError, match="could not compile"):
        BatchFunction(dpcbf_function(), "c")
    rows = [np.array([[0.0, 0.0, 0.0, 0.5]]), np.array([[2.0, 0.0]]), np.zeros((1, 2)), np.array([[0.5]]), P.vector()[None]]
    h = fallback(rows, 3)[0]
    assert h.shape == (3, 1) and np.all(h == dpcbf_terms(np.zeros(4) + [0, 0, 0, 0.5], [2.0, 0.0], [0.0, 0.0], 0.5).h)
