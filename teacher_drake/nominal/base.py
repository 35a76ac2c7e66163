"""Pieces every nominal policy shares: command bounds, speed tracking and the goal/speed features.

Control u = (a m/s^2, omega rad/s), the robot frame R has x forward and y left.
"""

from __future__ import annotations

import numpy as np

from teacher_drake.limits import RobotLimits


def speed_tracking_accel(v_target: float, v: float, tau_s: float, limits: RobotLimits) -> float:
    """First-order speed tracking: a = (v_target - v) / tau_s, clipped to [a_min, a_max], m/s^2.

    ``v_target`` is first clipped to the speed range [0, v_max], m/s.
    """
    if tau_s <= 0:
        raise ValueError(f"tau_s must be positive, got {tau_s}")
    v_target = float(np.clip(v_target, 0.0, limits.v_max))
    return float(np.clip((v_target - v) / tau_s, limits.a_min, limits.a_max))


STATE_FEATURES = 4
"""Length of ``state_features``."""


def state_features(speed: float, goal_R: np.ndarray, limits: RobotLimits) -> np.ndarray:
    """What a learned policy sees besides the frames, float32 (4,).

    (v / v_max, log(1 + distance to goal / 1 m), cos and sin of the goal bearing in R).
    The log keeps a 30 m goal and a 1 m goal within one order of magnitude.
    """
    goal_R = np.asarray(goal_R, dtype=float).reshape(2)
    dist = float(np.hypot(*goal_R))
    bearing = float(np.arctan2(goal_R[1], goal_R[0]))
    return np.array([speed / limits.v_max, np.log1p(dist), np.cos(bearing), np.sin(bearing)], dtype=np.float32)


def frames_chw(frames: np.ndarray) -> np.ndarray:
    """uint8 (3, H, W, 3) RGB history -> uint8 (9, H, W), channels ordered frame-major (t-2D RGB, t-D RGB, t RGB)."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[0] != 3 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"expected uint8 frames (3, H, W, 3), got {frames.dtype} {frames.shape}")
    return np.ascontiguousarray(frames.transpose(0, 3, 1, 2).reshape(9, *frames.shape[1:3]))


class ForwardPolicy:
    """The aggressive joystick of the hardware test: drive straight at v_target, ignoring everything.

    a = (v_target - v) / tau_s clipped to the bounds, omega = 0.
    """

    name = "forward"
    reads_frames = False

    def __init__(self, v_target: float = 0.75, tau_s: float = 0.1, limits: RobotLimits = RobotLimits()):
        if not 0.0 < v_target <= limits.v_max:
            raise ValueError(f"v_target must be in (0, {limits.v_max}] m/s, got {v_target}")
        self.v_target = v_target
        """Cruise speed, m/s."""
        self.tau_s = tau_s
        """Speed-tracking time constant, s."""
        self.limits = limits

    def reset(self, trial: object) -> None:
        """Nothing to reset."""

    def act(self, obs) -> np.ndarray:
        return np.array([speed_tracking_accel(self.v_target, obs.robot.speed, self.tau_s, self.limits), 0.0])


class RandomPolicy:
    """Uniform random commands over the action box, held for ``hold_steps`` control steps.

    The baseline of the IL learnability test. Seeded per trial from (trial.seed, trial.index),
    so a trial gets the same command sequence every time.
    """

    name = "random"
    reads_frames = False

    def __init__(self, hold_steps: int = 2, limits: RobotLimits = RobotLimits(), seed: int = 0):
        if hold_steps < 1:
            raise ValueError(f"hold_steps must be >= 1, got {hold_steps}")
        self.hold_steps = hold_steps
        self.limits = limits
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._u = np.zeros(2)
        self._step = 0

    def reset(self, trial) -> None:
        self._rng = np.random.default_rng([self.seed, trial.seed, trial.index])
        self._step = 0

    def act(self, obs) -> np.ndarray:
        if self._step % self.hold_steps == 0:
            lo = np.array([self.limits.a_min, -self.limits.omega_max])
            hi = np.array([self.limits.a_max, self.limits.omega_max])
            self._u = self._rng.uniform(lo, hi)
        self._step += 1
        return self._u.copy()
