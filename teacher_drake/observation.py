"""The observation contract: what the robot (and so the student) sees, and what only the teacher sees.

One structure, two named parts, imported by the world, the teacher, the nominal
policies, data collection, training, export and the robot runtime alike:

- ``RobotObservation``: what is on board a real robot. The RGB history at
  steps (t-2D, t-D, t), the wheel speed and the goal from odometry. The student
  filter sees ``frames`` and ``speed`` (plus the nominal command it filters);
  nominal policies additionally see ``goal_R``.
- ``PrivilegedObservation``: what only the simulator knows, restricted to what
  the student could infer from its frames: the exact robot state, the nearest
  static hit per bearing inside the camera field of view, and the human's track
  with per-frame visibility. The teacher's observation model turns this into
  barrier inputs.

D is the history stride in control steps (``HistoryConfig.stride_steps``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HISTORY_LENGTH = 3
"""Frames in the student's history: t-2D, t-D, t."""


@dataclass(frozen=True)
class HistoryConfig:
    stride_steps: int = 3
    """D: control steps between history frames (3 steps at 10 Hz = 0.3 s)."""
    control_period_s: float = 0.1
    """Control step, s (10 Hz)."""

    @property
    def stride_s(self) -> float:
        """D in seconds."""
        return self.stride_steps * self.control_period_s


@dataclass(frozen=True)
class RobotObservation:
    """What the robot has on board at control step t."""

    frames: np.ndarray
    """uint8 (3, H, W, 3) RGB at t-2D, t-D, t (oldest first); before 2D steps have passed the first frame repeats."""
    speed: float
    """Wheel speed v, m/s (>= 0)."""
    goal_R: np.ndarray
    """(2,) goal position in the robot frame R (x forward, y left), m, from odometry. For nominal policies only."""


@dataclass(frozen=True)
class PrivilegedObservation:
    """What only the simulator knows at control step t (all in world frame W)."""

    x: np.ndarray
    """(4,) robot state (px m, py m, psi rad, v m/s) in W."""
    ray_bearings: np.ndarray
    """(N,) bearings of the static-geometry rays relative to the heading, rad, counter-clockwise positive,
    spanning the camera's horizontal field of view."""
    ray_ranges: np.ndarray
    """(N,) distance from the robot centre to the nearest static surface along each bearing, m;
    ``inf`` where nothing is hit within the camera's far range."""
    human_track: np.ndarray
    """(4, 2) true human position in W at t-3D, t-2D, t-D, t, m. The last three entries are the history
    frames' steps; the teacher estimates the human from those only (``perception.estimate_human``), the
    first (one stride before the oldest frame) is kept for offline analysis."""
    human_visible: np.ndarray
    """(3,) bool: the human visible at t-2D, t-D, t: some point of its body inside the image and not hidden by a
    static obstacle (``teacher_drake.world.visibility``, the one rule)."""
    human_radius: float
    """Radius of the human's footprint disc, m."""
    stride_s: float
    """D in seconds (nominal time between consecutive history frames)."""
    history_age_s: np.ndarray | None = None
    """(3,) age of the history frames t-2D, t-D, t (and of ``human_track[1:]``), s: (2D, D, 0) once 2D
    steps have passed; before that the indices clamp at the episode's first step, so the ages are smaller
    (at step k: (min(k, 2D), min(k, D), 0) control periods). The teacher divides by these actual gaps.
    None: evenly spaced (2D, D, 0)."""
    human_box_px: np.ndarray | None = None
    """(4,) the human's box in frame t, (u_left, u_right, v_top, v_bottom) px, pixel-edge coordinates (column j
    spans [j, j + 1)): the bounding box of its unoccluded body, clipped to the image; NaN where not visible (the image-space
    auxiliary target; ``teacher_drake.world.visibility``). None: not recorded."""


@dataclass(frozen=True)
class Observation:
    """Both parts at one control step."""

    robot: RobotObservation
    privileged: PrivilegedObservation
