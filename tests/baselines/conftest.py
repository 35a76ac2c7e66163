"""Shared helpers for the baseline filters' tests: hand-built observations and a one-obstacle yard."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_drake.observation import Observation, PrivilegedObservation, RobotObservation
from teacher_drake.world.scene import Obstacle, Scene

YARD = Scene(
    name="yard",
    boundary=((-6.0, -4.0), (6.0, -4.0), (6.0, 4.0), (-6.0, 4.0)),
    obstacles=(Obstacle("block", "box", 1.0, center=(2.0, 0.0), size=(0.6, 1.2)),),
)
"""A 0.6 x 1.2 m block whose face at x = 1.7 m is head-on to a robot on the x axis facing +x."""
FAR_HUMAN = np.array([-5.0, 3.5])


def observation(x, p_WH=FAR_HUMAN, human_radius: float = 0.25) -> Observation:
    """An observation at robot state ``x`` (4,) with the human standing at ``p_WH`` (rays and frames unused)."""
    x = np.asarray(x, float)
    track = np.tile(np.asarray(p_WH, float), (4, 1))
    privileged = PrivilegedObservation(
        x=x,
        ray_bearings=np.zeros(1),
        ray_ranges=np.full(1, np.inf),
        human_track=track,
        human_visible=np.zeros(3, bool),
        human_radius=human_radius,
        stride_s=0.3,
    )
    robot = RobotObservation(frames=np.zeros((3, 40, 80, 3), np.uint8), speed=float(x[3]), goal_R=np.zeros(2))
    return Observation(robot=robot, privileged=privileged)


@pytest.fixture(scope="session")
def yard() -> Scene:
    return YARD


@pytest.fixture(scope="session")
def obs_at():
    """``observation(x, p_WH=..., human_radius=...)``: a hand-built observation."""
    return observation
