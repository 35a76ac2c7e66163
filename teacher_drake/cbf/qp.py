"""Exact batched CBF-QP for the two-input unicycle, and the online fallback when it is infeasible.

Each problem is the Euclidean projection of u_nom onto a convex polygon:

    minimise ||u - u_nom||^2  subject to  G_i u >= b_i (i = 1..N),  u_min <= u <= u_max,

with u = (a m/s^2, omega rad/s). For a CBF row, G_i = Lg h_i and b_i = -Lf h_i - alpha h_i.
The solver is Seidel's incremental method specialised to a strictly convex
objective: start from the box-clipped u_nom (the optimum of the box alone) and add
rows one at a time; when the current optimum violates row i, the new optimum lies
on the line G_i u = b_i, where it is the projection of u_nom onto that line clamped
to the interval left by the box and the rows added before it (an empty interval proves the
problem infeasible). Every step is closed-form, so the answer is exact up to
rounding; the kernel is compiled with numba and loops over the batch.

The box may differ per state (``u_min``/``u_max`` of shape (B, 2)): the teacher bounds the
acceleration by what the next control period can realise at the state's speed.

Padding: a row with b_i = -inf is always satisfied (use G_i = 0, b_i = -inf), so
batches can mix obstacle counts. Infeasible problems get ``ok = False`` and
``u = NaN``, never u_nom.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

_TOL = 1e-12
"""Relative feasibility tolerance: row i counts as satisfied when G_i u - b_i >= -_TOL (1 + |b_i| + |G_i|_1)."""


@dataclass(frozen=True)
class QPResult:
    """Answers of a batch of CBF-QPs."""

    u: np.ndarray
    """(B, 2) optimal (a m/s^2, omega rad/s); NaN where infeasible."""
    ok: np.ndarray
    """(B,) bool: True where the problem is feasible and ``u`` is its optimum."""


@numba.njit(cache=True, inline="always")
def _interval(lo: float, hi: float, a: float, c: float, scale: float) -> tuple[float, float, bool]:
    """Intersect [lo, hi] with {t : a t >= c}; a row parallel to the line (a ~ 0) only checks c <= 0."""
    if abs(a) <= 1e-12 * scale:
        return lo, hi, c <= _TOL * (1.0 + abs(c) + scale)
    if a > 0.0:
        lo = max(lo, c / a)
    else:
        hi = min(hi, c / a)
    return lo, hi, True


@numba.njit(cache=True, inline="always")
def _row(order0, p):
    """Row processed p-th: the first-processed row ``order0``, then the others in index order."""
    if p == 0:
        return order0
    return p - 1 if p - 1 < order0 else p


@numba.njit(cache=True)
def _solve_one(un0, un1, G, b, k, lo0, lo1, hi0, hi1):
    u0 = min(max(un0, lo0), hi0)
    u1 = min(max(un1, lo1), hi1)
    m = G.shape[1]
    # Seidel's method is exact in any row order; taking the row most violated at the start first means
    # it is usually active, so later rows seldom move the optimum again (fewer interval re-solves).
    first = 0
    worst = 0.0
    for i in range(m):
        v = b[k, i] - G[k, i, 0] * u0 - G[k, i, 1] * u1
        if v > worst:
            worst = v
            first = i
    for p in range(m):
        i = _row(first, p)
        bi = b[k, i]
        if bi == -np.inf:
            continue
        g0 = G[k, i, 0]
        g1 = G[k, i, 1]
        gabs = abs(g0) + abs(g1)
        if g0 * u0 + g1 * u1 - bi >= -_TOL * (1.0 + abs(bi) + gabs):
            continue
        nrm2 = g0 * g0 + g1 * g1
        if nrm2 == 0.0:
            return np.nan, np.nan, False
        # Line G_i u = b_i: u = q + t d, q its point nearest the origin, d its unit direction.
        nrm = np.sqrt(nrm2)
        q0 = bi * g0 / nrm2
        q1 = bi * g1 / nrm2
        d0 = -g1 / nrm
        d1 = g0 / nrm
        lo = -np.inf
        hi = np.inf
        lo, hi, ok = _interval(lo, hi, d0, lo0 - q0, 1.0)
        if ok:
            lo, hi, ok = _interval(lo, hi, -d0, q0 - hi0, 1.0)
        if ok:
            lo, hi, ok = _interval(lo, hi, d1, lo1 - q1, 1.0)
        if ok:
            lo, hi, ok = _interval(lo, hi, -d1, q1 - hi1, 1.0)
        r = 0
        while ok and r < p:
            j = _row(first, r)
            bj = b[k, j]
            if bj != -np.inf:
                gj0 = G[k, j, 0]
                gj1 = G[k, j, 1]
                lo, hi, ok = _interval(lo, hi, gj0 * d0 + gj1 * d1, bj - gj0 * q0 - gj1 * q1, abs(gj0) + abs(gj1))
            r += 1
        if not ok or lo > hi + _TOL * (1.0 + abs(lo) + abs(hi)):
            return np.nan, np.nan, False
        t = d0 * (un0 - q0) + d1 * (un1 - q1)
        t = min(max(t, lo), hi) if lo <= hi else 0.5 * (lo + hi)
        u0 = q0 + t * d0
        u1 = q1 + t * d1
    return u0, u1, True


@numba.njit(cache=True)
def _solve_batch(u_nom, G, b, index, u_min, u_max, out_u, out_ok):
    for p in range(u_nom.shape[0]):
        k = index[p]
        a, w, ok = _solve_one(u_nom[p, 0], u_nom[p, 1], G, b, k, u_min[k, 0], u_min[k, 1], u_max[k, 0], u_max[k, 1])
        out_u[p, 0] = a
        out_u[p, 1] = w
        out_ok[p] = ok


def _check_box(u_min: np.ndarray, u_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(u_min, dtype=np.float64)
    hi = np.asarray(u_max, dtype=np.float64)
    if lo.shape != (2,) or hi.shape != (2,):
        raise ValueError(f"u_min and u_max must have shape (2,), got {lo.shape} and {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
        raise ValueError(f"need finite u_min <= u_max, got u_min={lo}, u_max={hi}")
    return lo, hi


def _check_boxes(u_min: np.ndarray, u_max: np.ndarray, n_states: int) -> tuple[np.ndarray, np.ndarray]:
    """(B, 2) per-state boxes from one (2,) box or (B, 2) boxes; ValueError when empty or non-finite."""
    lo = np.asarray(u_min, dtype=np.float64)
    hi = np.asarray(u_max, dtype=np.float64)
    if lo.shape == (2,) and hi.shape == (2,):
        lo, hi = _check_box(lo, hi)
    elif lo.shape != (n_states, 2) or hi.shape != (n_states, 2):
        raise ValueError(f"u_min and u_max must have shape (2,) or (B, 2) = ({n_states}, 2), got {lo.shape} and {hi.shape}")
    elif not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
        bad = int(np.flatnonzero(~(np.isfinite(lo) & np.isfinite(hi) & (lo <= hi)).all(axis=1))[0])
        raise ValueError(f"need finite u_min <= u_max for every state, state {bad} has u_min={lo[bad]}, u_max={hi[bad]}")
    return (np.ascontiguousarray(np.broadcast_to(lo, (n_states, 2))), np.ascontiguousarray(np.broadcast_to(hi, (n_states, 2))))


@numba.njit(cache=True)
def _bad_rows(G, b):
    """0 if usable; 1 if G holds NaN or inf; 2 if b holds NaN or +inf. One pass, no temporaries."""
    for k in range(G.shape[0]):
        for i in range(G.shape[1]):
            if not (np.isfinite(G[k, i, 0]) and np.isfinite(G[k, i, 1])):
                return 1
            if not b[k, i] < np.inf:
                return 2
    return 0


def _check_rows(G: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    G = np.ascontiguousarray(G, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    if G.ndim != 3 or G.shape[2] != 2:
        raise ValueError(f"G must have shape (B, N, 2), got {G.shape}")
    if b.shape != G.shape[:2]:
        raise ValueError(f"b must have shape {G.shape[:2]} (B, N) to match G, got {b.shape}")
    bad = _bad_rows(G, b)
    if bad == 1:
        raise ValueError("G contains NaN or inf")
    if bad == 2:
        raise ValueError("b contains NaN or +inf (pad unused rows with b = -inf)")
    return G, b


def solve_cbf_qp_indexed(
    u_nom: np.ndarray, G: np.ndarray, b: np.ndarray, index: np.ndarray, u_min: np.ndarray, u_max: np.ndarray
) -> QPResult:
    """Solve P problems that share the rows of B states: problem p uses ``G[index[p]]``, ``b[index[p]]``.

    The relabelling path: many candidate commands per state, the rows computed once per state and never
    copied per candidate.

    Args:
        u_nom: (P, 2) commands to filter.
        G: (B, N, 2) row coefficients. b: (B, N) right-hand sides (-inf pads).
        index: (P,) integer state index of each problem, in [0, B).
        u_min, u_max: (2,) box on (a, omega) shared by all states, or (B, 2) one box per state.
    """
    G, b = _check_rows(G, b)
    lo, hi = _check_boxes(u_min, u_max, G.shape[0])
    u_nom = np.ascontiguousarray(u_nom, dtype=np.float64)
    if u_nom.ndim != 2 or u_nom.shape[1] != 2:
        raise ValueError(f"u_nom must have shape (P, 2), got {u_nom.shape}")
    if not np.all(np.isfinite(u_nom)):
        raise ValueError("u_nom contains NaN or inf")
    index = np.ascontiguousarray(index, dtype=np.int64)
    if index.shape != (u_nom.shape[0],):
        raise ValueError(f"index must have shape ({u_nom.shape[0]},), got {index.shape}")
    if index.size and (index.min() < 0 or index.max() >= G.shape[0]):
        raise ValueError(f"index must lie in [0, {G.shape[0]}), got [{index.min()}, {index.max()}]")
    out_u = np.empty_like(u_nom)
    out_ok = np.empty(u_nom.shape[0], dtype=np.bool_)
    _solve_batch(u_nom, G, b, index, lo, hi, out_u, out_ok)
    return QPResult(out_u, out_ok)


def solve_cbf_qp(u_nom: np.ndarray, G: np.ndarray, b: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> QPResult:
    """Solve B CBF-QPs exactly: minimise ||u - u_nom[k]||^2 s.t. G[k] u >= b[k], u_min <= u <= u_max.

    Args:
        u_nom: (B, 2) nominal commands (a m/s^2, omega rad/s).
        G: (B, N, 2) row coefficients (Lg h). b: (B, N) right-hand sides (-Lf h - alpha h); -inf pads.
        u_min, u_max: (2,) box on (a, omega), or (B, 2) one box per problem.
    Returns:
        ``QPResult`` with ``u`` (B, 2) (NaN where infeasible) and ``ok`` (B,).
    """
    u_nom = np.asarray(u_nom, dtype=np.float64)
    G = np.asarray(G)
    if u_nom.ndim != 2 or G.ndim != 3 or u_nom.shape[0] != G.shape[0]:
        raise ValueError(f"u_nom (B, 2) and G (B, N, 2) must share B, got {u_nom.shape} and {G.shape}")
    return solve_cbf_qp_indexed(u_nom, G, b, np.arange(u_nom.shape[0]), u_min, u_max)


def braking_fallback(G: np.ndarray, b: np.ndarray, u_min: np.ndarray, u_max: np.ndarray, omega_nom: float = 0.0) -> np.ndarray:
    """The online filter's safe action for an infeasible QP: brake fully, steer to violate the rows least.

    a = u_min[0] (strongest braking); omega in [u_min[1], u_max[1]] minimises the worst violation
    max_i max(0, b_i - G_i (a, omega)) (m/s^2, the rows' common unit), exactly: that function is
    convex and piecewise linear in omega, so its minimum is at a bound or a crossing of two rows.
    Among minimisers the one nearest ``omega_nom`` is taken, so steering is not changed needlessly.

    Args:
        G: (N, 2) rows. b: (N,) right-hand sides (-inf pads). u_min, u_max: (2,) box.
        omega_nom: nominal yaw rate, rad/s.
    Returns:
        (2,) command (a m/s^2, omega rad/s).
    """
    lo, hi = _check_box(u_min, u_max)
    G, b = _check_rows(np.asarray(G, dtype=np.float64)[None], np.asarray(b, dtype=np.float64)[None])
    if not np.isfinite(omega_nom):
        omega_nom = 0.0
    live = b[0] > -np.inf
    # Violation of row i at omega: c_i - k_i omega, with the braking term folded into c_i.
    c = b[0, live] - G[0, live, 0] * lo[0]
    k = G[0, live, 1]
    candidates = [lo[1], hi[1], float(np.clip(omega_nom, lo[1], hi[1]))]
    if c.size:
        ci, cj = np.meshgrid(c, c, indexing="ij")
        ki, kj = np.meshgrid(k, k, indexing="ij")
        dk = ki - kj
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # inf / nan are dropped next
            cross = (ci - cj) / dk
        cross = cross[(np.abs(dk) > 0.0) & np.isfinite(cross)]
        candidates.extend(cross[(cross >= lo[1]) & (cross <= hi[1])].tolist())
        # Where every row is met, the zero crossings bound the set of minimisers.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            zero = c / k
        zero = zero[(k != 0.0) & np.isfinite(zero)]
        candidates.extend(zero[(zero >= lo[1]) & (zero <= hi[1])].tolist())
    omegas = np.asarray(candidates)
    if c.size:
        worst = np.maximum(0.0, np.max(c[None, :] - k[None, :] * omegas[:, None], axis=1))
    else:
        worst = np.zeros_like(omegas)
    best = worst <= worst.min() + 1e-12 * (1.0 + worst.min())
    omega = omegas[best][np.argmin(np.abs(omegas[best] - omega_nom))]
    return np.array([lo[0], omega])


def solve_cbf_qp_reference(
    u_nom: np.ndarray, G: np.ndarray, b: np.ndarray, u_min: np.ndarray, u_max: np.ndarray, solver: str = "clarabel"
) -> QPResult:
    """The same problems solved one at a time by a library solver (the oracle for tests and checks).

    Args:
        as ``solve_cbf_qp`` (one box or one per problem); solver: ``"clarabel"`` (interior point,
        tolerances 1e-12) or ``"osqp"`` (ADMM, eps_abs = eps_rel = 1e-8).

    A Clarabel solve that ends without an answer or a certificate of infeasibility (it ran out of iterations: a
    redundant row parallel to a box side can stall it) is solved again by OSQP; only a solve that neither solver
    finishes, or that Clarabel proves infeasible, is reported infeasible.
    """
    import clarabel
    import osqp
    from scipy import sparse

    if solver not in ("clarabel", "osqp"):
        raise ValueError(f"solver must be 'clarabel' or 'osqp', got {solver!r}")
    G, b = _check_rows(G, b)
    los, his = _check_boxes(u_min, u_max, G.shape[0])
    u_nom = np.asarray(u_nom, dtype=np.float64)
    P = sparse.csc_matrix(2.0 * np.eye(2))
    out_u = np.full((G.shape[0], 2), np.nan)
    out_ok = np.zeros(G.shape[0], dtype=bool)
    for k in range(G.shape[0]):
        lo, hi = los[k], his[k]
        live = b[k] > -np.inf
        A = sparse.csc_matrix(np.vstack([G[k, live], np.eye(2)]))
        lower = np.concatenate([b[k, live], lo])
        upper = np.concatenate([np.full(int(live.sum()), np.inf), hi])
        q = -2.0 * u_nom[k]
        if solver == "clarabel":
            settings = clarabel.DefaultSettings()
            settings.verbose = False
            settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-12
            settings.tol_ktratio = 1e-10
            # Clarabel's form A u + s = rhs, s >= 0: stack -G u <= -b, -u <= -u_min, u <= u_max.
            A_c = sparse.vstack([-A, sparse.csc_matrix(np.eye(2))]).tocsc()
            rhs = np.concatenate([-lower, hi])
            sol = clarabel.DefaultSolver(P, q, A_c, rhs, [clarabel.NonnegativeConeT(A_c.shape[0])], settings).solve()
            if sol.status in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
                out_u[k], out_ok[k] = np.asarray(sol.x), True
                continue
            if sol.status in (clarabel.SolverStatus.PrimalInfeasible, clarabel.SolverStatus.AlmostPrimalInfeasible):
                continue
        prob = osqp.OSQP()
        prob.setup(P, q, A, lower, upper, eps_abs=1e-8, eps_rel=1e-8, polishing=False, verbose=False, max_iter=100000)
        res = prob.solve(raise_error=False)
        if res.info.status_val in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
            out_u[k], out_ok[k] = res.x, True
    return QPResult(out_u, out_ok)
