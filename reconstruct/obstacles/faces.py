"""A dense footprint moved in onto the side-face points seen round it, and the box chosen over the hull (W, m).

The hull of noisy face points lies on their outermost, 5-9 cm outside the faces with the fused depth's
spread: a box's sides move one by one (:func:`fit_box_sides`), a prism's edges or a disc's radius together
(:func:`fit_to_faces`, :func:`inset_convex`). Two faces of a box seen at its corner give the whole box
(:func:`box_on_faces`), kept over the hull when the faces lie on it and no ray saw its far corner empty
(:func:`choose_box`).
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
from scipy.spatial import QhullError

from reconstruct.config import ObstaclesConfig
from reconstruct.obstacles.footprints import DISC_SEGMENTS, Footprint
from reconstruct.obstacles.grid import Grid, convex_hull, signed_area


def fit_box_sides(fp: Footprint, face_xy: np.ndarray, band_m: float, min_points: int, percentile: float) -> Footprint:
    """A box footprint with each side moved in onto the face points seen along it (W, m).

    The hull of noisy face points lies at their outermost point: with the fused dense depth's spread (a few cm each
    way across a face) that is 5-9 cm outside the true face. A side with at least ``min_points`` points of
    ``face_xy`` (M, 2; the obstacle's side-face points, not its top) within ``band_m`` of it (inward at most a
    quarter of the box's depth across it) and along its middle half (not its ends, where the faces beside it end)
    goes to the ``percentile`` of their offsets from it, when that lies inside (a side is never moved out). Sides
    seen by fewer points (an inferred back) stay.
    Not a box: returned as it is.
    """
    from teacher_drake.world.scene_geometry import box_corners

    if fp.shape != "box" or len(face_xy) < min_points:
        return fp
    c, s = np.cos(fp.yaw), np.sin(fp.yaw)
    axes = np.array([[c, s], [-s, c]])  # rows: the box's local x and y in W (as in fit_footprint)
    local = (face_xy - np.asarray(fp.center)) @ axes.T
    half = np.asarray(fp.size, float) / 2
    bounds = np.array([-half, half])  # rows: min, max along local x, y
    for axis in (0, 1):
        across, along = local[:, axis], local[:, 1 - axis]
        on_middle = np.abs(along) < 0.5 * half[1 - axis]
        inward = min(band_m, 0.5 * half[axis])
        for row, sign in ((0, -1.0), (1, 1.0)):
            offset = sign * (across - sign * half[axis])  # > 0 outside the side
            near = on_middle & (offset > -inward) & (offset < band_m)
            if near.sum() >= min_points:
                bounds[row, axis] = sign * (half[axis] + min(0.0, float(np.percentile(offset[near], percentile))))
    size = (float(bounds[1, 0] - bounds[0, 0]), float(bounds[1, 1] - bounds[0, 1]))
    centre = np.asarray(fp.center) + bounds.mean(axis=0) @ axes
    centre = (float(centre[0]), float(centre[1]))
    return replace(fp, polygon=box_corners(centre, size, fp.yaw), center=centre, size=size)


BOX_TIE_M = 1e-3
"""Two outlines whose median distances to the face points differ by less than this are a tie (the box wins), m."""


def box_on_faces(face_xy: np.ndarray, xy: np.ndarray, step_deg: float = 1.0) -> Footprint | None:
    """The box whose outline the side-face points lie closest to (W, m).

    For each yaw (every ``step_deg`` over 90 deg) the box is the rectangle at that yaw spanning ``xy`` (M, 2: the
    obstacle's surface points, its top included; 2nd to 98th percentile each way, so a stray hit does not set a side);
    the yaw kept is the one whose outline the side-face points ``face_xy`` (F, 2) lie closest to in median. Two faces
    of a box seen at its corner (an L) then give the whole box, where their convex hull cuts the unseen corner off
    along the diagonal. None with fewer than 10 face points.
    """
    from teacher_drake.world.scene_geometry import box_corners

    if len(face_xy) < 10 or len(xy) < 3:
        return None
    best = None
    for yaw in np.radians(np.arange(0.0, 90.0, step_deg)):
        c, s = np.cos(yaw), np.sin(yaw)
        axes = np.array([[c, s], [-s, c]])  # rows: the box's local x and y in W (as in fit_footprint)
        local, faces = xy @ axes.T, face_xy @ axes.T
        lo, hi = np.percentile(local, 2, axis=0), np.percentile(local, 98, axis=0)
        to_side = np.minimum(faces - lo, hi - faces).min(axis=1)  # >= 0 inside: distance to the nearest side
        outside = np.linalg.norm(np.maximum(np.maximum(lo - faces, faces - hi), 0.0), axis=1)
        dist = float(np.median(np.where(to_side < 0, outside, to_side)))
        if best is None or dist < best[0]:
            best = (dist, yaw, lo, hi, axes)
    _, yaw, lo, hi, axes = best
    size = hi - lo
    if np.min(size) <= 0:
        return None
    centre = tuple((((lo + hi) / 2) @ axes).tolist())
    return Footprint("box", box_corners(centre, tuple(size.tolist()), float(yaw)), 0.0, center=centre, size=(float(size[0]), float(size[1])), yaw=float(yaw))


def outline_distance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance (M,) from each point (M, 2) to the nearest edge of the closed polygon (K, 2), m."""
    from teacher_drake.world.scene_geometry import point_segment_distance

    return point_segment_distance(points, polygon, np.roll(polygon, -1, axis=0)).min(axis=1)


def choose_box(prism: Footprint, box: Footprint, face_xy: np.ndarray, seen_free: np.ndarray, grid: Grid, conf: ObstaclesConfig) -> Footprint:
    """The box or the prism (hull) footprint of one obstacle, each moved in onto its faces (:func:`fit_to_faces`).

    The box when its outline lies at least as close to the side-face points ``face_xy`` (F, 2) as the prism's (median
    distance; within ``BOX_TIE_M``, a tie where the faces lie on both) and at most ``conf.dense_box_max_free_share``
    of its cells lie outside the prism where rays crossed below the obstacle's top (``seen_free``, per grid cell):
    where a box claims space seen empty, it is not the obstacle. A box seen at one corner (an L of two faces, its far
    corner unseen) passes; a disc or a polygon seen round passes neither test.
    """
    prism_fit, box_fit = fit_to_faces(prism, face_xy, conf), fit_to_faces(box, face_xy, conf)
    cells = grid.rasterize(box.polygon)
    refuted = float((cells & ~grid.rasterize(prism.polygon) & seen_free).sum() / max(1, cells.sum()))
    closer = np.median(outline_distance(face_xy, box_fit.polygon)) <= np.median(outline_distance(face_xy, prism_fit.polygon)) + BOX_TIE_M
    return box_fit if closer and refuted <= conf.dense_box_max_free_share else prism_fit


def _edge_half_planes(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (K, 2) and offsets (K,) of a convex CCW polygon's edges: inside is normals @ p <= offsets."""
    edges = np.roll(poly, -1, axis=0) - poly
    normals = np.column_stack([edges[:, 1], -edges[:, 0]]) / np.linalg.norm(edges, axis=1)[:, None]
    return normals, np.einsum("ij,ij->i", normals, poly)


def inset_convex(poly: np.ndarray, delta_m: float) -> np.ndarray | None:
    """The convex CCW polygon (K, 2) with every edge moved in by ``delta_m`` (m): the intersection of its edges'
    half-planes, each moved in; None when nothing is left."""
    normals, offsets = _edge_half_planes(poly)
    offsets = offsets - delta_m
    i, j = np.triu_indices(len(poly), 1)
    det = normals[i, 0] * normals[j, 1] - normals[i, 1] * normals[j, 0]
    ok = np.abs(det) > 1e-9
    i, j, det = i[ok], j[ok], det[ok]
    corners = np.column_stack([offsets[i] * normals[j, 1] - offsets[j] * normals[i, 1], normals[i, 0] * offsets[j] - normals[j, 0] * offsets[i]]) / det[:, None]
    corners = corners[np.all(corners @ normals.T <= offsets + 1e-9, axis=1)]
    try:
        inset = convex_hull(corners)
    except (QhullError, ValueError):  # fewer than 3 corners, or all on a line: nothing left
        return None
    return inset if signed_area(inset) > 1e-6 else None


def fit_to_faces(fp: Footprint, face_xy: np.ndarray, conf: ObstaclesConfig) -> Footprint:
    """A dense footprint moved in onto the face points seen round it (W, m); the hull of noisy face points lies on
    their outermost, 5-9 cm outside the faces with the fused depth's spread.

    A box's sides move one by one (:func:`fit_box_sides`). A prism's edges or a disc's radius move in together by the
    ``100 - conf.dense_side_percentile`` percentile of the face points' distances inside the outline (at most
    ``conf.dense_side_band_m`` and a quarter of its narrowest width). ``face_xy`` (M, 2): the side-face points, not
    the top; with fewer than ``conf.dense_side_min_points`` the footprint is returned as it is.
    """
    if fp.shape == "box":
        return fit_box_sides(fp, face_xy, conf.dense_side_band_m, conf.dense_side_min_points, conf.dense_side_percentile)
    if len(face_xy) < conf.dense_side_min_points:
        return fp
    poly = fp.polygon
    normals, offsets = _edge_half_planes(poly)
    inside = np.min(offsets[None, :] - face_xy @ normals.T, axis=1)
    width = min(cv2.minAreaRect(poly.astype(np.float32))[1])
    delta = float(np.clip(np.percentile(inside, 100.0 - conf.dense_side_percentile), 0.0, min(conf.dense_side_band_m, 0.25 * width)))
    if delta <= 0.0:
        return fp
    if fp.shape == "cylinder":
        from teacher_drake.world.scene_geometry import disc_polygon

        radius = fp.radius - delta
        return replace(fp, polygon=disc_polygon(fp.center, radius, DISC_SEGMENTS), radius=radius)
    inset = inset_convex(poly, delta)
    return fp if inset is None else replace(fp, polygon=inset)
