"""Dynamic Parabolic CBF (Park, Kim, Panagou, "Beyond Collision Cones") and its uncertainty-aware human variant.

Each barrier is one CasADi expression; h, Lf h, Lg h and the margin's gradients
all come from ``casadi.jacobian`` / ``casadi.gradient`` of that expression. No
derivative is written by hand.

Quantities (all in the world frame W, SI units):
    x = (px, py, psi, v): robot state (m, m, rad, m/s); p_o (m) and v_o (m/s): obstacle
    centre and velocity; r (m): combined radius r_robot + r_obstacle.
    p_rel = p_o - p,  v_rel = v_o - v (cos psi, sin psi),  R_s = s r,
    (vx~, vy~): v_rel in the line-of-sight frame (x-axis along p_rel),
    d = ||p_rel||^2 - R_s^2,  c = sqrt(s^2 - 1) / R_s,
    lambda = k_lambda sqrt(d) c / ||v_rel||,  mu = k_mu sqrt(d) c,
    h = vx~ + lambda vy~^2 + mu   (m/s).

Smooth regularisation (so h and every derivative are finite and continuous everywhere
a robot can be; constants in ``DPCBFParams``):
    ||v_rel|| -> sqrt(||v_rel||^2 + eps_v^2)             (robot at rest by a static obstacle),
    sqrt(d) in lambda -> sqrt(d_+),  d_+ = (d + sqrt(d^2 + eps_d^2)) / 2 > 0   (soft clamp: the parabola
                                                          keeps opening towards the robot inside R_s),
    sqrt(d) in mu -> d / (d^2 + eps_d^2)^(1/4)            (smooth signed root: mu < 0 inside R_s, so a robot
                                                          at rest inside R_s has h < 0 and may not creep closer),
    ||p_rel|| -> sqrt(||p_rel||^2 + eps_p^2)  in the LOS rotation (exactly on top of the obstacle).
Away from those sets the regularised h differs from the paper's by O(eps^2).

Time derivative: the obstacle moves at constant velocity, so
    Lf h = dh/dx f(x) + dh/dp_o v_o,   Lg h = dh/dx g(x),   h' = Lf h + Lg h u.

Human barrier: the human's position p^ and stale velocity v^ are estimates. With
u = v^/||v^||, Sigma = s_par^2 u u^T + s_perp^2 (I - u u^T) (m/s)^2, written smoothly as
    Sigma = s_par^2 I - (s_par^2 - s_perp^2) (||v^||^2 I - v^ v^^T) / (||v^||^2 + eps_u^2),
which is isotropic s_par^2 I at v^ = 0 and the stated Sigma (to O(eps_u^2/||v^||^2)) elsewhere.
    sigma_h = sqrt(grad_{v^} h Sigma grad_{v^} h^T + eps_sigma^2)   (m/s),
    h~ = h - beta sigma_h,
with Sigma fixed over time; Lf h~ = dh~/dx f + dh~/dp^ v^ (p^ moves at v^), Lg h~ = dh~/dx g,
so CasADi differentiates the margin too (second derivatives of h).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

from teacher_drake.cbf import dynamics
from teacher_drake.cbf.compiled import BatchFunction


@dataclass(frozen=True)
class DPCBFParams:
    """Shape of the dynamic parabolic CBF and its regularisation."""

    s: float = 1.05
    """Safety-radius scale: R_s = s r (> 1)."""
    k_lambda: float = 0.1
    """Curvature gain of the parabola, dimensionless (> 0)."""
    k_mu: float = 0.5
    """Offset gain of the parabola, 1/s (> 0)."""
    eps_v: float = 1e-2
    """Regulariser of ||v_rel|| in lambda, m/s."""
    eps_d: float = 1e-3
    """Smoothing of d = ||p_rel||^2 - R_s^2 at zero (soft clamp in lambda, signed root in mu), m^2."""
    eps_p: float = 1e-2
    """Regulariser of ||p_rel|| in the line-of-sight rotation, m."""
    eps_u: float = 5e-2
    """Speed below which the human's velocity covariance blends to isotropic, m/s."""
    eps_sigma: float = 1e-3
    """Floor of sigma_h (keeps its square root smooth), m/s."""

    def __post_init__(self) -> None:
        if not self.s > 1.0:
            raise ValueError(f"DPCBFParams.s must be > 1, got {self.s}")
        for name in ("k_lambda", "k_mu", "eps_v", "eps_d", "eps_p", "eps_u", "eps_sigma"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"DPCBFParams.{name} must be finite and > 0, got {value}")

    def vector(self) -> np.ndarray:
        """The parameters in declaration order, float64 (as the CasADi functions take them)."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)


N_PARAMS = len(fields(DPCBFParams))


@dataclass(frozen=True)
class BarrierTerms:
    """Barrier value and Lie derivatives over a batch (leading dims ``...``), float64."""

    h: np.ndarray
    """(...) barrier value, m/s (h >= 0 is safe)."""
    dh_dx: np.ndarray
    """(..., 4) gradient with respect to x = (px, py, psi, v)."""
    lf_h: np.ndarray
    """(...) Lf h, m/s^2 (includes the obstacle's constant-velocity motion)."""
    lg_h: np.ndarray
    """(..., 2) Lg h, so that h' = lf_h + lg_h . (a, omega)."""


@dataclass(frozen=True)
class HumanBarrierTerms(BarrierTerms):
    """Terms of the margin-tightened human barrier h~ = h - beta sigma_h."""

    sigma_h: np.ndarray
    """(...) linearised standard deviation of h due to the velocity estimate's error, m/s."""


def dpcbf_expression(x: ca.SX, p_o: ca.SX, v_o: ca.SX, r: ca.SX, prm: ca.SX) -> ca.SX:
    """The regularised DP-CBF h (m/s) as one CasADi expression.

    Args:
        x: (4,) robot state in W. p_o, v_o: (2,) obstacle centre (m) and velocity (m/s) in W.
        r: combined radius, m. prm: (N_PARAMS,) ``DPCBFParams.vector()`` entries.
    """
    s, k_lambda, k_mu, eps_v, eps_d, eps_p = (prm[i] for i in range(6))
    p_rel = p_o - x[0:2]
    v_rel = v_o - x[3] * ca.vertcat(ca.cos(x[2]), ca.sin(x[2]))
    dist = ca.sqrt(ca.sumsqr(p_rel) + eps_p**2)
    vx = (v_rel[0] * p_rel[0] + v_rel[1] * p_rel[1]) / dist
    vy = (v_rel[1] * p_rel[0] - v_rel[0] * p_rel[1]) / dist
    r_s = s * r
    d = ca.sumsqr(p_rel) - r_s**2
    d_plus = 0.5 * (d + ca.sqrt(d**2 + eps_d**2))
    c = ca.sqrt(s**2 - 1) / r_s
    speed = ca.sqrt(ca.sumsqr(v_rel) + eps_v**2)
    lam = k_lambda * ca.sqrt(d_plus) * c / speed
    mu = k_mu * d / (d**2 + eps_d**2) ** 0.25 * c
    return vx + lam * vy**2 + mu


def velocity_covariance(v_hat: ca.SX, sigma_par: ca.SX, sigma_perp: ca.SX, eps_u: ca.SX) -> ca.SX:
    """Smooth anisotropic covariance (2x2, (m/s)^2) of the human's velocity estimate, long axis along v_hat."""
    speed_sq = ca.sumsqr(v_hat)
    perp = (speed_sq * ca.SX.eye(2) - v_hat @ v_hat.T) / (speed_sq + eps_u**2)
    return sigma_par**2 * ca.SX.eye(2) - (sigma_par**2 - sigma_perp**2) * perp


def _lie(h: ca.SX, x: ca.SX, p: ca.SX, v: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    dh_dx = ca.jacobian(h, x)
    lf = dh_dx @ dynamics.f(x) + ca.jacobian(h, p) @ v
    lg = dh_dx @ dynamics.g(x)
    return dh_dx, lf, lg


def _symbols() -> tuple[ca.SX, ...]:
    return (
        ca.SX.sym("x", 4),
        ca.SX.sym("p_o", 2),
        ca.SX.sym("v_o", 2),
        ca.SX.sym("r"),
        ca.SX.sym("params", N_PARAMS),
    )


@functools.cache
def dpcbf_function() -> ca.Function:
    """``dpcbf(x, p_o, v_o, r, params) -> (h, dh_dx (1x4), lf_h, lg_h (1x2))``."""
    x, p, v, r, prm = _symbols()
    h = dpcbf_expression(x, p, v, r, prm)
    dh_dx, lf, lg = _lie(h, x, p, v)
    outs = [ca.densify(e) for e in (h, dh_dx, lf, lg)]
    return ca.Function("dcbf_dpcbf", [x, p, v, r, prm], outs, ["x", "p_o", "v_o", "r", "params"], ["h", "dh_dx", "lf_h", "lg_h"])


@functools.cache
def human_function() -> ca.Function:
    """``human(x, p_hat, v_hat, r, params, [sigma_par, sigma_perp, beta]) -> (h~, dh~_dx, lf_h~, lg_h~, sigma_h)``."""
    x, p, v, r, prm = _symbols()
    unc = ca.SX.sym("uncertainty", 3)
    h = dpcbf_expression(x, p, v, r, prm)
    grad_v = ca.jacobian(h, v)
    cov = velocity_covariance(v, unc[0], unc[1], prm[6])
    sigma_h = ca.sqrt(grad_v @ cov @ grad_v.T + prm[7] ** 2)
    h_tilde = h - unc[2] * sigma_h
    dh_dx, lf, lg = _lie(h_tilde, x, p, v)
    outs = [ca.densify(e) for e in (h_tilde, dh_dx, lf, lg, sigma_h)]
    return ca.Function(
        "dcbf_human",
        [x, p, v, r, prm, unc],
        outs,
        ["x", "p_hat", "v_hat", "r", "params", "uncertainty"],
        ["h", "dh_dx", "lf_h", "lg_h", "sigma_h"],
    )


@functools.cache
def _evaluator(kind: str, backend: str) -> BatchFunction:
    return BatchFunction(dpcbf_function() if kind == "dpcbf" else human_function(), backend)


def _as_batch(value: object, name: str, size: int | None) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if size is not None and (arr.ndim == 0 or arr.shape[-1] != size):
        raise ValueError(f"{name} must have shape (..., {size}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _evaluate(kind: str, named: list[tuple[str, object, int | None]], backend: str) -> tuple[tuple[int, ...], list[np.ndarray]]:
    arrays = [_as_batch(value, name, size) for name, value, size in named]
    leading = [a.shape[:-1] if size is not None else a.shape for a, (_, _, size) in zip(arrays, named)]
    try:
        shape = np.broadcast_shapes(*leading)
    except ValueError:
        shapes = ", ".join(f"{name} {a.shape}" for a, (name, _, _) in zip(arrays, named))
        raise ValueError(f"batch dimensions do not broadcast: {shapes}") from None
    n = int(np.prod(shape, dtype=np.int64))
    rows = []
    for a, lead, (_, _, size) in zip(arrays, leading, named):
        width = size or 1
        if int(np.prod(lead, dtype=np.int64)) == 1:
            rows.append(np.ascontiguousarray(a.reshape(1, width)))
        else:
            rows.append(np.ascontiguousarray(np.broadcast_to(a.reshape(lead + (width,)), shape + (width,))).reshape(n, width))
    return shape, _evaluator(kind, backend)(rows, n)


def dpcbf_terms(
    x: np.ndarray,
    p_o: np.ndarray,
    v_o: np.ndarray,
    r: np.ndarray | float,
    params: DPCBFParams = DPCBFParams(),
    *,
    backend: str = "auto",
) -> BarrierTerms:
    """DP-CBF terms for a batch of (robot, disc obstacle) pairs.

    Args:
        x: (..., 4) robot state (px m, py m, psi rad, v m/s) in W.
        p_o: (..., 2) obstacle centre in W, m.
        v_o: (..., 2) obstacle velocity in W, m/s (zero for static geometry).
        r: (...) combined radius r_robot + r_obstacle, m (> 0).
        params: barrier shape.
        backend: ``"auto"``, ``"c"`` or ``"casadi"`` (see ``teacher_drake.cbf.compiled.BatchFunction``).
    Leading dimensions broadcast against each other.
    """
    _check_radius(r)
    shape, (h, dh, lf, lg) = _evaluate(
        "dpcbf", [("x", x, 4), ("p_o", p_o, 2), ("v_o", v_o, 2), ("r", r, None), ("params", params.vector(), N_PARAMS)], backend
    )
    return BarrierTerms(h.reshape(shape), dh.reshape(shape + (4,)), lf.reshape(shape), lg.reshape(shape + (2,)))


def human_terms(
    x: np.ndarray,
    p_hat: np.ndarray,
    v_hat: np.ndarray,
    r: np.ndarray | float,
    sigma_par: np.ndarray | float,
    sigma_perp: np.ndarray | float,
    beta: np.ndarray | float,
    params: DPCBFParams = DPCBFParams(),
    *,
    backend: str = "auto",
) -> HumanBarrierTerms:
    """Margin-tightened DP-CBF terms h~ = h - beta sigma_h for a batch of (robot, estimated human) pairs.

    Args:
        x: (..., 4) robot state in W.
        p_hat: (..., 2) estimated human position at t in W, m.
        v_hat: (..., 2) estimated (stale) human velocity in W, m/s.
        r: (...) combined radius r_robot + r_human, m (> 0).
        sigma_par: (...) std of the velocity estimate along v_hat, m/s.
        sigma_perp: (...) std across v_hat, m/s (0 <= sigma_perp <= sigma_par).
        beta: (...) margin in standard deviations (>= 0).
        params: barrier shape.
        backend: as in ``dpcbf_terms``.
    """
    _check_radius(r)
    s_par, s_perp, beta_arr = (np.asarray(a, dtype=np.float64) for a in (sigma_par, sigma_perp, beta))
    if np.any(~(s_perp >= 0.0)) or np.any(~(s_par >= s_perp)):
        raise ValueError(f"need 0 <= sigma_perp <= sigma_par, got sigma_par={sigma_par}, sigma_perp={sigma_perp}")
    if np.any(~(beta_arr >= 0.0)):
        raise ValueError(f"beta must be >= 0, got {beta}")
    unc = np.stack(np.broadcast_arrays(s_par, s_perp, beta_arr), axis=-1)
    shape, (h, dh, lf, lg, sig) = _evaluate(
        "human",
        [
            ("x", x, 4),
            ("p_hat", p_hat, 2),
            ("v_hat", v_hat, 2),
            ("r", r, None),
            ("params", params.vector(), N_PARAMS),
            ("sigma_par, sigma_perp, beta", unc, 3),
        ],
        backend,
    )
    return HumanBarrierTerms(
        h.reshape(shape), dh.reshape(shape + (4,)), lf.reshape(shape), lg.reshape(shape + (2,)), sig.reshape(shape)
    )


def _check_radius(r: np.ndarray | float) -> None:
    if np.any(~(np.asarray(r, dtype=np.float64) > 0.0)):
        raise ValueError(f"r (combined radius, m) must be > 0, got {r}")
