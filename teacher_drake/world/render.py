"""Render a scene's RGB images from any camera pose (RenderEngineVtk, headless).

Used by the world (the robot's camera), by ``dcbf scene render`` and by
``reconstruct/`` (phone-like videos of a test room). Frames: W world (z up),
C camera in the Drake/OpenCV convention (+z forward, +x right, +y down).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from teacher_drake.world.drake_scene import DrakeScene, RenderStyle
from teacher_drake.world.human_body import HumanBody
from teacher_drake.world.scene import Scene


class SceneRenderer:
    """Renders ``scene`` (its folder holds the textures and meshes it names).

    Every obstacle is shown with its generated textured visual, or its ``mesh``
    (a textured OBJ, vertices in W) when it names one; the floor likewise.
    With ``human`` a human body is in the scene too; place it with
    ``set_human_pose`` (it starts far out of view).
    """

    def __init__(self, scene: Scene, folder: Path, *, human: HumanBody | None = None, style: RenderStyle = RenderStyle()) -> None:
        self.drake = DrakeScene(scene, Path(folder), human=human, style=style)

    def set_human_pose(self, x: float, y: float, heading: float) -> None:
        """Place the human at (x, y) m in W facing ``heading`` rad (counter-clockwise from +x_W)."""
        self.drake.set_human_pose(x, y, heading)

    def render(self, X_WC: np.ndarray, width: int, height: int, fov_y_rad: float) -> np.ndarray:
        """RGB uint8 (height, width, 3) seen by a pinhole camera at pose X_WC.

        Args:
            X_WC: 4x4 pose of camera frame C in world W (C: +z forward, +x right, +y down), m.
            width, height: image size, px.
            fov_y_rad: vertical field of view, rad.
        """
        return self.drake.render(X_WC, width, height, fov_y_rad)


def look_at(p_WC: np.ndarray, p_WT: np.ndarray, up_W: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """4x4 X_WC of a camera at ``p_WC`` looking at target ``p_WT`` (both in W, m), image up along ``up_W``."""
    p_WC, p_WT = np.asarray(p_WC, float), np.asarray(p_WT, float)
    z = p_WT - p_WC
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("look_at: camera and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_W, float))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to up_W")
    x /= np.linalg.norm(x)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    X[:3, 3] = p_WC
    return X


def robot_camera_pose(x: float, y: float, psi: float, mount_forward_m: float, mount_height_m: float, pitch_rad: float = 0.0) -> np.ndarray:
    """4x4 X_WC of the robot's camera for robot pose (x, y) m, heading ``psi`` rad; pitched down by ``pitch_rad``."""
    c, s = np.cos(psi), np.sin(psi)
    forward = np.array([c, s, 0.0])
    left = np.array([-s, c, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    z = np.cos(pitch_rad) * forward - np.sin(pitch_rad) * up
    y_axis = -(np.cos(pitch_rad) * up + np.sin(pitch_rad) * forward)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([-left, y_axis, z])
    X[:3, 3] = np.array([x, y, 0.0]) + mount_forward_m * forward + mount_height_m * up
    return X


def fov_y_from_x(fov_x_rad: float, width: int, height: int) -> float:
    """Vertical field of view, rad, of a pinhole camera with horizontal field of view ``fov_x_rad`` and square pixels."""
    return float(2.0 * np.arctan(np.tan(0.5 * fov_x_rad) * height / width))
