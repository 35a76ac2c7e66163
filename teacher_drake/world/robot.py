"""The robot: a unicycle integrated exactly over a step of constant command (pure numpy).

State x = (px m, py m, psi rad, v m/s) in W; control u = (a m/s^2, omega rad/s).

    px' = v cos(psi),  py' = v sin(psi),  psi' = omega,  v' = a,   v clipped to [0, v_max].

For constant (a, omega) over a step the solution is closed form; when v reaches
0 or v_max inside the step, the step is split at that instant and the rest
integrated with v held at the bound (a = 0).
"""

from __future__ import annotations

import numpy as np

from teacher_drake.limits import RobotLimits

_SERIES_LIMIT = 1e-2
"""Below this |omega * dt| the path integral is summed as a power series (the closed form cancels badly)."""
_SERIES_TERMS = 8


def clip_command(u: np.ndarray, limits: RobotLimits) -> np.ndarray:
    """(2,) u = (a, omega) clipped to [a_min, a_max] x [-omega_max, omega_max]; error for non-finite input."""
    u = np.asarray(u, float).reshape(-1)
    if u.shape != (2,) or not np.all(np.isfinite(u)):
        raise ValueError(f"command must be 2 finite numbers (a m/s^2, omega rad/s), got {u!r}")
    return np.array([np.clip(u[0], limits.a_min, limits.a_max), np.clip(u[1], -limits.omega_max, limits.omega_max)])


def _displacement(v0: float, a: float, psi0: float, omega: float, t: float) -> complex:
    """Integral over [0, t] of (v0 + a tau) exp(i (psi0 + omega tau)) d tau: the planar displacement as x + i y, m."""
    wt = omega * t
    if abs(wt) < _SERIES_LIMIT:
        # sum_k (i omega)^k / k! * (v0 t^(k+1)/(k+1) + a t^(k+2)/(k+2))
        total = 0.0 + 0.0j
        term = 1.0 + 0.0j
        for k in range(_SERIES_TERMS):
            total += term * (v0 * t ** (k + 1) / (k + 1) + a * t ** (k + 2) / (k + 2))
            term *= 1j * omega / (k + 1)
        return complex(np.exp(1j * psi0) * total)
    e0 = np.exp(1j * psi0)
    e1 = np.exp(1j * (psi0 + wt))
    # d/dtau [ (v0 + a tau) e / (i w) + a e / w^2 ] = (v0 + a tau) e
    return complex(((v0 + a * t) * e1 - v0 * e0) / (1j * omega) + a * (e1 - e0) / omega**2)


def integrate(x: np.ndarray, u: np.ndarray, dt: float, v_max: float) -> np.ndarray:
    """Exact state after ``dt`` s from ``x`` (4,) under constant ``u`` = (a, omega) (already within bounds).

    v is clipped to [0, v_max]: if it reaches a bound within the step, the rest of
    the step runs with v at that bound.
    """
    if dt < 0.0:
        raise ValueError(f"dt must be >= 0, got {dt}")
    px, py, psi, v = (float(c) for c in x)
    a, omega = float(u[0]), float(u[1])
    v = min(max(v, 0.0), v_max)
    t_left = dt
    p = complex(px, py)
    if a > 0.0 and v < v_max:
        t_hit = (v_max - v) / a
    elif a < 0.0 and v > 0.0:
        t_hit = -v / a
    else:
        t_hit = np.inf
        a = 0.0  # at a bound and pushing into it: v stays there
    t1 = min(t_hit, t_left)
    p += _displacement(v, a, psi, omega, t1)
    psi += omega * t1
    v = min(max(v + a * t1, 0.0), v_max)
    t_left -= t1
    if t_left > 0.0:
        p += _displacement(v, 0.0, psi, omega, t_left)
        psi += omega * t_left
    return np.array([p.real, p.imag, psi, v])


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Angle wrapped to [-pi, pi), rad."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
