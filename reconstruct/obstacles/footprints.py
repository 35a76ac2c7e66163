"""Footprints: one convex obstacle outline in W (a box, a disc or a prism) and its height, fitted to points (m).

A blob of occupied cells is cut into nearly convex parts (:func:`split_convex`, :func:`convex_parts`);
each part's points, strays trimmed (:func:`trim_strays`), give a box, a disc or their convex hull
(:func:`fit_footprint`, :func:`fit_part`). A drum seen along an arc gives its disc from the arc
(:func:`arc_disc`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from reconstruct.config import ObstaclesConfig
from reconstruct.obstacles.grid import convex_hull, in_convex, signed_area


DISC_SEGMENTS = 24
"""Edges of the polygon inscribed in a disc footprint."""


@dataclass(frozen=True)
class Footprint:
    """One convex obstacle footprint in W (m) and its height (m)."""

    shape: str
    """'box', 'cylinder' or 'prism' (the teacher_drake.world.scene.Obstacle shapes)."""
    polygon: np.ndarray
    """(K, 2) convex CCW polygon (for a box its corners, for a disc an inscribed 24-gon)."""
    height: float
    center: tuple[float, float] = (0.0, 0.0)
    size: tuple[float, float] = (0.0, 0.0)
    yaw: float = 0.0
    radius: float = 0.0
    one_sided: bool = False
    """Seen from one side only: the part behind its visible faces is completed (complete_unseen), a guess."""


def _solidity(mask: np.ndarray) -> float:
    rows, cols = np.nonzero(mask)
    if len(rows) < 3:
        return 1.0
    pts = np.column_stack([cols, rows]).astype(float)
    corners = np.vstack([pts + d for d in ((0, 0), (1, 0), (0, 1), (1, 1))])
    try:
        hull_area = ConvexHull(corners).volume
    except QhullError:  # collinear cells: a thin line is convex
        return 1.0
    return float(mask.sum() / hull_area)


def split_convex(mask: np.ndarray, min_solidity: float = 0.8, depth: int = 3) -> list[np.ndarray]:
    """Cut a blob (boolean grid mask) into nearly convex parts by recursive straight cuts.

    A blob whose area over its convex hull area is below ``min_solidity`` is cut
    along a grid row or column where the summed solidity of the two halves is best.
    """
    if depth == 0 or _solidity(mask) >= min_solidity:
        return [mask]
    rows, cols = np.nonzero(mask)
    best, best_score = None, -1.0
    for axis, coords in ((0, rows), (1, cols)):
        lo, hi = coords.min(), coords.max()
        for cut in np.linspace(lo, hi, 12)[1:-1].astype(int):
            a, b = mask.copy(), mask.copy()
            if axis == 0:
                a[cut:] = False
                b[:cut] = False
            else:
                a[:, cut:] = False
                b[:, :cut] = False
            if a.sum() == 0 or b.sum() == 0:
                continue
            score = (_solidity(a) * a.sum() + _solidity(b) * b.sum()) / mask.sum()
            if score > best_score:
                best, best_score = (a, b), score
    if best is None:
        return [mask]
    return split_convex(best[0], min_solidity, depth - 1) + split_convex(best[1], min_solidity, depth - 1)


def convex_parts(mask: np.ndarray, cell_m: float, min_split_m: float) -> list[np.ndarray]:
    """A blob (grid mask of ``cell_m`` cells) cut into nearly convex parts (:func:`split_convex`) when the longer side
    of its minimum-area rectangle is ``min_split_m`` or more; a smaller blob is one part, however ragged its cells."""
    rows, cols = np.nonzero(mask)
    if len(rows) == 0 or (max(cv2.minAreaRect(np.column_stack([cols, rows]).astype(np.float32))[1]) + 1) * cell_m < min_split_m:
        return [mask]
    return split_convex(mask)


def fit_footprint(xy: np.ndarray, height: float) -> Footprint:
    """Box, disc or convex polygon through 2-D points (M, 2) of one convex part, m.

    A disc when the hull's vertices are all at nearly the same distance from its
    centroid, a box when the hull fills >= 90 % of its minimum-area rectangle,
    else the hull itself.
    """
    from teacher_drake.world.scene_geometry import box_corners, disc_polygon

    hull = convex_hull(xy)
    area = signed_area(hull)
    centroid = hull.mean(axis=0)
    radii = np.linalg.norm(hull - centroid, axis=1)
    (cx, cy), (w, h), angle = cv2.minAreaRect(xy.astype(np.float32))
    if len(hull) >= 8 and radii.std() / radii.mean() < 0.06 and area / (np.pi * radii.mean() ** 2) > 0.9:
        r = float(radii.mean())
        return Footprint("cylinder", disc_polygon(centroid, r, DISC_SEGMENTS), height, center=tuple(centroid.tolist()), radius=r)
    if w * h > 0 and area / (w * h) >= 0.9:
        yaw = float(np.radians(angle))
        return Footprint("box", box_corners((cx, cy), (w, h), yaw), height, center=(float(cx), float(cy)), size=(float(w), float(h)), yaw=yaw)
    return Footprint("prism", hull, height)


def fit_part(xy: np.ndarray, above: np.ndarray, one_sided: bool, default_height_m: float) -> list[Footprint]:
    """The footprint (a list of 0 or 1) through one convex part's 2-D points (M, 2), m; its height from the
    points ``above`` (Q, 3) inside its hull (98th percentile; ``default_height_m`` when none is)."""
    try:
        hull = convex_hull(xy)
    except (QhullError, ValueError):  # all points on a line (or too few): no area, not an obstacle
        return []
    mask = in_convex(hull, above[:, :2])
    height = float(np.percentile(above[mask, 2], 98)) if mask.any() else default_height_m
    return [replace(fit_footprint(xy, height), one_sided=one_sided)]


def trim_strays(xy: np.ndarray, k: int, ratio: float) -> np.ndarray:
    """Mask (M,) of the 2-D points (M, 2) of one footprint that are not strays.

    Surface points crowd along the sides and over the top in the top view; a
    stray triangulation next to an obstacle sits alone and would push the hull
    out. A point whose k-th nearest neighbour (within this footprint) is farther
    than ``ratio`` times the median such distance is dropped.
    """
    from scipy.spatial import cKDTree

    if len(xy) <= k + 2:
        return np.ones(len(xy), bool)
    distance = cKDTree(xy).query(xy, k=k + 1)[0][:, k]
    return distance <= ratio * np.median(distance)


def arc_disc(points: np.ndarray, conf: ObstaclesConfig) -> tuple[tuple[float, float], float, float] | None:
    """(centre, radius, arc seen in deg) when the side points (P, 3; m) of one obstacle lie on a vertical cylinder, else None.

    A drum seen from one side shows an arc; its disc follows from the arc (the shape, not a sweep, gives its back).
    An algebraic circle fit to the points below 90 % of the top (refit without the points far off it); accepted
    when 70 %+ of them lie within ``disc_max_rms_m`` (rms) of it, its radius is 4 cm-0.8 m (a flat face fits a huge circle) and the arc spans 60 deg+.
    """
    if len(points) < 20:
        return None
    top = np.percentile(points[:, 2], 97)
    xy = points[points[:, 2] < 0.9 * top, :2]
    if len(xy) < 20:
        return None
    # Refit twice without the points far off the circle (strays, the edges of neighbouring faces).
    keep = np.ones(len(xy), bool)
    for _ in range(3):
        A = np.column_stack([2 * xy[keep], np.ones(keep.sum())])
        sol = np.linalg.lstsq(A, (xy[keep] ** 2).sum(axis=1), rcond=None)[0]
        centre = sol[:2]
        r2 = sol[2] + centre @ centre
        if r2 <= 0:
            return None
        radius = float(np.sqrt(r2))
        residual = np.abs(np.linalg.norm(xy - centre, axis=1) - radius)
        keep = residual <= max(2.5 * np.median(residual), 0.01)
    if keep.mean() < 0.7:
        return None
    xy = xy[keep]
    rms = float(np.sqrt(np.mean(residual[keep] ** 2)))
    angles = np.sort(np.degrees(np.arctan2(*(xy - centre).T[::-1])))
    span = 360.0 - float(np.max(np.diff(np.append(angles, angles[0] + 360.0))))
    if rms > conf.disc_max_rms_m or not 0.04 <= radius <= 0.8 or span < 60.0:
        return None
    return (float(centre[0]), float(centre[1])), radius, span
