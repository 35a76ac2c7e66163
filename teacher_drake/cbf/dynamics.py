"""The robot's unicycle model, written once as CasADi expressions.

State x = (px m, py m, psi rad, v m/s) in the world frame W; control
u = (a m/s^2, omega rad/s). Control-affine form x' = f(x) + g(x) u with

    px' = v cos psi,  py' = v sin psi,  psi' = omega,  v' = a.

Barriers take their Lie derivatives from these expressions, and the closed-loop
checks integrate ``xdot_function()``, so the model exists in exactly one place.
"""

from __future__ import annotations

import functools

import casadi as ca

STATE_DIM = 4
"""x = (px, py, psi, v)."""
CONTROL_DIM = 2
"""u = (a, omega)."""


def f(x: ca.SX) -> ca.SX:
    """Drift f(x) (4x1): the motion with zero control, in W."""
    return ca.vertcat(x[3] * ca.cos(x[2]), x[3] * ca.sin(x[2]), 0, 0)


def g(x: ca.SX) -> ca.SX:
    """Input matrix g(x) (4x2): column 0 is the effect of a, column 1 that of omega."""
    zero = ca.SX.zeros(1, 1) * x[0]
    return ca.vertcat(
        ca.horzcat(zero, zero),
        ca.horzcat(zero, zero),
        ca.horzcat(zero, 1),
        ca.horzcat(1, zero),
    )


@functools.cache
def xdot_function() -> ca.Function:
    """``casadi.Function('xdot', [x (4), u (2)], [f(x) + g(x) u (4)])``."""
    x = ca.SX.sym("x", STATE_DIM)
    u = ca.SX.sym("u", CONTROL_DIM)
    return ca.Function("xdot", [x, u], [ca.densify(f(x) + g(x) @ u)], ["x", "u"], ["xdot"])
