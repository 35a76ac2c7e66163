"""Stage 4: walls, obstacle footprints and the navigable region, from dense depth (default) or from the sparse points.

``source = 'dense'`` (:func:`build_geometry_dense`, issue 26): the dense stage's depth maps
(reconstruct.dense) are fused into an occupied / free / unknown voxel grid (reconstruct.fusion);
walls are vertical planes through the occupied surface, obstacles its other occupied voxels
(labelled in 3-D, fragments merged), each completed only where the unknown space is enclosed by
what was seen or, behind a single seen face, up to ``max_fill_m`` (marked ``back_inferred``); a
drum's disc follows from its seen arc (:func:`arc_disc`). Each obstacle records the share of its
perimeter that was seen, and the geometry the share of the navigable boundary that was seen,
for the observed-share quality gates.

``source = 'sparse'`` (:func:`build_geometry`, the path before issue 26), from the SfM points.
All in W: metres, z up, floor at z = 0. Walls are vertical planes (RANSAC)
with nearly all cameras on one side; their points (and those just in front of
them) are set aside. Every viewing ray (camera centre to an observed point)
carves free space: per grid cell, the lowest height a ray crossed it at
(:func:`lowest_ray_heights`). The other points between ``min_height_m`` and
``max_height_m`` fill an occupancy grid whose blobs become footprints. A blob
seen from all round keeps its outline (a non-convex one is cut into convex
parts); a blob seen from one side only is completed behind its visible faces
into the space no ray carved (:func:`complete_unseen`). Each footprint is an
oriented box, a disc or a convex polygon, extruded to the observed height. The
navigable region is the observed floor, the cells rays crossed just above the
floor and the walked path, closed, hole-filled and cut at the walls; free space
is that region minus the footprints. :func:`coverage` counts the obstacle
points no footprint explains, for the missed-obstacle quality gate.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from reconstruct.config import ObstaclesConfig
from reconstruct.errors import ReconstructionError

STAGE_VERSION = 9
"""Bumped when the stage's output changes for the same inputs: an older geometry.json is recomputed, not reused
(version 2: free-space carving, one-sided completion, the ``coverage`` record of the missed-obstacle gate;
version 3: footprints from the fused dense depth by default, ``observed`` shares, ``source``; version 4: copies of a
wall take no wall place; version 5: the voxel grid reaches as far as the dense depth; version 6: a dense footprint
rests only on surface points with column support, :func:`column_supported`; version 7: each dense obstacle records
its ``frames_in_view``; version 8: a dense footprint sits on its face points, :func:`fit_to_faces`, and a small obstacle is not
cut into parts, :func:`convex_parts`; version 9: a box seen at one corner is a box, not the hull of its two faces,
:func:`choose_box`)."""
DISC_SEGMENTS = 24
"""Edges of the polygon inscribed in a disc footprint."""
DENSE_GRID_REACH_M = 3.0
"""The fused voxel grid extends at most this far beyond the sparse floor points and the cameras (m): it bounds the
grid's memory whatever the depth maps' outliers."""
from reconstruct.geometry import ransac_plane

_log = logging.getLogger(__name__)
GEOMETRY_JSON = "geometry.json"
FREE_SPACE_PNG = "free_space.png"
WALL_THICKNESS_M = 0.1


@dataclass(frozen=True)
class Wall:
    """A vertical wall plane seen from the inside: segment p1 -> p2 on the floor, unit normal towards the room."""

    p1: tuple[float, float]
    p2: tuple[float, float]
    normal: tuple[float, float]
    height: float
    inliers: int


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


@dataclass(frozen=True)
class Grid:
    """An x-y occupancy grid: cell (row, col) covers x0 + col*cell .. , y0 + row*cell .., m."""

    x0: float
    y0: float
    cell: float
    shape: tuple[int, int]

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of points (M, 2), clipped to the grid."""
        col = np.clip(((xy[:, 0] - self.x0) / self.cell).astype(int), 0, self.shape[1] - 1)
        row = np.clip(((xy[:, 1] - self.y0) / self.cell).astype(int), 0, self.shape[0] - 1)
        return row, col

    def centers(self) -> np.ndarray:
        """(rows, cols, 2) cell-centre coordinates, m."""
        ys = self.y0 + (np.arange(self.shape[0]) + 0.5) * self.cell
        xs = self.x0 + (np.arange(self.shape[1]) + 0.5) * self.cell
        return np.stack(np.meshgrid(xs, ys), axis=-1)

    def rasterize(self, polygon: np.ndarray) -> np.ndarray:
        """Boolean mask of the cells whose centres are inside ``polygon`` (K, 2), m."""
        mask = np.zeros(self.shape, np.uint8)
        pts = (polygon - [self.x0, self.y0]) / self.cell - 0.5
        cv2.fillPoly(mask, [np.round(pts).astype(np.int32)], 1)
        return mask.astype(bool)

    def contour_polygon(self, mask: np.ndarray, tolerance_cells: float = 1.5) -> np.ndarray:
        """Simplified outer contour of the largest blob of ``mask`` as a CCW polygon (K, 2), m."""
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        contour = max(contours, key=cv2.contourArea)
        simple = cv2.approxPolyDP(contour, tolerance_cells, True).reshape(-1, 2).astype(float)
        poly = np.column_stack([self.x0 + (simple[:, 0] + 0.5) * self.cell, self.y0 + (simple[:, 1] + 0.5) * self.cell])
        return poly if signed_area(poly) > 0 else poly[::-1]


def signed_area(poly: np.ndarray) -> float:
    """Signed area of a polygon (K, 2), m^2: positive when counter-clockwise."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1))


def convex_hull(points: np.ndarray) -> np.ndarray:
    """CCW convex hull polygon (K, 2) of 2-D points (M >= 3, not collinear)."""
    return points[ConvexHull(points).vertices]


def reliable_points(points: np.ndarray, track_lengths: np.ndarray, errors: np.ndarray, conf: ObstaclesConfig) -> np.ndarray:
    """Mask of points with a long enough track, a small reprojection error and close neighbours.

    Stray points (short tracks, large errors, isolated) would otherwise show up as
    small phantom obstacles or bridge two real ones into one blob. "Isolated" is
    relative to the model's own density, so the rule holds for sparse and dense
    videos alike: the distance to the k-th nearest neighbour must stay below
    ``outlier_distance_ratio`` times its median over the points.

    Args:
        points: (P, 3) candidate points in W, m (those above the floor).
        track_lengths: (P,) frames observing each point. errors: (P,) reprojection errors, px.
    """
    from scipy.spatial import cKDTree

    ok = (track_lengths >= conf.min_track_length) & (errors <= conf.max_point_error_px)
    idx = np.flatnonzero(ok)
    k = conf.outlier_neighbours
    if len(idx) > k:
        pts = points[idx]
        distance = cKDTree(pts).query(pts, k=k + 1)[0][:, k]
        ok[idx[distance > conf.outlier_distance_ratio * np.median(distance)]] = False
    return ok


def find_walls(points: np.ndarray, centers: np.ndarray, conf: ObstaclesConfig, merge_within_m: float = 0.0) -> tuple[list[Wall], np.ndarray]:
    """Vertical planes with >= 95 % of the cameras on one side, long and well supported.

    Args:
        points: (P, 3) points above the floor, W, m. centers: (N, 3) camera centres, W, m.
        merge_within_m: a plane parallel (within 10 deg) to a wall found before, with its middle within this distance
            (m) of that wall's plane, is the same wall's surface, thicker than the inlier distance (the depth noise of
            fused dense depth): its points go to that wall and it takes none of the ``conf.max_walls`` places, which
            would otherwise go to the copies of the best-seen walls before a wall seen at grazing angles is tried.
            0: every accepted plane is a wall (the sparse points).
    Returns:
        the walls and a boolean mask of the points on or behind a wall.
    """
    rng = np.random.default_rng(conf.seed)
    on_wall = np.zeros(len(points), bool)
    searchable = np.ones(len(points), bool)
    walls: list[Wall] = []
    for _ in range(3 * conf.max_walls):
        if len(walls) == conf.max_walls or searchable.sum() < conf.wall_min_points:
            break
        idx = np.flatnonzero(searchable)
        normal, offset, inl = ransac_plane(points[idx], conf.wall_inlier_m, 1000, rng, axis=np.array([0.0, 0.0, 1.0]), max_angle_deg=3.0, perpendicular=True)
        inliers = idx[inl]
        side = centers @ normal + offset
        if np.mean(side > 0) < 0.5:
            normal, offset, side = -normal, -offset, -side
        direction = np.array([-normal[1], normal[0], 0.0])
        along = points[inliers] @ direction
        lo, hi = np.percentile(along, [1, 99]) if len(inliers) else (0.0, 0.0)
        searchable[inliers] = False
        if len(inliers) < conf.wall_min_points or np.mean(side > 0) < 0.95 or hi - lo < conf.wall_min_length_m:
            continue
        foot = -offset * normal
        p1, p2 = foot + lo * direction, foot + hi * direction
        mid = 0.5 * (p1[:2] + p2[:2])
        same = [w for w in walls if abs(np.dot(w.normal, normal[:2])) > np.cos(np.radians(10)) and abs(np.dot(mid - np.asarray(w.p1), w.normal)) < merge_within_m]
        if same:
            on_wall[inliers] = True
            continue
        walls.append(Wall(tuple(p1[:2].tolist()), tuple(p2[:2].tolist()), tuple((normal[:2] / np.linalg.norm(normal[:2])).tolist()), float(np.percentile(points[inliers, 2], 99)), len(inliers)))
        behind = (points @ normal + offset < conf.wall_inlier_m) & _within(points, direction, lo - 0.2, hi + 0.2)
        on_wall |= behind
        searchable &= ~behind
    return walls, on_wall


def near_walls(points: np.ndarray, walls: list[Wall], clearance_m: float) -> np.ndarray:
    """Mask of the points (P, 3 or 2; W, m) within ``clearance_m`` in front of a wall (or behind it), along its extent."""
    near = np.zeros(len(points), bool)
    for wall in walls:
        p1, p2, n = np.asarray(wall.p1), np.asarray(wall.p2), np.asarray(wall.normal)
        d = (p2 - p1) / max(np.linalg.norm(p2 - p1), 1e-9)
        rel = points[:, :2] - p1
        along = rel @ d
        near |= (rel @ n < clearance_m) & (along > -clearance_m) & (along < np.linalg.norm(p2 - p1) + clearance_m)
    return near


def join_walls(walls: list[Wall], max_gap_m: float = 0.6) -> list[Wall]:
    """Walls with each end moved to the corner where it meets a non-parallel wall, when that corner is within ``max_gap_m``.

    The RANSAC extents stop short of corners (few points there); joined walls close the room.
    """
    ends = [[np.asarray(w.p1, float), np.asarray(w.p2, float)] for w in walls]
    for i, a in enumerate(walls):
        for j, b in enumerate(walls):
            na, nb = np.asarray(a.normal), np.asarray(b.normal)
            if j <= i or abs(na @ nb) > 0.9:
                continue
            # Lines n . p = n . p1 of both walls meet at the corner.
            corner = np.linalg.solve(np.vstack([na, nb]), [na @ np.asarray(a.p1), nb @ np.asarray(b.p1)])
            for k in (i, j):
                gaps = [np.linalg.norm(e - corner) for e in ends[k]]
                nearest = int(np.argmin(gaps))
                if gaps[nearest] <= max_gap_m:
                    ends[k][nearest] = corner
    return [Wall(tuple(e[0].tolist()), tuple(e[1].tolist()), w.normal, w.height, w.inliers) for w, e in zip(walls, ends)]


def _within(points: np.ndarray, direction: np.ndarray, lo: float, hi: float) -> np.ndarray:
    along = points @ direction
    return (along >= lo) & (along <= hi)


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


def lowest_ray_heights(grid: Grid, centers: np.ndarray, points: np.ndarray, observations, stop_m: float, floor_height_m: float, max_height_m: float = 3.0) -> np.ndarray:
    """Per grid cell, the lowest height at which a viewing ray crossed it, m (inf where none did).

    A camera that observes a point sees through the space between them, so a
    cell that a ray crossed at height z holds no obstacle taller than z
    (footprints are extruded from the floor). For a point at or above
    ``floor_height_m`` the last ``stop_m`` of its ray (3-D, m) is left out, so
    that its depth noise does not carve the surface it lies on.

    Args:
        centers: (N, 3) camera centres in W, m. points: (P, 3) points in W, m.
        observations: per camera, (pixels, rows): ``rows`` indexes ``points`` (reconstruct.model.SparseModel.observations).
    """
    cams = np.concatenate([np.full(len(rows), i) for i, (_, rows) in enumerate(observations)] + [np.zeros(0, int)])
    rows = np.concatenate([np.asarray(rows, int) for _, rows in observations] + [np.zeros(0, int)])
    start, delta = centers[cams], points[rows] - centers[cams]
    length = np.linalg.norm(delta, axis=1)
    step = 0.7 * grid.cell
    # Samples every 0.7 cell along the horizontal part of each ray, up to stop_m short of a point above the
    # floor (a floor point's ray goes all the way: the floor next to an obstacle is free up to its base).
    stop = np.where(points[rows, 2] >= floor_height_m, stop_m, 0.0)
    horizontal = np.maximum(np.linalg.norm(delta[:, :2], axis=1), 1e-9)
    n = np.maximum(np.floor((length - stop) * horizontal / np.maximum(length, 1e-9) / step), 0).astype(int)
    per_step = (delta * (step / horizontal)[:, None]).astype(np.float32)
    start = start.astype(np.float32)
    lowest = np.full(grid.shape, np.inf)
    edges = np.concatenate([[0], np.cumsum(n)])
    # In chunks of rays, to bound the memory of the samples.
    bounds = np.unique(np.append(np.minimum(np.searchsorted(edges, np.arange(0, edges[-1], 2_000_000)), len(n)), len(n)))
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b <= a:
            continue
        ray = np.repeat(np.arange(a, b), n[a:b])
        k = np.arange(len(ray)) - np.repeat(edges[a:b] - edges[a], n[a:b])
        p = start[ray] + (k + 0.5).astype(np.float32)[:, None] * per_step[ray]
        keep = (p[:, 2] < max_height_m) & _on_grid(grid, p[:, :2])
        r, c = grid.cells(p[keep, :2])
        np.minimum.at(lowest.reshape(-1), r * grid.shape[1] + c, p[keep, 2])
    return lowest


def _on_grid(grid: Grid, xy: np.ndarray) -> np.ndarray:
    col = (xy[:, 0] - grid.x0) / grid.cell
    row = (xy[:, 1] - grid.y0) / grid.cell
    return (col >= 0) & (col < grid.shape[1]) & (row >= 0) & (row < grid.shape[0])


def viewing_directions(centers: np.ndarray, points: np.ndarray, observations) -> np.ndarray:
    """(P, 2) mean horizontal direction from the observing cameras to each point (unit; zero when unobserved)."""
    total = np.zeros((len(points), 2))
    for i, (_, rows) in enumerate(observations):
        d = points[rows, :2] - centers[i, :2]
        np.add.at(total, rows, d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9))
    norm = np.linalg.norm(total, axis=1, keepdims=True)
    return np.where(norm > 1e-9, total / np.maximum(norm, 1e-9), 0.0)


def complete_unseen(xy: np.ndarray, view: np.ndarray, carve_below_m: float, lowest: np.ndarray, grid: Grid, room: np.ndarray) -> np.ndarray:
    """The points (M, 2) of one obstacle blob plus the unseen space behind them that no ray carved, m.

    A camera sees the faces turned towards it; the obstacle goes on behind them
    for an unknown depth. Each point is swept away from its cameras (along its
    mean viewing direction ``view`` (M, 2), unit) until a viewing ray crossed
    the cell lower than ``carve_below_m`` (free space there, below the
    obstacle's top; a height a little under the top, m), and at most as far as the blob is wide (its largest
    extent): an obstacle seen from all round stops at its far faces, where
    the cameras on the other side saw free space; one seen from one side is
    completed to about as deep as wide unless the cameras saw free space
    sooner. The sweep also stops where it leaves ``room`` (a grid mask: past
    the twin's boundary a footprint bounds no free space; this keeps a wall too
    sparse to be found as a wall from growing a footprint outside the room).
    Returns the points and the swept samples.
    """
    reach = _extent(xy)
    step = 0.5 * grid.cell
    if reach < step:
        return xy
    offsets = np.arange(1, int(reach / step) + 1) * step
    samples = xy[:, None, :] + offsets[None, :, None] * view[:, None, :]
    flat = samples.reshape(-1, 2)
    r, c = grid.cells(flat)
    # The cells holding the blob's own points (and their neighbours) are obstacle whatever the rays say: rays to
    # the floor at the foot of a face end in the face's cell.
    own = np.zeros(grid.shape, np.uint8)
    own[grid.cells(xy)] = 1
    own = cv2.dilate(own, np.ones((3, 3), np.uint8)).astype(bool)
    carved = (~_on_grid(grid, flat) | ~room[r, c] | ((lowest[r, c] < carve_below_m) & ~own[r, c])).reshape(samples.shape[:2])
    # Swept up to (not including) the first carved sample; unobserved points (view 0) stay put.
    reached = np.where(carved.any(axis=1), carved.argmax(axis=1), len(offsets))
    reached[np.linalg.norm(view, axis=1) < 0.5] = 0
    swept = samples[np.arange(len(offsets))[None, :] < reached[:, None]]
    return np.vstack([xy, swept])


def largest_view_gap_deg(view: np.ndarray) -> float:
    """Largest gap between the viewing directions (M, 2; unit, zero when unobserved) of one blob's points, deg.

    360 when no point was observed; above 180 the cameras saw the blob from less than a half turn of directions.
    """
    seen = view[np.linalg.norm(view, axis=1) > 0.5]
    if len(seen) == 0:
        return 360.0
    angles = np.sort(np.degrees(np.arctan2(seen[:, 1], seen[:, 0])))
    return float(np.max(np.diff(np.append(angles, angles[0] + 360.0))))


def _extent(xy: np.ndarray) -> float:
    """Largest distance between two of the points (M, 2), m."""
    try:
        ends = xy[ConvexHull(xy).vertices]
    except (QhullError, ValueError):  # collinear or fewer than 3 points: every point is a candidate end
        ends = xy
    return float(np.max(np.linalg.norm(ends[:, None] - ends[None], axis=2))) if len(ends) > 1 else 0.0


def find_obstacles(points: np.ndarray, view: np.ndarray, lowest: np.ndarray, room: np.ndarray, grid: Grid, conf: ObstaclesConfig) -> list[Footprint]:
    """Footprints from the non-wall points (P, 3) in W, m (heights from points up to 3 m inside each part).

    Blobs of occupied cells (gaps closed, interiors filled) with at least
    ``min_cluster_points`` points. A blob seen from all round keeps its outline:
    opened to cut one-cell spurs of stray points, cut into convex parts, each
    fitted to its points. A blob seen from one side (its points' viewing
    directions leave a gap over ``max_view_gap_deg``) is a thin line of surface
    points, which an opening would erase: it is completed behind its faces
    (complete_unseen) and fitted whole.

    Args:
        view: (P, 2) each point's mean viewing direction (unit, see viewing_directions).
        lowest: the lowest viewing-ray height per cell (lowest_ray_heights), m.
        room: grid mask a one-sided footprint is completed within (complete_unseen).
    """
    band = (points[:, 2] >= conf.min_height_m) & (points[:, 2] <= conf.max_height_m)
    band_points, band_view = points[band], view[band]
    rows, cols = grid.cells(band_points[:, :2])
    counts = np.zeros(grid.shape, np.int32)
    np.add.at(counts, (rows, cols), 1)
    occupied = _fill_holes(cv2.morphologyEx((counts >= conf.min_points_per_cell).astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)))
    solid = cv2.morphologyEx(occupied, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    n, labels = cv2.connectedComponents(occupied, connectivity=8)
    label_of = labels[rows, cols]
    above = points[(points[:, 2] >= conf.min_height_m) & (points[:, 2] <= 3.0)]
    min_cells = conf.min_area_m2 / grid.cell**2
    footprints = []
    for k in range(1, n):
        mine = label_of == k
        if mine.sum() < conf.min_cluster_points:
            continue
        if largest_view_gap_deg(band_view[mine]) <= conf.max_view_gap_deg:
            for part in split_convex(solid & (labels == k)):
                in_part = part[rows, cols]
                if in_part.sum() >= 3 and part.sum() >= min_cells:
                    xy = band_points[in_part, :2]
                    footprints += _fit_part(xy[trim_strays(xy, conf.outlier_neighbours, conf.outlier_distance_ratio)], above, False, conf.max_height_m)
            continue
        xy, view_k, z = band_points[mine, :2], band_view[mine], band_points[mine, 2]
        kept = trim_strays(xy, conf.outlier_neighbours, conf.outlier_distance_ratio)
        xy, view_k, z = xy[kept], view_k[kept], z[kept]
        # Side faces are swept back; points near the top stay (the obstacle is below them, not behind).
        carve_below = float(np.quantile(band_points[mine, 2], conf.carve_height_quantile))
        side = z < carve_below
        xy = np.vstack([complete_unseen(xy[side], view_k[side], carve_below, lowest, grid, room), xy[~side]])
        blob = np.zeros(grid.shape, bool)
        blob[grid.cells(xy)] = True
        if blob.sum() >= min_cells:
            footprints += _fit_part(xy, above, True, conf.max_height_m)
    return footprints


def _fit_part(xy: np.ndarray, above: np.ndarray, one_sided: bool, default_height_m: float) -> list[Footprint]:
    """The footprint (a list of 0 or 1) through one convex part's 2-D points (M, 2), m; its height from the
    points ``above`` (Q, 3) inside its hull (98th percentile; ``default_height_m`` when none is)."""
    try:
        hull = convex_hull(xy)
    except (QhullError, ValueError):  # all points on a line (or too few): no area, not an obstacle
        return []
    mask = _in_convex(hull, above[:, :2])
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


def _in_convex(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    edges = np.roll(poly, -1, axis=0) - poly
    rel = pts[:, None, :] - poly[None, :, :]
    cross = edges[None, :, 0] * rel[:, :, 1] - edges[None, :, 1] * rel[:, :, 0]
    return np.all(cross >= -1e-9, axis=1)


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    padded = np.pad(mask, 1).astype(np.uint8)
    flood = padded.copy()
    cv2.floodFill(flood, None, (0, 0), 1)
    holes = flood == 0
    return (padded.astype(bool) | holes)[1:-1, 1:-1].astype(np.uint8)


def wall_loop(walls: list[Wall], tol_m: float = 0.01) -> np.ndarray | None:
    """The CCW polygon (K, 2) of walls whose ends meet end to end in one closed loop, else None."""
    if len(walls) < 3:
        return None
    ends = [(np.asarray(w.p1), np.asarray(w.p2)) for w in walls]
    order, point = [0], ends[0][1]
    polygon = [ends[0][0], ends[0][1]]
    while len(order) < len(walls):
        nxt = [(k, j) for k in range(len(walls)) if k not in order for j in (0, 1) if np.linalg.norm(ends[k][j] - point) < tol_m]
        if not nxt:
            return None
        k, j = nxt[0]
        order.append(k)
        point = ends[k][1 - j]
        polygon.append(point)
    if np.linalg.norm(point - polygon[0]) >= tol_m:
        return None
    poly = np.array(polygon[:-1])
    return poly if signed_area(poly) > 0 else poly[::-1]


def navigable_region(floor_xy: np.ndarray, camera_xy: np.ndarray, walls: list[Wall], grid: Grid, seen_free: np.ndarray) -> np.ndarray:
    """Mask of the navigable region: observed floor, camera path and ``seen_free`` cells, closed (0.3 m), hole-filled, cut at the walls.

    When the walls close into a loop, everything inside the loop is navigable
    too (floor near walls and in corners is often unseen, not absent).
    ``seen_free``: cells a viewing ray crossed just above the floor (sparse floor points leave gaps there).
    """
    mask = np.zeros(grid.shape, np.uint8)
    mask[grid.cells(floor_xy)] = 1
    # The phone was walked along its path: a 0.3 m wide band of it is free, and it joins what the cameras saw.
    path = np.round((camera_xy - [grid.x0, grid.y0]) / grid.cell - 0.5).astype(np.int32)
    cv2.polylines(mask, [path], False, 1, thickness=max(1, int(round(0.3 / grid.cell))))
    mask |= seen_free.astype(np.uint8)
    loop = wall_loop(walls)
    if loop is not None:
        mask |= grid.rasterize(loop).astype(np.uint8)
    k = max(3, int(round(0.3 / grid.cell)) | 1)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    mask = _fill_holes(mask).astype(bool)
    centers = grid.centers()
    for wall in walls:
        n = np.asarray(wall.normal)
        p1, p2 = np.asarray(wall.p1), np.asarray(wall.p2)
        d = (p2 - p1) / np.linalg.norm(p2 - p1)
        along = (centers - p1) @ d
        behind = ((centers - p1) @ n < 0) & (along > -0.3) & (along < np.linalg.norm(p2 - p1) + 0.3)
        mask &= ~behind
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=4)
    if n_lab > 1:
        mask = labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return mask


MIN_FLOOR_POINTS = 10
"""Fewest sparse points on the fitted floor that the navigable region is bounded from."""


def floor_points(points: np.ndarray, conf: ObstaclesConfig) -> np.ndarray:
    """(P,) mask of the points (P, 3) m in W within ``conf.min_height_m`` of the floor z = 0.

    Raises ReconstructionError when fewer than MIN_FLOOR_POINTS lie there: the model or its floor is wrong, and the
    region the twin may drive in cannot be bounded.
    """
    floor = np.abs(points[:, 2]) < conf.min_height_m
    if floor.sum() < MIN_FLOOR_POINTS:
        raise ReconstructionError(f"obstacles: {int(floor.sum())} sparse points lie on the fitted floor (fewer than {MIN_FLOOR_POINTS}); "
                                  "the model or its floor is wrong (film slowly with the floor in view)")
    return floor


def build_geometry(conf: ObstaclesConfig, world_model) -> tuple[dict, np.ndarray]:
    """Walls, footprints, navigable region and free space of a model already in W.

    Args:
        world_model: anything with ``points`` (P, 3) m, ``centers`` (N, 3) m (both in W),
            ``track_lengths`` (P,) and ``errors`` (P,) px, e.g. a reconstruct.model.SparseModel.
    Returns:
        the geometry.json content (walls, obstacles with shape, footprint, height and
        box/disc parameters, boundary polygon, grid, free area m^2) and the free-space
        mask on that grid (row 0 = lowest y).
    """
    points, centers = world_model.points, world_model.centers
    floor = floor_points(points, conf)
    lo = np.minimum(np.percentile(points[floor, :2], 0.5, axis=0), centers[:, :2].min(axis=0)) - 0.5
    hi = np.maximum(np.percentile(points[floor, :2], 99.5, axis=0), centers[:, :2].max(axis=0)) + 0.5
    shape = tuple(np.ceil((hi - lo) / conf.cell_m).astype(int)[::-1].tolist())
    grid = Grid(float(lo[0]), float(lo[1]), conf.cell_m, shape)
    above = np.flatnonzero(points[:, 2] >= conf.min_height_m)
    above = above[reliable_points(points[above], world_model.track_lengths[above], world_model.errors[above], conf)]
    walls, on_wall = find_walls(points[above], centers, conf)
    walls = join_walls(walls)
    candidates = above[~on_wall & ~near_walls(points[above], walls, conf.wall_clearance_m)]
    lowest = lowest_ray_heights(grid, centers, points, world_model.observations, conf.ray_stop_m, conf.min_height_m)
    region = navigable_region(points[floor, :2], centers[:, :2], walls, grid, seen_free=lowest < conf.min_height_m)
    # An obstacle's visible face borders the unseen space behind it, at the edge of the region: points up to
    # 0.3 m (the region's closing scale) outside it are kept too.
    k = 2 * int(round(0.3 / grid.cell)) + 1
    near_region = cv2.dilate(region.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)
    inside_region = near_region[grid.cells(points[candidates, :2])]
    view = viewing_directions(centers, points, world_model.observations)
    footprints = find_obstacles(points[candidates[inside_region]], view[candidates[inside_region]], lowest, near_region, grid, conf)
    boundary = grid.contour_polygon(region)
    free = region.copy()
    for fp in footprints:
        free &= ~grid.rasterize(fp.polygon)
    obstacle_points = points[candidates[inside_region]]
    obstacle_points = obstacle_points[(obstacle_points[:, 2] >= conf.min_height_m) & (obstacle_points[:, 2] <= conf.max_height_m)]
    data = {
        "walls": [w.__dict__ for w in walls],
        "obstacles": [
            {"shape": f.shape, "footprint": f.polygon.tolist(), "height": f.height, "center": list(f.center), "size": list(f.size), "yaw": f.yaw, "radius": f.radius,
             "one_sided": f.one_sided}
            for f in footprints
        ],
        "boundary": boundary.tolist(),
        "grid": {"x0": grid.x0, "y0": grid.y0, "cell_m": grid.cell, "shape": list(grid.shape)},
        "free_area_m2": float(free.sum() * grid.cell**2),
        "coverage": coverage(obstacle_points, footprints, grid, conf),
    }
    return data, free


def coverage(obstacle_points: np.ndarray, footprints: list[Footprint], grid: Grid, conf: ObstaclesConfig) -> dict:
    """What the footprints rest on, for the quality gate on missed obstacles (reconstruct.quality), no truth needed.

    ``unexplained_points`` of ``obstacle_points``: the points 10 cm - 2 m above the floor (not walls) farther
    than ``explained_within_m`` from every footprint, evidence of an obstacle the stage dropped (too few
    points, a thin line); ``one_sided_footprints``: footprints completed behind faces seen from one side only.

    Args:
        obstacle_points: (P, 3) candidate obstacle points in W, m.
    """
    near = np.zeros(grid.shape, np.uint8)
    for fp in footprints:
        near |= grid.rasterize(fp.polygon).astype(np.uint8)
    k = 2 * int(round(conf.explained_within_m / grid.cell)) + 1
    near = cv2.dilate(near, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)
    explained = near[grid.cells(obstacle_points[:, :2])] if len(obstacle_points) else np.zeros(0, bool)
    return {
        "obstacle_points": int(len(obstacle_points)),
        "unexplained_points": int((~explained).sum()),
        "one_sided_footprints": int(sum(fp.one_sided for fp in footprints)),
    }


def main(conf: ObstaclesConfig, sfm_dir: Path, align_json: Path, out_dir: Path, dense_json: Path | None = None, fusion_conf=None) -> Path:
    """Stage: geometry of the SfM model moved into W; returns ``out_dir/geometry.json`` (skips if it and free_space.png
    exist and were made by this stage version and config, and from the same dense depth).

    ``conf.source`` 'dense' needs the dense stage's ``dense_json`` (reconstruct.dense) and a FusionConfig.
    """
    from dataclasses import asdict

    from reconstruct.align import load_world_model

    out_dir = Path(out_dir)
    out_file = out_dir / GEOMETRY_JSON
    made_by = {"stage_version": STAGE_VERSION, "config": json.loads(json.dumps(asdict(conf)))}
    if conf.source == "dense":
        if dense_json is None or fusion_conf is None:
            raise ValueError("obstacles: source 'dense' needs the dense stage's output and a FusionConfig")
        made_by["fusion"] = asdict(fusion_conf)
        made_by["dense"] = json.loads(Path(dense_json).read_text())["made_by"]
    elif conf.source != "sparse":
        raise ValueError(f"obstacles.source {conf.source!r}: use 'dense' or 'sparse'")
    if out_file.is_file() and (out_dir / FREE_SPACE_PNG).is_file():
        if json.loads(out_file.read_text()).get("made_by") == made_by:
            _log.info("obstacles: %s exists, skipping", out_file)
            return out_file
        _log.info("obstacles: %s was made by another version or config of this stage; recomputing", out_file)
    world_model = load_world_model(sfm_dir, align_json)
    if conf.source == "dense":
        from reconstruct import dense

        data, free = build_geometry_dense(conf, fusion_conf, world_model, dense.load(Path(dense_json).parent / dense.DEPTH_NPZ))
    else:
        data, free = build_geometry(conf, world_model)
    data["made_by"] = made_by
    out_dir.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_dir / FREE_SPACE_PNG), free.astype(np.uint8) * 255)
    out_file.write_text(json.dumps(data, indent=1))
    _log.info("obstacles: %d walls, %d footprints, free space %.1f m^2", len(data["walls"]), len(data["obstacles"]), data["free_area_m2"])
    return out_file


# -- Footprints from the fused voxel grid (source 'dense', issue 26) ---------------------------------------------


def _column_any(mask3: np.ndarray) -> np.ndarray:
    """(rows = y, cols = x) grid mask of the voxel columns (mask3 indexed [x, y, z]) holding any True voxel."""
    return mask3.any(axis=2).T


def _seen_free_below(free3: np.ndarray, zc: np.ndarray, height: float, min_height_m: float, voxel: float) -> np.ndarray:
    """Grid mask of the columns a ray crossed in a voxel layer from ``min_height_m`` up to a voxel or more below
    ``height`` (m): an obstacle extruded from the floor to that top is not there (above the top, rays to what lies
    behind pass; a voxel of margin for rays grazing the top on their way to it)."""
    return _column_any(free3[:, :, (zc >= min_height_m) & (zc + 1.5 * voxel <= height)])


def sweep_behind(xy: np.ndarray, view: np.ndarray, seen_free: np.ndarray, blocked: np.ndarray, grid: Grid, max_fill_m: float) -> np.ndarray:
    """Grid mask of the cells swept from surface points (M, 2; m) away from their cameras (``view`` (M, 2), unit),
    each up to ``max_fill_m`` and stopping before the first ``seen_free`` or ``blocked`` cell (grid masks).

    The space behind an observed face is unknown, not free: an obstacle goes on there for a depth nobody saw.
    Cameras elsewhere that saw free space there bound it; where none did, ``max_fill_m`` does.
    """
    out = np.zeros(grid.shape, bool)
    seen = np.linalg.norm(view, axis=1) > 0.5
    xy, view = xy[seen], view[seen]
    if len(xy) == 0:
        return out
    step = 0.5 * grid.cell
    offsets = np.arange(1, int(max_fill_m / step) + 1) * step
    samples = xy[:, None, :] + offsets[None, :, None] * view[:, None, :]
    flat = samples.reshape(-1, 2)
    r, c = grid.cells(flat)
    stop = (~_on_grid(grid, flat) | seen_free[r, c] | blocked[r, c]).reshape(samples.shape[:2])
    reached = np.where(stop.any(axis=1), stop.argmax(axis=1), len(offsets))
    swept = samples[np.arange(len(offsets))[None, :] < reached[:, None]]
    if len(swept):
        out[grid.cells(swept)] = True
    return out


def column_supported(ijk: np.ndarray, z: np.ndarray, min_column_voxels: int, voxel_m: float) -> np.ndarray:
    """Mask (M,) of one obstacle's surface points that its footprint may rest on: those whose voxel column holds at
    least ``min_column_voxels`` of its points, and those in its top two voxel layers.

    A side face seen by the cameras stacks occupied voxels in every column it crosses; a top seen from above is one
    voxel thick but lies within ``2 * voxel_m`` of the top (the 97th percentile of ``z``). A stray hit at the foot of
    a face (depth bled from the floor onto the face's edge) sits alone in a column beyond the face and would pull the
    convex hull out; it is dropped. When fewer than 3 points would be left, all are kept (no footprint rests on less).

    Args:
        ijk: (M, 3) voxel indices (x, y, z) of the obstacle's occupied voxels, one surface point each.
        z: (M,) the points' heights, m. voxel_m: voxel edge, m.
    """
    _, column, count = np.unique(ijk[:, :2], axis=0, return_inverse=True, return_counts=True)
    keep = (count[column.reshape(-1)] >= min_column_voxels) | (z >= np.percentile(z, 97) - 2 * voxel_m)
    return keep if keep.sum() >= 3 else np.ones(len(z), bool)


def frames_in_view(cam_from_world: np.ndarray, K: np.ndarray, image_size: tuple[int, int], footprint: np.ndarray, height: float,
                   max_distance_m: float) -> int:
    """Frames that have an obstacle's footprint centre, at half its height, inside the image and within
    ``max_distance_m`` of the camera (no occlusion test).

    The reconstruction's own count of the views an obstacle was measured from (its registered frames), and the
    benchmark's count on the true obstacle and cameras, by which it grades an obstacle (10 or more within 6 m): the
    quality gate holds the twin to the same rule.

    Args:
        cam_from_world: (N, 3, 4) [R | t] into W, m. K: (3, 3) pinhole intrinsics, OpenCV pixels (top-left centre 0, 0).
        image_size: (width, height), px. footprint: (P, 2) polygon in W, m. height: the obstacle's height, m.
        max_distance_m: farthest view counted, m.
    """
    centre = np.append(np.mean(footprint, axis=0), 0.5 * height)
    R, t = cam_from_world[:, :, :3], cam_from_world[:, :, 3]
    p_C = np.einsum("nij,j->ni", R, centre) + t
    w, h = image_size
    z = p_C[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (K[:2, :2] @ (p_C[:, :2] / z[:, None]).T).T + K[:2, 2]
    inside = (z > 0.3) & (np.linalg.norm(p_C, axis=1) < max_distance_m) & (uv[:, 0] >= -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] < h - 0.5)
    return int(inside.sum())


def perimeter_share(polygon: np.ndarray, surface_xy: np.ndarray, walls: list[Wall], within_m: float, wall_gap_m: float = 0.35) -> tuple[float, float]:
    """Share of a footprint's perimeter (K, 2; m) within ``within_m`` of an observed surface point (M, 2) of the obstacle,
    and the perimeter counted, m. Perimeter closer than ``wall_gap_m`` to a wall is left out (no one walks behind it)."""
    from scipy.spatial import cKDTree

    edges = np.roll(polygon, -1, axis=0) - polygon
    samples = np.vstack([p + np.linspace(0, 1, max(2, int(np.linalg.norm(e) / 0.02)), endpoint=False)[:, None] * e for p, e in zip(polygon, edges)])
    counted = ~near_walls(samples, walls, wall_gap_m) if walls else np.ones(len(samples), bool)
    if not counted.any():
        return 1.0, 0.0
    spacing = float(np.sum(np.linalg.norm(edges, axis=1))) / len(samples)
    if len(surface_xy) == 0:
        return 0.0, float(counted.sum() * spacing)
    distance = cKDTree(surface_xy).query(samples[counted])[0]
    return float(np.mean(distance <= within_m)), float(counted.sum() * spacing)


def _top_seen(columns: np.ndarray, height: float, free3: np.ndarray, zc: np.ndarray, voxel: float) -> bool:
    """Whether an obstacle's top was seen: over its columns (grid mask), most voxels one to three layers above its
    height are free (rays passed over the top to what lies behind). A top above every view leaves them unknown, and
    the height is then only the highest part seen (a lower bound)."""
    layers = (zc > height + 0.5 * voxel) & (zc < height + 3.5 * voxel)
    if not layers.any() or not columns.any():
        return False
    above = free3[:, :, layers].transpose(1, 0, 2)[columns]
    return bool(above.mean() > 0.5)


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


def opaque_walls(walls: list[Wall], points: np.ndarray, behind_m: float = 0.3, max_behind: float = 0.1) -> list[Wall]:
    """The walls with (almost) nothing seen behind them: at most ``max_behind`` times their inliers of the surface
    points (P, 3; m) lie more than ``behind_m`` behind the plane, along its extent. Dense surfaces give the faces
    of obstacles lined up in a row enough inliers for a plane; the real wall behind them shows it is no wall."""
    kept = []
    for w in walls:
        p1, p2, n = np.asarray(w.p1), np.asarray(w.p2), np.asarray(w.normal)
        d = (p2 - p1) / max(np.linalg.norm(p2 - p1), 1e-9)
        rel = points[:, :2] - p1
        along = rel @ d
        behind = (rel @ n < -behind_m) & (along > 0) & (along < np.linalg.norm(p2 - p1))
        if behind.sum() <= max_behind * w.inliers:
            kept.append(w)
    return kept


def build_geometry_dense(conf: ObstaclesConfig, fusion_conf, world_model, depth_frames) -> tuple[dict, np.ndarray]:
    """Walls, footprints, navigable region and free space from the depth maps fused into an occupied / free / unknown grid.

    Walls: vertical planes (RANSAC) through the occupied voxels' surface points. Obstacles:
    the other occupied voxels ``dense_min_height_m`` to ``max_height_m`` above the floor,
    closed by one voxel and labelled in 3-D (26-connected); fragments whose columns touch
    are one obstacle. Each obstacle's cells are its observed columns, the unknown cells they
    enclose, and the unknown space swept behind its faces (:func:`sweep_behind`, at most
    ``max_fill_m``) until a cell is seen free below its top. Fragments whose cells then touch
    are merged. Its footprint and height rest on its surface points with column support (:func:`column_supported`:
    a stray hit alone in its voxel column below the top is dropped). Its height is the top of those points. The report keeps, per obstacle, the share of
    its perimeter that was observed and whether its back was inferred.

    Args:
        fusion_conf: reconstruct.config.FusionConfig. depth_frames: reconstruct.dense.DepthFrames (in W).
    Returns:
        the geometry.json content (as build_geometry, plus ``observed``) and the free-space mask.
    """
    from scipy import ndimage

    from reconstruct import fusion
    from teacher_drake.world.scene_geometry import disc_polygon

    points, centers = world_model.points, world_model.centers
    floor = floor_points(points, conf)
    lo = np.minimum(np.percentile(points[floor, :2], 0.5, axis=0), centers[:, :2].min(axis=0)) - 0.5
    hi = np.maximum(np.percentile(points[floor, :2], 99.5, axis=0), centers[:, :2].max(axis=0)) + 0.5
    # The grid reaches as far as the dense depth does (all but its 0.1 % outliers on each side, at most
    # DENSE_GRID_REACH_M beyond the sparse floor): a wall seen only at grazing angles has few sparse floor points
    # in front of it, and a grid that ends short of it can never find it.
    seen = np.vstack([depth_frames.points(i, stride=4)[0][:, :2] for i in range(len(depth_frames.names))] + [lo[None], hi[None]])
    lo = np.maximum(np.minimum(lo, np.percentile(seen, 0.1, axis=0) - 2 * fusion_conf.voxel_m), lo - DENSE_GRID_REACH_M)
    hi = np.minimum(np.maximum(hi, np.percentile(seen, 99.9, axis=0) + 2 * fusion_conf.voxel_m), hi + DENSE_GRID_REACH_M)
    vgrid = fusion.grid_around(lo, hi, fusion_conf)
    grid = Grid(vgrid.x0, vgrid.y0, vgrid.voxel, (vgrid.shape[1], vgrid.shape[0]))
    fused = fusion.fuse(depth_frames, vgrid, fusion_conf)
    surface, view, ijk = fused.surface_points()
    zc = vgrid.centers_z()

    above = surface[:, 2] >= conf.dense_min_height_m
    wall_surface = fused.surface_points(far=True)[0]
    wall_surface = wall_surface[wall_surface[:, 2] >= conf.dense_min_height_m]
    walls, _ = find_walls(wall_surface, centers, replace(conf, wall_inlier_m=conf.dense_wall_inlier_m), merge_within_m=2 * conf.dense_wall_clearance_m)
    walls = join_walls(opaque_walls(walls, wall_surface))
    low_camera = float(centers[:, 2].max())
    walls = [replace(w, height=max(w.height, conf.wall_height_min_m)) if w.height < low_camera else w for w in walls]
    wall_top_seen = [bool(w.height >= low_camera) for w in walls]
    is_wall = above & near_walls(surface, walls, conf.dense_wall_clearance_m)

    # Navigable region: observed floor (sparse and dense), the walked path, and columns a ray crossed near the floor.
    free3 = fused.state == fusion.FREE
    low = (zc > 0) & (zc < conf.dense_min_height_m + vgrid.voxel)
    seen_free_floor = _column_any(free3[:, :, low])
    floor_xy = np.vstack([points[floor, :2], surface[surface[:, 2] < conf.dense_min_height_m, :2]])
    region = navigable_region(floor_xy, centers[:, :2], walls, grid, seen_free=seen_free_floor)
    k = 2 * int(round(0.3 / grid.cell)) + 1
    near_region = cv2.dilate(region.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)

    band = (surface[:, 2] >= conf.dense_min_height_m) & (surface[:, 2] <= conf.max_height_m) & ~is_wall
    band &= near_region[ijk[:, 1], ijk[:, 0]]
    occ3 = np.zeros(vgrid.shape, bool)
    occ3[tuple(ijk[band].T)] = True
    closed = ndimage.binary_closing(occ3, structure=np.ones((3, 3, 3), bool)) | occ3
    labels3, n3 = ndimage.label(closed, structure=np.ones((3, 3, 3), bool))
    sizes = np.bincount(labels3[occ3], minlength=n3 + 1)
    keep3 = np.flatnonzero(sizes >= conf.min_obstacle_voxels)
    keep3 = keep3[keep3 > 0]
    comp_of_point = np.where(band, labels3[tuple(ijk.T)], 0)
    kept_point = np.isin(comp_of_point, keep3) & band
    # One obstacle, one footprint: fragments whose columns touch (or overlap) are merged.
    columns = np.zeros(grid.shape, np.uint8)
    columns[ijk[kept_point, 1], ijk[kept_point, 0]] = 1
    n2, labels2 = cv2.connectedComponents(cv2.dilate(columns, np.ones((3, 3), np.uint8)), connectivity=8)
    group_of_point = np.where(kept_point, labels2[ijk[:, 1], ijk[:, 0]], 0)

    partial3 = (fused.state == fusion.UNKNOWN)
    # The fill behind a face stops at a wall (and at the clearance in front of it), and within max_fill_m of the
    # navigable region (the space behind an obstacle is not navigable: nobody saw its floor).
    k = 2 * int(round(conf.max_fill_m / grid.cell)) + 1
    fill_region = cv2.dilate(region.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)
    at_walls = near_walls(grid.centers().reshape(-1, 2), walls, conf.dense_wall_clearance_m).reshape(grid.shape) if walls else np.zeros(grid.shape, bool)
    all_observed = columns.astype(bool)
    pieces = []
    for g in range(1, n2):
        mine = group_of_point == g
        if mine.sum() < conf.min_obstacle_voxels:
            continue
        pts_g = surface[mine]
        height = float(np.percentile(pts_g[:, 2], 97))
        observed = np.zeros(grid.shape, np.uint8)
        observed[ijk[mine, 1], ijk[mine, 0]] = 1
        observed = cv2.morphologyEx(observed, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool) | observed.astype(bool)
        seen_free = _seen_free_below(free3, zc, height, conf.dense_min_height_m, vgrid.voxel) & ~observed
        others = all_observed & ~observed
        swept = sweep_behind(pts_g[:, :2], view[mine], seen_free, others | ~fill_region | at_walls, grid, conf.max_fill_m) & ~observed
        pieces.append({"points": mine, "observed": observed, "swept": swept})
    # Fragments of one obstacle (faces seen apart, an L of two faces) whose cells touch once filled, and whose observed
    # parts are within 0.25 m, are one obstacle.
    parent = list(range(len(pieces)))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    near_k = np.ones((2 * int(round(0.25 / grid.cell)) + 1,) * 2, np.uint8)
    for i, a in enumerate(pieces):
        grown = cv2.dilate((a["observed"] | a["swept"]).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        grown_obs = cv2.dilate(a["observed"].astype(np.uint8), near_k).astype(bool)
        for j in range(i + 1, len(pieces)):
            b = pieces[j]
            if (grown & (b["observed"] | b["swept"])).any() and (grown_obs & b["observed"]).any():
                parent[root(j)] = root(i)
    footprints, records = [], []
    for r0 in sorted({root(i) for i in range(len(pieces))}):
        members = [p for i, p in enumerate(pieces) if root(i) == r0]
        mine = np.logical_or.reduce([p["points"] for p in members])
        observed = np.logical_or.reduce([p["observed"] for p in members])
        enclosed = _fill_holes(observed.astype(np.uint8)).astype(bool) & ~observed
        swept = np.logical_or.reduce([p["swept"] for p in members]) & ~observed & ~enclosed
        mine[mine] = column_supported(ijk[mine], surface[mine, 2], conf.dense_min_column_voxels, vgrid.voxel)
        pts_g = surface[mine]
        top_seen = _top_seen(observed, float(np.percentile(pts_g[:, 2], 97)), free3, zc, vgrid.voxel)
        disc = arc_disc(pts_g, conf)
        if disc is not None:
            (cx, cy), radius, span = disc
            fp = Footprint("cylinder", disc_polygon((cx, cy), radius, DISC_SEGMENTS), float(np.percentile(pts_g[:, 2], 97)), center=(cx, cy), radius=radius)
            share, counted_m = perimeter_share(fp.polygon, pts_g[:, :2], walls, 1.5 * grid.cell)
            footprints.append(fp)
            area = np.pi * radius**2
            records.append({"observed_share": share, "perimeter_counted_m": counted_m, "back_inferred": bool(span < conf.min_disc_span_deg_seen),
                            "inferred_area_m2": float(area * max(0.0, 1 - span / 360.0)), "enclosed_area_m2": 0.0,
                            "observed_area_m2": float(observed.sum() * grid.cell**2), "surface_points": int(len(pts_g)), "fragments": len(members),
                            "arc_seen_deg": span, "top_seen": top_seen})
            continue
        # Faces that enclose an area (two sides of a box, an arc of a drum) bound it: the fill stays within their hull.
        # A single face bounds nothing; behind it the fill goes up to max_fill_m.
        # Those cells are enclosed by what was seen; only behind a single face is the back inferred.
        if len(pts_g) >= 3 and min(cv2.minAreaRect(pts_g[:, :2].astype(np.float32))[1]) >= conf.enclosing_width_m:
            hull_mask = grid.rasterize(convex_hull(pts_g[:, :2]))
            enclosed |= swept & cv2.dilate(hull_mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            swept = np.zeros_like(swept)
        height = float(np.percentile(pts_g[:, 2], 97))
        cells = _fill_holes((observed | enclosed | swept).astype(np.uint8)).astype(bool)
        enclosed |= cells & ~observed & ~swept
        rows, cols = np.nonzero(swept | enclosed)
        xy = np.vstack([pts_g[:, :2], grid.centers()[rows, cols]])
        r, c = grid.cells(xy)
        # A non-convex blob is cut into convex parts; a part with (almost) no surface point is a piece of the fill the
        # cut split off, and goes back to the nearest part that was seen.
        parts = [p for p in convex_parts(cells, grid.cell, conf.dense_min_split_m) if p.any()]
        n_seen = [int(p[r[: len(pts_g)], c[: len(pts_g)]].sum()) for p in parts]
        seen = [k for k, n in enumerate(n_seen) if n >= max(3, 0.1 * len(pts_g))]
        if seen:
            centres = [np.argwhere(parts[k]).mean(axis=0) for k in seen]
            for k, p in enumerate(parts):
                if k not in seen:
                    target = seen[int(np.argmin([np.linalg.norm(np.argwhere(p).mean(axis=0) - q) for q in centres]))]
                    parts[target] = parts[target] | p
            parts = [parts[k] for k in seen]
        for part in parts:
            in_part = part[r, c]
            if in_part[: len(pts_g)].sum() < 3 or part.sum() * grid.cell**2 < conf.min_area_m2:
                continue
            fit = _fit_part(xy[in_part], pts_g, False, height)
            if not fit:
                continue
            fp = replace(fit[0], height=height)
            faces = in_part[: len(pts_g)] & (pts_g[:, 2] < height - 2 * vgrid.voxel)
            box = box_on_faces(pts_g[faces, :2], pts_g[in_part[: len(pts_g)], :2]) if fp.shape == "prism" else None
            inferred = float((swept & part).sum() * grid.cell**2)
            if box is not None:
                seen_free = _seen_free_below(free3, zc, height, conf.dense_min_height_m, vgrid.voxel)
                fp = choose_box(fp, replace(box, height=height), pts_g[faces, :2], seen_free, grid, conf)
                if fp.shape == "box":  # the box's corner beyond the cells, like a disc's back, comes from its shape
                    inferred += float((grid.rasterize(fp.polygon) & ~part).sum() * grid.cell**2)
            else:
                fp = fit_to_faces(fp, pts_g[faces, :2], conf)
            share, counted_m = perimeter_share(fp.polygon, pts_g[:, :2], walls, 1.5 * grid.cell)
            footprints.append(fp)
            records.append({"observed_share": share, "perimeter_counted_m": counted_m, "back_inferred": bool(inferred > 0.1 * part.sum() * grid.cell**2),
                            "inferred_area_m2": inferred, "enclosed_area_m2": float((enclosed & part).sum() * grid.cell**2),
                            "observed_area_m2": float((observed & part).sum() * grid.cell**2), "surface_points": int(in_part[: len(pts_g)].sum()),
                            "fragments": len(members), "top_seen": top_seen})
    image_size = depth_frames.depth.shape[:0:-1]
    for fp, rec in zip(footprints, records):
        rec["frames_in_view"] = frames_in_view(depth_frames.cam_from_world, depth_frames.K, image_size, fp.polygon, fp.height, conf.view_max_distance_m)
    boundary = grid.contour_polygon(region)
    free = region.copy()
    for fp in footprints:
        free &= ~grid.rasterize(fp.polygon)
    # Observed share of the navigable boundary: boundary cells next to an observed surface (wall or obstacle) rather
    # than to space nobody saw.
    surface_cols = np.zeros(grid.shape, np.uint8)
    seen_xy = np.vstack([surface[above & (surface[:, 2] <= conf.max_height_m), :2], wall_surface[wall_surface[:, 2] <= conf.max_height_m, :2]])
    surface_cols[grid.cells(seen_xy)] = 1
    surface_near = cv2.dilate(surface_cols, np.ones((5, 5), np.uint8)).astype(bool)
    edge = region & ~cv2.erode(region.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    boundary_share = float(surface_near[edge].mean()) if edge.any() else 0.0
    obstacle_points = surface[band]
    data = {
        "walls": [w.__dict__ | {"top_seen": seen} for w, seen in zip(walls, wall_top_seen)],
        "obstacles": [
            {"shape": f.shape, "footprint": f.polygon.tolist(), "height": f.height, "center": list(f.center), "size": list(f.size), "yaw": f.yaw, "radius": f.radius,
             "one_sided": False, **rec}
            for f, rec in zip(footprints, records)
        ],
        "boundary": boundary.tolist(),
        "grid": {"x0": grid.x0, "y0": grid.y0, "cell_m": grid.cell, "shape": list(grid.shape)},
        "free_area_m2": float(free.sum() * grid.cell**2),
        "coverage": coverage(obstacle_points, footprints, grid, conf),
        "observed": {
            "boundary_share": boundary_share,
            "obstacle_shares": [r["observed_share"] for r in records],
            "voxels": {"occupied": int((fused.state == fusion.OCCUPIED).sum()), "free": int(free3.sum()), "unknown": int(partial3.sum())},
        },
        "source": "dense",
    }
    return data, free
