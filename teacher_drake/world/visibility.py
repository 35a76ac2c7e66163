"""What the robot's camera sees of the human: the one visibility rule, and where the human is in the image.

The human is visible in a frame when any of its body points is inside the image and not hidden by a
static obstacle. The body points (``body_points``) span the person as the camera sees it: ``BODY_ACROSS``
points across its width (2 x radius, perpendicular to the line of sight, so its left and right edges are
points) at each of the heights ``BODY_HEIGHTS`` (feet, knees, hips, shoulders, top of the head). A point is
inside the image when it lies in front of the camera within ``far_m`` and projects inside the W x H pixel
rectangle of the pinhole camera the renderer uses (square pixels, principal point at the image centre). It is
hidden when the segment from the camera to it passes through an obstacle's prism below the obstacle's top
(``Occluders``: every obstacle stands from the floor to its ``height``, so a person behind a sofa shows its
head). The world records this per frame (``PrivilegedObservation.human_visible``); the teacher and the
student's visibility label read that one record (``teacher_drake.cbf.perception.human_seen``).

The image-space box of the human is the bounding box of the projections of its unoccluded body points in
front of the camera, clipped to the image (a point beyond the border stands for the body up to the border):
(u_left, u_right, v_top, v_bottom) in pixel-edge coordinates (column j spans u in [j, j + 1), row i spans
v in [i, i + 1)); NaN where the human is not visible. Where an obstacle hides part of the body the box's
edge there is exact to the spacing of the body points (1/8 of the width, 1/4 of the height at most).

Frames: W world (z up), C camera (+z forward, +x right, +y down); positions in m, pixels in px.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teacher_drake.world.scene import Scene
from teacher_drake.world.scene_geometry import Footprints

BODY_HEIGHTS = (0.0, 0.25, 0.47, 0.81, 1.0)
"""Heights of the body points as fractions of the body's height: feet, knees, hips, shoulders, top of the head."""
BODY_ACROSS = 9
"""Body points across the person's width at each height, edge to edge."""


@dataclass(frozen=True)
class HumanView:
    """The human in one camera frame."""

    visible: bool
    """Some body point is inside the image and not hidden by a static obstacle."""
    box_px: np.ndarray
    """(4,) float32 (u_left, u_right, v_top, v_bottom) px of the unoccluded body, clipped to the image; NaN when not visible."""


@dataclass(frozen=True)
class Occluders:
    """A scene's obstacles as prisms from the floor to their height (W; m): its exact footprints with their tops."""

    footprints: Footprints
    """The discs and convex polygons (``scene_geometry.Footprints``: discs are the cylinders, polygons the rest, in
    scene order)."""
    disc_heights: np.ndarray
    """(Nd,) top above the floor of each disc, m."""
    poly_heights: np.ndarray
    """(Np,) top above the floor of each polygon, m."""

    @classmethod
    def from_scene(cls, scene: Scene) -> Occluders:
        return cls(
            footprints=Footprints.from_scene(scene),
            disc_heights=np.array([ob.height for ob in scene.obstacles if ob.shape == "cylinder"], float),
            poly_heights=np.array([ob.height for ob in scene.obstacles if ob.shape != "cylinder"], float),
        )

    def hidden(self, p_WC: np.ndarray, p_WP: np.ndarray) -> np.ndarray:
        """(P,) bool: the segment from the camera ``p_WC`` (3,) to each point ``p_WP`` (P, 3) (W, m) passes through
        some obstacle below its top (grazing a face or a corner does not hide)."""
        c, p = np.asarray(p_WC, float), np.atleast_2d(np.asarray(p_WP, float))
        d = p[:, :2] - c[:2]
        out = np.zeros(p.shape[0], dtype=bool)
        f = self.footprints
        if f.seg_a.shape[0]:
            e = f.seg_b - f.seg_a
            # the segment c + s d is inside edge k's half-plane where alpha_k + beta_k s >= 0
            alpha = e[:, 0] * (c[1] - f.seg_a[:, 1]) - e[:, 1] * (c[0] - f.seg_a[:, 0])
            beta = e[None, :, 0] * d[:, None, 1] - e[None, :, 1] * d[:, None, 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                root = -alpha[None, :] / beta
            lower = np.maximum.reduceat(np.where(beta > 0.0, root, -np.inf), f.poly_start, axis=1)
            upper = np.minimum.reduceat(np.where(beta < 0.0, root, np.inf), f.poly_start, axis=1)
            parallel_out = np.maximum.reduceat((beta == 0.0) & (alpha[None, :] < 0.0), f.poly_start, axis=1)
            out |= _blocked(np.maximum(lower, 0.0), np.minimum(upper, 1.0), ~parallel_out, c[2], p[:, 2:3], self.poly_heights)
        if f.disc_radii.size:
            rel = c[None, :2] - f.disc_centers
            a = np.sum(d * d, axis=1)[:, None]
            b = d @ rel.T
            cc = np.sum(rel * rel, axis=1)[None, :] - f.disc_radii[None, :] ** 2
            disc = b * b - a * cc
            root = np.sqrt(np.maximum(disc, 0.0))
            with np.errstate(divide="ignore", invalid="ignore"):
                s1, s2 = (-b - root) / a, (-b + root) / a
            out |= _blocked(np.maximum(s1, 0.0), np.minimum(s2, 1.0), (disc > 0.0) & (a > 0.0), c[2], p[:, 2:3], self.disc_heights)
        return out


def _blocked(s_in: np.ndarray, s_out: np.ndarray, crosses: np.ndarray, z_c: float, z_p: np.ndarray, top: np.ndarray) -> np.ndarray:
    """(P,) any obstacle k whose footprint the segment crosses over [s_in, s_out] (P, K) at a height below ``top`` (K,):
    the segment's height is linear in s, so its lowest point inside the footprint is at one of the two ends."""
    lowest = np.minimum(z_c + s_in * (z_p - z_c), z_c + s_out * (z_p - z_c))
    return np.any(crosses & (s_in < s_out) & (lowest < top[None, :]), axis=1)


def body_points(p_WH: np.ndarray, p_WC: np.ndarray, height_m: float, half_width_m: float) -> np.ndarray:
    """(len(BODY_HEIGHTS) * BODY_ACROSS, 3) body points in W, m, of a person standing at ``p_WH`` (2,) seen from
    the camera at ``p_WC`` (3,): across its width 2 ``half_width_m`` perpendicular to the line of sight, at the
    heights ``BODY_HEIGHTS`` x ``height_m``."""
    p_WH = np.asarray(p_WH, float)
    sight = p_WH - np.asarray(p_WC, float)[:2]
    norm = float(np.linalg.norm(sight))
    across = np.array([-sight[1], sight[0]]) / norm if norm > 1e-9 else np.array([0.0, 1.0])
    offsets = np.linspace(-half_width_m, half_width_m, BODY_ACROSS)
    xy = p_WH[None, :] + offsets[:, None] * across[None, :]
    z = np.asarray(BODY_HEIGHTS, float) * height_m
    return np.concatenate([np.repeat(xy, z.size, axis=0), np.tile(z, BODY_ACROSS)[:, None]], axis=1)


def project(X_WC: np.ndarray, p_WP: np.ndarray, width: int, height: int, fov_x_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """(P, 2) pixel coordinates (u right, v down; pixel-edge convention, px) and (P,) depth along +z_C, m, of
    points ``p_WP`` (P, 3) in W seen by a pinhole camera at ``X_WC`` (4x4) with square pixels, focal length
    f = (W / 2) / tan(fov_x / 2) px and the principal point at the image centre (the renderer's camera)."""
    R_WC, p_WC = X_WC[:3, :3], X_WC[:3, 3]
    p_CP = (np.atleast_2d(np.asarray(p_WP, float)) - p_WC) @ R_WC
    f = 0.5 * width / np.tan(0.5 * fov_x_rad)
    z = p_CP[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.column_stack([0.5 * width + f * p_CP[:, 0] / z, 0.5 * height + f * p_CP[:, 1] / z])
    return uv, z


def human_view(X_WC: np.ndarray, width: int, height: int, fov_x_rad: float, near_m: float, far_m: float,
               p_WH: np.ndarray, body_height_m: float, half_width_m: float, occluders: Occluders) -> HumanView:
    """The human standing at ``p_WH`` (2,) in W, m, in the frame of the camera at ``X_WC`` (see the module docstring).

    Args:
        X_WC: 4x4 camera pose in W. width, height: image size, px. fov_x_rad: horizontal field of view, rad.
        near_m, far_m: depth range of the camera, m.
        body_height_m: the person's height, m. half_width_m: half its width, m (its footprint radius).
        occluders: the scene's obstacles.
    """
    points = body_points(p_WH, X_WC[:3, 3], body_height_m, half_width_m)
    uv, depth = project(X_WC, points, width, height, fov_x_rad)
    front = (depth >= near_m) & (depth <= far_m)
    clear = front.copy()
    if clear.any():
        clear[front] = ~occluders.hidden(X_WC[:3, 3], points[front])
    seen = clear & (uv[:, 0] >= 0.0) & (uv[:, 0] <= width) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= height)
    if not seen.any():
        return HumanView(False, np.full(4, np.nan, dtype=np.float32))
    # unoccluded points beyond the image's border stand for the body up to that border
    u, v = np.clip(uv[clear, 0], 0.0, width), np.clip(uv[clear, 1], 0.0, height)
    return HumanView(True, np.array([u.min(), u.max(), v.min(), v.max()], dtype=np.float32))
