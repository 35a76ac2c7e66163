"""Physical limits of the robot, shared by the world's integrator and the teacher's QP."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RobotLimits:
    """Unicycle bounds. Control u = (a, omega)."""

    a_min: float = -2.0
    """Strongest braking, m/s^2."""
    a_max: float = 1.0
    """Strongest acceleration, m/s^2."""
    omega_max: float = 1.5
    """Yaw-rate bound |omega| <= omega_max, rad/s."""
    v_max: float = 1.0
    """Speed is clipped to [0, v_max], m/s."""
    radius: float = 0.25
    """Disc footprint radius, m."""

    def __post_init__(self) -> None:
        if not (self.a_min < 0.0 < self.a_max and self.omega_max > 0.0 and self.v_max > 0.0 and self.radius > 0.0):
            raise ValueError(f"inconsistent robot limits: {self}")

    @property
    def u_min(self) -> np.ndarray:
        """(2,) lower corner of the command box (a_min m/s^2, -omega_max rad/s)."""
        return np.array([self.a_min, -self.omega_max])

    @property
    def u_max(self) -> np.ndarray:
        """(2,) upper corner of the command box (a_max m/s^2, omega_max rad/s)."""
        return np.array([self.a_max, self.omega_max])
