"""What the robot's camera sees of the human: the one visibility rule, and where the human is in the image.

The human is visible in a frame when the camera draws some of it: when, for one of the solids the renderer
draws (``teacher_drake.world.human_body.body_shape``: legs, arms, torso, neck and head, turned by the human's
heading), the box of its body points that lie in front of the camera within ``far_m`` and are not hidden by a
static obstacle contains the centre (j + 0.5, i + 0.5) of some pixel. A body that covers no pixel's centre is
not drawn: neither a sliver at the image's border nor a far arm between two columns is seen.

The body points (``body_points``) of a solid are its two footprint vertices at the extreme bearings from the
camera (its left and right edges in the image), the chord between them (``ACROSS`` points, edge to edge) and the
vertex nearest the camera (the lowest point of its bottom and the highest of its top in the image), at
``LEVELS`` heights from its bottom to its top; for the head, its equator and the sphere's meridian facing the
camera. A person walking across the view is 0.22 m wide, one facing the camera 0.47 m (arms included). Points
project through the pinhole camera the renderer uses: square pixels, the optical axis through the centre of
pixel (W/2 - 1, H/2 - 1), as measured against the renderer's label image. A point is hidden when the segment
from the camera to it passes through an obstacle's prism below the obstacle's top (``Occluders``: every
obstacle stands from the floor to its ``height``, so a person behind a sofa shows its head). The world records
this per frame (``PrivilegedObservation.human_visible``); the teacher and the student's visibility label read
that one record (``teacher_drake.cbf.perception.human_seen``).

The image-space box of the human is the bounding box of the projections of its unoccluded body points in
front of the camera, clipped to the image (a point beyond the border stands for the body up to the border):
(u_left, u_right, v_top, v_bottom) in pixel-edge coordinates (column j spans u in [j, j + 1), row i spans
v in [i, i + 1)); NaN where the human is not visible. Where an obstacle hides part of the body the box's
edge there is exact to the spacing of the body points (a quarter of a solid's width, a third of its height).

Until 2026-12-25 (dataset schema 2) the body points spanned the 0.5 m footprint disc at five heights whatever
the heading, with the principal point half a pixel off: of the states it called seen under 1.5 m, 5 % (97 of
1,870) showed no pixel of the person in any of their three frames (200 rendered lobby validation trials,
``benchmarks/perception.py --section rule``); this rule is wrong in 9 + 9 of 16,115 drawn states.

Frames: W world (z up), C camera (+z forward, +x right, +y down); positions in m, pixels in px.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from teacher_drake.world.human_body import HEAD_LONGITUDES, BodyShape
from teacher_drake.world.scene import Scene
from teacher_drake.world.scene_geometry import Footprints

ACROSS = 5
"""Body points across each solid, edge to edge."""
LEVELS = 4
"""Heights per solid, bottom to top (one for the head's equator)."""


@dataclass(frozen=True)
class HumanView:
    """The human in one camera frame."""

    visible: bool
    """Some solid's unhidden body points, in front of the camera, span a box that holds a pixel's centre."""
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


@dataclass(frozen=True)
class _Sampling:
    """``body_points``' layout for one ``BodyShape``, computed once: the footprints padded to one array, and for
    every body point the solid, the slot along its chord (ACROSS: the nearest vertex) and the height it takes."""

    footprints: np.ndarray
    """(S, K, 2) footprint vertices in H, m, padded by repeating each solid's first vertex."""
    centers: np.ndarray
    """(S, 2) in H, m."""
    solid: np.ndarray
    """(P,) the solid of each point, non-decreasing."""
    slot: np.ndarray
    """(P,) 0..ACROSS-1 along the chord, ACROSS for the nearest vertex."""
    z: np.ndarray
    """(P,) height above the floor, m."""

    @classmethod
    def of(cls, shape: BodyShape) -> _Sampling:
        solids = shape.solids
        k = max(len(s.footprint) for s in solids)
        feet = np.stack([np.concatenate([s.footprint, np.repeat(s.footprint[:1], k - len(s.footprint), axis=0)]) for s in solids])
        solid, slot, z = [], [], []
        for i, s in enumerate(solids):
            levels = np.linspace(s.z0, s.z1, LEVELS if s.z1 > s.z0 else 1)
            solid.append(np.full((ACROSS + 1) * levels.size, i))
            slot.append(np.repeat(np.arange(ACROSS + 1), levels.size))
            z.append(np.tile(levels, ACROSS + 1))
        return cls(feet, np.stack([s.center for s in solids]), np.concatenate(solid), np.concatenate(slot), np.concatenate(z))


@functools.lru_cache(maxsize=8)
def _sampling(shape: BodyShape) -> _Sampling:
    """The layout of ``shape`` (by identity; a world keeps one shape per episode), kept for the last few shapes: it
    costs about a third of a ``human_view`` call to build."""
    return _Sampling.of(shape)


def body_points(shape: BodyShape, p_WH: np.ndarray, heading_rad: float, p_WC: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P, 3) points in W, m, on the solids of ``shape`` for a person standing at ``p_WH`` (2,) facing
    ``heading_rad`` (from +x_W), as seen from the camera at ``p_WC`` (3,) (see the module docstring), and (P,) the
    index of the solid each lies on (``shape.solids``; the head's meridian with its equator), non-decreasing."""
    layout = _sampling(shape)
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    R = np.array([[c, -s], [s, c]])
    p_WH, eye = np.asarray(p_WH, float), np.asarray(p_WC, float)[:2]
    verts = layout.footprints @ R.T + p_WH
    sight = layout.centers @ R.T + p_WH - eye
    rel = verts - eye
    bearing = np.arctan2(sight[:, None, 0] * rel[..., 1] - sight[:, None, 1] * rel[..., 0], np.einsum("skd,sd->sk", rel, sight))
    rows = np.arange(len(verts))
    left, right = verts[rows, np.argmax(bearing, axis=1)], verts[rows, np.argmin(bearing, axis=1)]
    nearest = verts[rows, np.argmin(np.einsum("skd,skd->sk", rel, rel), axis=1)]
    slots = np.concatenate([left[:, None] + np.linspace(0.0, 1.0, ACROSS)[None, :, None] * (right - left)[:, None], nearest[:, None]], axis=1)
    points = np.column_stack([slots[layout.solid, layout.slot], layout.z])
    # the head's top and chin in the image lie on the mesh's meridian facing the camera
    to_eye = (eye - (shape.head_center[:2] @ R.T + p_WH)) @ R
    step = 2.0 * np.pi / HEAD_LONGITUDES
    meridian = shape.head_meridian(step * np.round(np.arctan2(to_eye[1], to_eye[0]) / step))
    points = np.concatenate([points, np.column_stack([meridian[:, :2] @ R.T + p_WH, meridian[:, 2]])])
    return points, np.concatenate([layout.solid, np.full(len(meridian), len(layout.centers) - 1)])


def covers_pixel_centre(uv: np.ndarray, owner: np.ndarray, width: int, height: int) -> bool:
    """Whether some solid's box (the hull of its points' pixel coordinates ``uv`` (P, 2), px, grouped by the
    non-decreasing ``owner`` (P,)) contains the centre (j + 0.5, i + 0.5) of a pixel of the W x H image."""
    if not owner.size:
        return False
    starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
    lo, hi = np.minimum.reduceat(uv, starts, axis=0), np.maximum.reduceat(uv, starts, axis=0)
    lo, hi = np.maximum(lo, 0.5), np.minimum(hi, np.array([width, height], float) - 0.5)
    return bool(np.any(np.all(np.floor(hi - 0.5) >= np.ceil(lo - 0.5), axis=1)))


def project(X_WC: np.ndarray, p_WP: np.ndarray, width: int, height: int, fov_x_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """(P, 2) pixel coordinates (u right, v down; pixel-edge convention, px) and (P,) depth along +z_C, m, of
    points ``p_WP`` (P, 3) in W seen by a pinhole camera at ``X_WC`` (4x4) with square pixels, focal length
    f = (W / 2) / tan(fov_x / 2) px and the principal point at (W / 2 - 0.5, H / 2 - 0.5) px: the renderer's
    camera, whose optical axis passes through the centre of pixel (W / 2 - 1, H / 2 - 1), not the corner between
    the four middle pixels (measured on the label image: the first and last drawn column of 213 of 213 placed
    people; with the principal point at (W / 2, H / 2), about half)."""
    R_WC, p_WC = X_WC[:3, :3], X_WC[:3, 3]
    p_CP = (np.atleast_2d(np.asarray(p_WP, float)) - p_WC) @ R_WC
    f = 0.5 * width / np.tan(0.5 * fov_x_rad)
    z = p_CP[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.column_stack([0.5 * (width - 1) + f * p_CP[:, 0] / z, 0.5 * (height - 1) + f * p_CP[:, 1] / z])
    return uv, z


def human_view(X_WC: np.ndarray, width: int, height: int, fov_x_rad: float, near_m: float, far_m: float,
               p_WH: np.ndarray, heading_rad: float, shape: BodyShape, occluders: Occluders) -> HumanView:
    """The human standing at ``p_WH`` (2,) in W, m, facing ``heading_rad``, in the frame of the camera at ``X_WC``
    (see the module docstring).

    Args:
        X_WC: 4x4 camera pose in W. width, height: image size, px. fov_x_rad: horizontal field of view, rad.
        near_m, far_m: depth range of the camera, m.
        heading_rad: the way the human faces, rad from +x_W. shape: its solids (``human_body.body_shape``).
        occluders: the scene's obstacles.
    """
    points, owner = body_points(shape, p_WH, heading_rad, X_WC[:3, 3])
    uv, depth = project(X_WC, points, width, height, fov_x_rad)
    front = (depth >= near_m) & (depth <= far_m)
    clear = front.copy()
    if clear.any():
        clear[front] = ~occluders.hidden(X_WC[:3, 3], points[front])
    if not covers_pixel_centre(uv[clear], owner[clear], width, height):
        return HumanView(False, np.full(4, np.nan, dtype=np.float32))
    # unoccluded points beyond the image's border stand for the body up to that border
    u, v = np.clip(uv[clear, 0], 0.0, width), np.clip(uv[clear, 1], 0.0, height)
    return HumanView(True, np.array([u.min(), u.max(), v.min(), v.max()], dtype=np.float32))
