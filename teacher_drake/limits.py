"""Physical limits of the robot, shared by the world's integrator and the teacher's QP."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STOPPED_SPEED_MPS = 0.05
"""Below this speed the robot is at rest, m/s: to the human, who steers around a standing robot, and to
collection, which ends a rollout once the robot has stood this still for ``CollectConfig.rest_stop_s``."""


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

    def action_box(self, v: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(..., 2) lower and upper corners of the box of realisable commands at speeds ``v`` (...) m/s.

        A command held for one control period ``period_s`` (s) must keep the clipped speed in
        [0, v_max]: a in [max(a_min, -v/T), min(a_max, (v_max - v)/T)], omega in [-omega_max, omega_max].
        The speed is taken clipped to [0, v_max] as the plant clips it, so the box is never empty. This is
        the one home of the formula: the teacher's QP uses it, the student's graph
        (``StudentNet.clip_to_box``) mirrors it in torch, and tests hold the mirror to it.
        """
        if not period_s > 0.0:
            raise ValueError(f"control period must be > 0 s, got {period_s}")
        v = np.clip(np.asarray(v, dtype=np.float64), 0.0, self.v_max)
        lo = np.broadcast_to(self.u_min, v.shape + (2,)).copy()
        hi = np.broadcast_to(self.u_max, v.shape + (2,)).copy()
        lo[..., 0] = np.maximum(self.a_min, -v / period_s)
        hi[..., 0] = np.minimum(self.a_max, (self.v_max - v) / period_s)
        return lo, hi
