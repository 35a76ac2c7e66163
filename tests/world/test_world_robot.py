"""Unicycle integration: exact against hand-derived closed forms and against scipy's solve_ivp."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from teacher_drake.limits import RobotLimits
from teacher_drake.world.robot import clip_command, integrate


def _reference(x0, u, dt, v_max):
    """solve_ivp on the clipped unicycle (v' = a only while v stays in [0, v_max])."""

    def f(_t, x):
        a = u[0]
        if (x[3] >= v_max and a > 0) or (x[3] <= 0.0 and a < 0):
            a = 0.0
        return [x[3] * np.cos(x[2]), x[3] * np.sin(x[2]), u[1], a]

    sol = solve_ivp(f, (0.0, dt), x0, rtol=1e-11, atol=1e-12, max_step=dt / 2000)
    return sol.y[:, -1]


def test_straight_line_closed_form():
    x = integrate(np.array([1.0, 2.0, np.pi / 2, 0.2]), np.array([0.5, 0.0]), 1.0, 5.0)
    assert np.allclose(x, [1.0, 2.0 + 0.2 + 0.25, np.pi / 2, 0.7])


def test_constant_speed_circle_closed_form():
    # v = 1, omega = 1: a unit circle; after pi/2 s from the origin heading +x the robot is at (1, 1).
    x = integrate(np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.0, 1.0]), np.pi / 2, 2.0)
    assert np.allclose(x, [1.0, 1.0, np.pi / 2, 1.0], atol=1e-12)


def test_clips_at_zero_and_vmax():
    # Braking from 0.3 m/s at -2 m/s^2 stops after 0.15 s having covered 0.0225 m; then it stands.
    x = integrate(np.array([0.0, 0.0, 0.0, 0.3]), np.array([-2.0, 0.0]), 0.5, 1.0)
    assert np.allclose(x, [0.0225, 0.0, 0.0, 0.0])
    # Accelerating from 0.9 m/s at 1 m/s^2 reaches v_max = 1 after 0.1 s (0.095 m), then 0.4 s at 1 m/s.
    x = integrate(np.array([0.0, 0.0, 0.0, 0.9]), np.array([1.0, 0.0]), 0.5, 1.0)
    assert np.allclose(x, [0.495, 0.0, 0.0, 1.0])


@pytest.mark.parametrize("seed", range(12))
def test_matches_solve_ivp(seed):
    rng = np.random.default_rng(seed)
    limits = RobotLimits()
    x0 = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi), rng.uniform(0.0, limits.v_max)])
    u = clip_command(rng.uniform([-2.5, -2.0], [1.5, 2.0]), limits)
    if seed % 4 == 0:
        u[1] = rng.uniform(-1e-4, 1e-4)  # series branch
    dt = float(rng.choice([0.05, 0.1, 0.7]))
    assert np.allclose(integrate(x0, u, dt, limits.v_max), _reference(x0, u, dt, limits.v_max), atol=1e-7)


def test_bad_command_is_rejected():
    with pytest.raises(ValueError, match="finite"):
        clip_command(np.array([np.nan, 0.0]), RobotLimits())
    assert np.allclose(clip_command(np.array([5.0, -9.0]), RobotLimits()), [1.0, -1.5])
