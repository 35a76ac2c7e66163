"""Top-down maps of a scene (numpy + OpenCV drawing, no I/O): obstacles, boundary, paths, robot, human, goal.

Image rows run from +y_W (top) to -y_W (bottom), columns along +x_W, so the map
reads like a plan with x to the right and y up.
"""

from __future__ import annotations

import cv2
import numpy as np

from teacher_drake.world.scene import Scene
from teacher_drake.world.scene_geometry import footprint_polygon

BGR = tuple[int, int, int]
_FREE = (235, 235, 235)
_OUTSIDE = (200, 200, 200)
_OBSTACLE = (90, 90, 90)
ROBOT_COLOR = (40, 120, 230)
HUMAN_COLOR = (220, 60, 50)
GOAL_COLOR = (40, 170, 60)
INTERVENTION_COLOR = (250, 160, 0)


class TopDownMap:
    """Draws ``scene`` seen from above at ``px_per_m`` pixels per metre (RGB images, uint8)."""

    def __init__(self, scene: Scene, px_per_m: float = 20.0, margin_m: float = 0.5) -> None:
        b = np.asarray(scene.boundary, float)
        self.px_per_m = px_per_m
        self.lo = b.min(axis=0) - margin_m
        hi = b.max(axis=0) + margin_m
        self.size = (int(np.ceil((hi[0] - self.lo[0]) * px_per_m)), int(np.ceil((hi[1] - self.lo[1]) * px_per_m)))
        """(width, height) px."""
        self._height_m = hi[1] - self.lo[1]
        img = np.full((self.size[1], self.size[0], 3), _OUTSIDE, np.uint8)
        cv2.fillPoly(img, [self.to_px(b)], _FREE)
        for ob in scene.obstacles:
            color = tuple(int(255 * 0.6 * c) for c in ob.color) if not ob.texture else _OBSTACLE
            cv2.fillPoly(img, [self.to_px(footprint_polygon(ob))], color, lineType=cv2.LINE_AA)
        cv2.polylines(img, [self.to_px(b)], True, (60, 60, 60), 1, cv2.LINE_AA)
        self._base = img

    def to_px(self, p_W: np.ndarray) -> np.ndarray:
        """Integer pixel coordinates (..., 2) of W points (..., 2), m."""
        p = np.asarray(p_W, float)
        u = (p[..., 0] - self.lo[0]) * self.px_per_m
        v = (self._height_m - (p[..., 1] - self.lo[1])) * self.px_per_m
        return np.stack([u, v], axis=-1).round().astype(np.int32)

    def base(self) -> np.ndarray:
        """A copy of the static map."""
        return self._base.copy()

    def draw(
        self,
        robot_path: np.ndarray | None = None,
        human_path: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        robot_radius: float = 0.25,
        human_radius: float = 0.25,
        interventions: np.ndarray | None = None,
        rays: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """The map with trajectories and the current robot and human (the last rows of the paths).

        Args:
            robot_path: (T, >=3) robot states (px, py, psi, ...) in W.
            human_path: (T, 2) human positions in W.
            goal: (2,) goal in W with its 1 m success circle.
            interventions: (T-1,) bool, marks where the filter changed the command.
            rays: (origin (2,), hit points (N, 2)) to draw the static rays.
        """
        img = self.base()
        r = lambda m: max(1, int(round(m * self.px_per_m)))  # noqa: E731
        if goal is not None:
            g = tuple(self.to_px(goal))
            cv2.circle(img, g, r(1.0), GOAL_COLOR, 1, cv2.LINE_AA)
            cv2.drawMarker(img, g, GOAL_COLOR, cv2.MARKER_CROSS, r(0.5), 2)
        if rays is not None:
            o = tuple(self.to_px(rays[0]))
            for hit in rays[1]:
                if np.all(np.isfinite(hit)):
                    cv2.line(img, o, tuple(self.to_px(hit)), (170, 200, 240), 1, cv2.LINE_AA)
        if human_path is not None and len(human_path):
            cv2.polylines(img, [self.to_px(human_path)], False, HUMAN_COLOR, 1, cv2.LINE_AA)
            cv2.circle(img, tuple(self.to_px(human_path[-1])), r(human_radius), HUMAN_COLOR, -1, cv2.LINE_AA)
        if robot_path is not None and len(robot_path):
            pts = self.to_px(robot_path[:, :2])
            cv2.polylines(img, [pts], False, ROBOT_COLOR, 1, cv2.LINE_AA)
            if interventions is not None:
                for k in np.nonzero(np.asarray(interventions, bool))[0]:
                    if k + 1 < len(pts):
                        cv2.circle(img, tuple(pts[k + 1]), 2, INTERVENTION_COLOR, -1)
            x, y, psi = robot_path[-1, :3]
            c = tuple(pts[-1])
            cv2.circle(img, c, r(robot_radius), ROBOT_COLOR, -1, cv2.LINE_AA)
            tip = tuple(self.to_px(np.array([x + 2 * robot_radius * np.cos(psi), y + 2 * robot_radius * np.sin(psi)])))
            cv2.line(img, c, tip, (255, 255, 255), 2, cv2.LINE_AA)
        return img
