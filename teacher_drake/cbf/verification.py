"""Checks of the teacher's mathematics, shipped with the package (used by ``dcbf verify-barrier`` and the tests).

- Symbolic derivatives against central finite differences of the barrier values,
  for the DP-CBF and the margin-tightened human barrier, on random non-singular states
  and (with a smaller step, looser tolerance) on the singular ones.
- Finiteness and continuity at the singular states (robot at rest by a static
  obstacle, inside R_s, exactly on top of the obstacle, a standing human).
- The exact batched CBF-QP against Clarabel on problems built from real barrier rows.
- Closed-loop invariance: the exact unicycle (RK4) under the CBF-QP among
  constant-velocity disc obstacles keeps every h above -tolerance while the QP is feasible.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import casadi as ca
import numpy as np

from teacher_drake.cbf import dynamics
from teacher_drake.cbf.barriers import DPCBFParams, dpcbf_terms, human_terms
from teacher_drake.limits import RobotLimits
from teacher_drake.cbf.qp import solve_cbf_qp, solve_cbf_qp_reference

FD_STEP = 1e-4
"""Step of the fourth-order central difference (m, rad, m/s alike)."""
FD_TOL = 1e-6
"""Allowed |symbolic - FD| / max(|FD|, 1e-3)."""
FD_STEP_SINGULAR = 1e-5
"""The step at the singular states, where the regularised barrier varies on the scale of its eps constants."""
FD_TOL_SINGULAR = 1e-4
"""The tolerance there."""
CONTINUITY_STEP = 1e-10
"""Perturbation around a singular state."""
CONTINUITY_TOL = 2e-4
"""Allowed change of h, Lf h, Lg h, sigma_h and the DP-CBF's dh/dx under that perturbation. The regularised
barrier changes them by at most 5e-5 (Lf h of the human barrier inside R_s, 20000 states; 3e-6 for the
DP-CBF): a jump is caught, the steep but smooth regularisation is not flagged."""
CONTINUITY_TOL_MARGIN_GRADIENT = 1e-3
"""The same for dh~/dx of the human barrier, which changes by up to 6e-4 exactly on top of the human (its
margin's gradient has a local Lipschitz constant up to ~5e6 there). The change is in the position
components, which reach the QP row only through Lf h times the robot's speed, zero at these states;
Lf h and Lg h themselves are held to ``CONTINUITY_TOL``."""
QP_TOL = 1e-7
"""Allowed |u - u_reference|, and allowed row violation of u is 1e-9."""
INVARIANCE_TOL = 1e-3
"""Allowed min h in closed loop while the QP is feasible, m/s (below 0 by at most this)."""


@dataclass(frozen=True)
class Check:
    """One line of the verification table."""

    name: str
    samples: int
    max_error: float
    tolerance: float

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.max_error) and self.max_error <= self.tolerance)


@dataclass(frozen=True)
class Report:
    checks: list[Check] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def as_dict(self) -> dict:
        return {
            "passed": self.passed,
            "checks": [
                {"name": c.name, "samples": c.samples, "max_error": c.max_error, "tolerance": c.tolerance, "passed": c.passed}
                for c in self.checks
            ],
        }


def symbolic_printout(params: DPCBFParams = DPCBFParams()) -> dict[str, str]:
    """CasADi's printout of the DP-CBF h, Lf h and Lg h with named symbols (x_0..x_3 = px, py, psi, v)."""
    from teacher_drake.cbf.barriers import dpcbf_function

    prm = ca.vertcat(*[ca.SX.sym(f.name) for f in fields(params)])
    x, p_o, v_o, r = ca.SX.sym("x", 4), ca.SX.sym("p_o", 2), ca.SX.sym("v_o", 2), ca.SX.sym("r")
    h, _, lf, lg = dpcbf_function()(x, p_o, v_o, r, prm)
    return {"h": str(h), "Lf h": str(lf), "Lg h": str(lg)}


def _drift_and_input(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f(x) (S, 4) and g(x) (S, 4, 2) from the one CasADi model."""
    fn = dynamics.xdot_function().map(x.shape[0])
    zero = np.zeros((2, x.shape[0]))
    f = np.asarray(fn(x.T, zero)).T
    cols = [np.asarray(fn(x.T, np.tile(e[:, None], (1, x.shape[0])))).T - f for e in np.eye(2)]
    return f, np.stack(cols, axis=-1)


def _fd(fun, step: float, *args_and_directions: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Fourth-order central difference of fun(*args) along the given per-argument directions."""
    def at(t: float) -> np.ndarray:
        return fun(*[a + t * step * d for a, d in args_and_directions])

    return (-at(2.0) + 8.0 * at(1.0) - 8.0 * at(-1.0) + at(-2.0)) / (12.0 * step)


def _rel_error(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(a - ref) / np.maximum(np.abs(ref), 1e-3))) if a.size else 0.0


def random_states(rng: np.random.Generator, n: int, params: DPCBFParams) -> dict[str, np.ndarray]:
    """Non-singular (robot, obstacle) pairs: outside 1.5 R_s, moving, with a moving obstacle."""
    r = rng.uniform(0.3, 0.6, n)
    x = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(0.2, 1.0, n)])
    dist = rng.uniform(1.5 * params.s * r, 4.0)
    bearing = rng.uniform(-np.pi, np.pi, n)
    p_o = x[:, :2] + dist[:, None] * np.column_stack([np.cos(bearing), np.sin(bearing)])
    v_o = rng.normal(0.0, 0.6, (n, 2))
    return {"x": x, "p_o": p_o, "v_o": v_o, "r": r}


def singular_states(rng: np.random.Generator, n: int, params: DPCBFParams) -> dict[str, np.ndarray]:
    """The states a naive DP-CBF cannot evaluate, n of each kind (4 n in all)."""
    x = np.column_stack([rng.uniform(-3, 3, 4 * n), rng.uniform(-3, 3, 4 * n), rng.uniform(-np.pi, np.pi, 4 * n), np.zeros(4 * n)])
    r = rng.uniform(0.3, 0.6, 4 * n)
    direction = rng.normal(size=(4 * n, 2))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    # In units of R_s: outside, inside, on top of the obstacle, exactly on R_s.
    dist = np.concatenate([rng.uniform(0.8, 3.0, n), rng.uniform(0.0, 1.0, n), np.zeros(n), np.ones(n)]) * params.s * r
    p_o = x[:, :2] + dist[:, None] * direction
    v_o = np.zeros((4 * n, 2))  # at rest by a static obstacle: v_rel = 0
    x[n : 2 * n, 3] = rng.uniform(0.0, 1.0, n)  # inside R_s, moving or not
    return {"x": x, "p_o": p_o, "v_o": v_o, "r": r}


def check_derivatives(rng: np.random.Generator, n: int, params: DPCBFParams = DPCBFParams(), beta: float = 1.0,
                      sigma_par: float = 0.3, sigma_perp: float = 0.1, singular: bool = False) -> list[Check]:
    """Symbolic dh/dx, Lf h, Lg h (both barriers) and sigma_h, h~ against central differences of h.

    ``singular``: at the 4 n singular states instead (the regularised barrier is smooth there too, but on
    a length scale of the eps constants, so the tolerance is ``FD_TOL_SINGULAR``).
    """
    s = (singular_states if singular else random_states)(rng, n, params)
    x, p_o, v_o, r = s["x"], s["p_o"], s["v_o"], s["r"]
    n = x.shape[0]
    tol, step = (FD_TOL_SINGULAR, FD_STEP_SINGULAR) if singular else (FD_TOL, FD_STEP)
    where = " (singular)" if singular else ""
    f, g = _drift_and_input(x)
    zx, zp, zv = np.zeros_like(x), np.zeros_like(p_o), np.zeros_like(v_o)

    def dp(x_, p_, v_):
        return dpcbf_terms(x_, p_, v_, r, params).h

    def hu(x_, p_, v_):
        return human_terms(x_, p_, v_, r, sigma_par, sigma_perp, beta, params).h

    checks = []
    for label, value_fn, terms in (
        ("dpcbf", dp, dpcbf_terms(x, p_o, v_o, r, params)),
        ("human h~", hu, human_terms(x, p_o, v_o, r, sigma_par, sigma_perp, beta, params)),
    ):
        grad = np.column_stack([_fd(value_fn, step, (x, zx + e), (p_o, zp), (v_o, zv)) for e in np.eye(4)])
        lf = _fd(value_fn, step, (x, f), (p_o, v_o), (v_o, zv))  # the obstacle moves at v_o
        lg = np.column_stack([_fd(value_fn, step, (x, g[..., j]), (p_o, zp), (v_o, zv)) for j in range(2)])
        checks += [
            Check(f"{label}: dh/dx vs FD{where}", n, _rel_error(terms.dh_dx, grad), tol),
            Check(f"{label}: Lf h vs FD{where}", n, _rel_error(terms.lf_h, lf), tol),
            Check(f"{label}: Lg h vs FD{where}", n, _rel_error(terms.lg_h, lg), tol),
        ]
    sig = human_terms(x, p_o, v_o, r, sigma_par, sigma_perp, beta, params)
    grad_v = np.stack([_fd(dp, step, (x, zx), (p_o, zp), (v_o, zv + e)) for e in np.eye(2)], axis=-1)
    cov = covariance_reference(v_o, sigma_par, sigma_perp, params.eps_u)
    sigma_fd = np.sqrt(np.einsum("si,sij,sj->s", grad_v, cov, grad_v) + params.eps_sigma**2)
    checks.append(Check(f"human: sigma_h vs FD{where}", n, _rel_error(sig.sigma_h, sigma_fd), tol))
    checks.append(Check(f"human: h~ = h - beta sigma_h{where}", n, _rel_error(sig.h, dp(x, p_o, v_o) - beta * sigma_fd), tol))
    return checks


def covariance_reference(v_hat: np.ndarray, sigma_par: float, sigma_perp: float, eps_u: float) -> np.ndarray:
    """(S, 2, 2) the documented regularised Sigma, in numpy (an independent oracle for the CasADi one)."""
    speed_sq = np.sum(v_hat**2, axis=-1)[:, None, None]
    perp = (speed_sq * np.eye(2) - v_hat[:, :, None] * v_hat[:, None, :]) / (speed_sq + eps_u**2)
    return sigma_par**2 * np.eye(2) - (sigma_par**2 - sigma_perp**2) * perp


def check_singular(rng: np.random.Generator, n: int, params: DPCBFParams = DPCBFParams()) -> list[Check]:
    """Every output finite at the singular states, and nearly unchanged by a tiny perturbation there.

    One line per barrier (``CONTINUITY_TOL``), and one for the human barrier's dh~/dx
    (``CONTINUITY_TOL_MARGIN_GRADIENT``); a non-finite output fails its line.
    """
    s = singular_states(rng, n, params)
    x, p_o, v_o, r = s["x"], s["p_o"], s["v_o"], s["r"]
    checks = []
    for label, fn, steep in (
        ("dpcbf", lambda x_, p_, v_: dpcbf_terms(x_, p_, v_, r, params), ()),
        ("human h~", lambda x_, p_, v_: human_terms(x_, p_, v_, r, 0.3, 0.1, 1.0, params), ("dh_dx",)),
    ):
        base = fn(x, p_o, v_o)
        keys = list(base.__dataclass_fields__)
        finite = {k: bool(np.all(np.isfinite(np.asarray(getattr(base, k))))) for k in keys}
        jump = dict.fromkeys(keys, 0.0)
        for _ in range(3):
            dx = CONTINUITY_STEP * rng.normal(size=x.shape)
            dx[:, 3] = np.abs(dx[:, 3])
            near = fn(x + dx, p_o + CONTINUITY_STEP * rng.normal(size=p_o.shape), v_o + CONTINUITY_STEP * rng.normal(size=v_o.shape))
            for k in keys:
                jump[k] = max(jump[k], float(np.max(np.abs(np.asarray(getattr(near, k)) - np.asarray(getattr(base, k))))))

        def worst(ks: list[str]) -> float:
            return max(jump[k] for k in ks) if all(finite[k] for k in ks) else np.inf

        smooth = [k for k in keys if k not in steep]
        checks.append(Check(f"{label}: singular states finite and continuous", 4 * n, worst(smooth), CONTINUITY_TOL))
        for k in steep:
            name = k.replace("_", "/", 1)  # dh_dx -> dh/dx
            checks.append(Check(f"{label}: {name} finite and continuous at singular states", 4 * n, worst([k]), CONTINUITY_TOL_MARGIN_GRADIENT))
    return checks


def random_qp_rows(rng: np.random.Generator, n: int, n_rows: int, params: DPCBFParams = DPCBFParams(), alpha: float = 1.0,
                   limits: RobotLimits = RobotLimits(), padded: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n CBF-QPs with ``n_rows`` rows from real DP-CBF terms (``padded``: a random count of them padded), and u_nom."""
    x = np.column_stack([np.zeros(n), np.zeros(n), rng.uniform(-np.pi, np.pi, n), rng.uniform(0.0, 1.0, n)])
    r = limits.radius + 0.05
    dist = rng.uniform(1.02 * params.s * r, 3.0, (n, n_rows))
    ang = rng.uniform(-np.pi, np.pi, (n, n_rows))
    p_o = dist[..., None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    v_o = np.where(rng.uniform(size=(n, n_rows, 1)) < 0.7, 0.0, rng.normal(0.0, 0.8, (n, n_rows, 2)))
    t = dpcbf_terms(x[:, None, :], p_o, v_o, r, params)
    G = t.lg_h.copy()
    b = -t.lf_h - alpha * t.h
    if padded:
        pad = np.arange(n_rows)[None, :] >= rng.integers(1, n_rows + 1, n)[:, None]
        G[pad] = 0.0
        b[pad] = -np.inf
    u_nom = np.column_stack([rng.uniform(-3, 2, n), rng.uniform(-2.5, 2.5, n)])
    return u_nom, G, b


def check_qp(rng: np.random.Generator, n: int, n_rows: int = 12, limits: RobotLimits = RobotLimits()) -> list[Check]:
    """Exact batched QP vs Clarabel: same feasibility flags, same optimum; every row met."""
    u_nom, G, b = random_qp_rows(rng, n, n_rows, limits=limits)
    lo = np.array([limits.a_min, -limits.omega_max])
    hi = np.array([limits.a_max, limits.omega_max])
    ours = solve_cbf_qp(u_nom, G, b, lo, hi)
    ref = solve_cbf_qp_reference(u_nom, G, b, lo, hi, "clarabel")
    both = ours.ok & ref.ok
    dev = float(np.max(np.abs(ours.u[both] - ref.u[both]))) if both.any() else 0.0
    slack = np.einsum("bnk,bk->bn", G[ours.ok], ours.u[ours.ok]) - b[ours.ok]
    worst = float(max(0.0, -np.min(slack))) if slack.size else 0.0
    box = float(max(0.0, np.max(lo - ours.u[ours.ok]), np.max(ours.u[ours.ok] - hi))) if ours.ok.any() else 0.0
    return [
        Check("qp: feasibility flags differ from Clarabel", n, float(np.sum(ours.ok != ref.ok)), 0.0),
        Check("qp: |u - u_Clarabel|", int(both.sum()), dev, QP_TOL),
        Check("qp: row and box violation", int(ours.ok.sum()), max(worst, box), 1e-9),
    ]


@dataclass(frozen=True)
class ClosedLoop:
    """Outcome of seeded closed-loop episodes."""

    min_h: np.ndarray
    """(E,) smallest h over all obstacles and steps while the QP stayed feasible, m/s."""
    checked: np.ndarray
    """(E,) bool: the episode started safe (every h(0) >= 0), so invariance applies."""
    feasible: np.ndarray
    """(E,) bool: the QP was feasible at every step."""


def closed_loop(rng: np.random.Generator, n_episodes: int, params: DPCBFParams = DPCBFParams(), alpha: float = 1.0,
                limits: RobotLimits = RobotLimits(), duration_s: float = 8.0, dt: float = 0.01,
                n_obstacles: int = 4) -> ClosedLoop:
    """Exact unicycle (RK4, zero-order hold over dt s) under the CBF-QP, driven to a goal 8 m ahead
    through ``n_obstacles`` discs, half of them moving at constant velocity; exact state, no perception."""
    e, k = n_episodes, n_obstacles
    r = limits.radius + 0.3
    goal = np.column_stack([np.full(e, 8.0), rng.uniform(-1, 1, e)])
    x = np.column_stack([np.zeros(e), rng.uniform(-0.5, 0.5, e), rng.uniform(-0.3, 0.3, e), np.zeros(e)])
    p_o = np.stack([rng.uniform(1.5, 7.0, (e, k)), rng.uniform(-1.5, 1.5, (e, k))], axis=-1)
    v_o = np.where(rng.uniform(size=(e, k, 1)) < 0.5, 0.0, rng.normal(0.0, 0.4, (e, k, 2)))
    lo = np.array([limits.a_min, -limits.omega_max])
    hi = np.array([limits.a_max, limits.omega_max])
    step = dynamics.xdot_function().map(e)
    # Invariance is a claim about trajectories that start safe: episodes with some h(0) < 0 (an obstacle
    # already closing in) are not checked.
    checked = dpcbf_terms(x[:, None, :], p_o, v_o, r, params).h.min(axis=1) >= 0.0
    feasible = np.ones(e, dtype=bool)
    min_h = np.full(e, np.inf)
    for _ in range(int(round(duration_s / dt))):
        t = dpcbf_terms(x[:, None, :], p_o, v_o, r, params)
        min_h = np.where(feasible, np.minimum(min_h, t.h.min(axis=1)), min_h)
        to_goal = goal - x[:, :2]
        heading_err = np.angle(np.exp(1j * (np.arctan2(to_goal[:, 1], to_goal[:, 0]) - x[:, 2])))
        u_nom = np.column_stack([2.0 * (limits.v_max - x[:, 3]), 2.0 * heading_err])
        res = solve_cbf_qp(u_nom, t.lg_h, -t.lf_h - alpha * t.h, lo, hi)
        feasible &= res.ok
        u = np.where(res.ok[:, None], res.u, np.array([limits.a_min, 0.0]))
        x = _rk4(step, x, u, dt)
        p_o = p_o + dt * v_o
    return ClosedLoop(min_h, checked, feasible)


def check_invariance(rng: np.random.Generator, n_episodes: int) -> list[Check]:
    """Closed loop with exact state: -min h over the episodes that started safe, while the QP was feasible."""
    run = closed_loop(rng, n_episodes)
    worst = float(max(0.0, -np.min(run.min_h[run.checked]))) if run.checked.any() else 0.0
    return [Check("closed loop: -min h while feasible", int(run.checked.sum()), worst, INVARIANCE_TOL)]


def _rk4(step: ca.Function, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    def xdot(state: np.ndarray) -> np.ndarray:
        return np.asarray(step(state.T, u.T)).T

    k1 = xdot(x)
    k2 = xdot(x + 0.5 * dt * k1)
    k3 = xdot(x + 0.5 * dt * k2)
    k4 = xdot(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def verify(seed: int = 0, samples: int = 2000) -> Report:
    """All checks on ``samples`` random states (and samples / 10 QPs, samples / 100 episodes), seeded."""
    rng = np.random.default_rng(seed)
    checks = check_derivatives(rng, samples)
    checks += check_derivatives(rng, max(samples // 4, 1), singular=True)
    checks += check_singular(rng, max(samples // 4, 1))
    checks += check_qp(rng, max(samples // 10, 1))
    checks += check_invariance(rng, max(samples // 100, 2))
    return Report(checks)
