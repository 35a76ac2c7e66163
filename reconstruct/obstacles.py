"""Stage 4: walls, obstacle footprints and the navigable region from the metric, gravity-aligned points.

All in W: metres, z up, floor at z = 0. Walls are vertical planes (RANSAC)
with nearly all cameras on one side; their points are set aside. The other
points between ``min_height_m`` and ``max_height_m`` fill an occupancy grid;
cleaned components become footprints (a non-convex one is cut into convex
parts), each an oriented box, a disc or a convex polygon, extruded to the
observed height. The navigable region is the observed floor (plus the camera
path), closed, hole-filled and cut at the walls; free space is that region minus
the footprints.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from reconstruct.config import ObstaclesConfig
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
    """'box', 'cylinder' or 'prism' (the teacher_drake.scene.Obstacle shapes)."""
    polygon: np.ndarray
    """(K, 2) convex CCW polygon (for a box its corners, for a disc an inscribed 24-gon)."""
    height: float
    center: tuple[float, float] = (0.0, 0.0)
    size: tuple[float, float] = (0.0, 0.0)
    yaw: float = 0.0
    radius: float = 0.0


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


def find_walls(points: np.ndarray, centers: np.ndarray, conf: ObstaclesConfig) -> tuple[list[Wall], np.ndarray]:
    """Vertical planes with >= 95 % of the cameras on one side, long and well supported.

    Args:
        points: (P, 3) points above the floor, W, m. centers: (N, 3) camera centres, W, m.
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
        walls.append(Wall(tuple(p1[:2].tolist()), tuple(p2[:2].tolist()), tuple((normal[:2] / np.linalg.norm(normal[:2])).tolist()), float(np.percentile(points[inliers, 2], 99)), len(inliers)))
        behind = (points @ normal + offset < conf.wall_inlier_m) & _within(points, direction, lo - 0.2, hi + 0.2)
        on_wall |= behind
        searchable &= ~behind
    return walls, on_wall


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


def fit_footprint(xy: np.ndarray, height: float) -> Footprint:
    """Box, disc or convex polygon through 2-D points (M, 2) of one convex part, m.

    A disc when the hull's vertices are all at nearly the same distance from its
    centroid, a box when the hull fills >= 90 % of its minimum-area rectangle,
    else the hull itself.
    """
    hull = convex_hull(xy)
    area = signed_area(hull)
    centroid = hull.mean(axis=0)
    radii = np.linalg.norm(hull - centroid, axis=1)
    (cx, cy), (w, h), angle = cv2.minAreaRect(xy.astype(np.float32))
    if len(hull) >= 8 and radii.std() / radii.mean() < 0.06 and area / (np.pi * radii.mean() ** 2) > 0.9:
        t = np.arange(24) * 2 * np.pi / 24
        r = float(radii.mean())
        return Footprint("cylinder", centroid + r * np.column_stack([np.cos(t), np.sin(t)]), height, center=tuple(centroid.tolist()), radius=r)
    if w * h > 0 and area / (w * h) >= 0.9:
        yaw = float(np.radians(angle))
        c, s = np.cos(yaw), np.sin(yaw)
        local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
        corners = local @ np.array([[c, s], [-s, c]]) + [cx, cy]
        return Footprint("box", corners, height, center=(float(cx), float(cy)), size=(float(w), float(h)), yaw=yaw)
    return Footprint("prism", hull, height)


def find_obstacles(points: np.ndarray, grid: Grid, conf: ObstaclesConfig) -> list[Footprint]:
    """Footprints from the non-wall points (P, 3) in W, m (heights from points up to 3 m inside each part)."""
    band = (points[:, 2] >= conf.min_height_m) & (points[:, 2] <= conf.max_height_m)
    rows, cols = grid.cells(points[band, :2])
    counts = np.zeros(grid.shape, np.int32)
    np.add.at(counts, (rows, cols), 1)
    occupied = (counts >= conf.min_points_per_cell).astype(np.uint8)
    # Close gaps between the sparse surface points, fill the interiors, then open to cut
    # one-cell spurs of stray points (they would make a blob look non-convex).
    occupied = cv2.morphologyEx(occupied, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    occupied = _fill_holes(occupied)
    occupied = cv2.morphologyEx(occupied, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(occupied, connectivity=8)
    min_cells = conf.min_area_m2 / grid.cell**2
    band_points = points[band]
    above = points[(points[:, 2] >= conf.min_height_m) & (points[:, 2] <= 3.0)]
    footprints = []
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] < min_cells:
            continue
        for part in split_convex(labels == k):
            in_part = part[rows, cols]
            if in_part.sum() < 3 or part.sum() < min_cells:
                continue
            xy = trim_strays(band_points[in_part, :2], conf.outlier_neighbours, conf.outlier_distance_ratio)
            try:
                hull = convex_hull(xy)
            except QhullError:  # all points on a line: no area, not an obstacle
                continue
            mask = _in_convex(hull, above[:, :2])
            height = float(np.percentile(above[mask, 2], 98)) if mask.any() else conf.max_height_m
            footprints.append(fit_footprint(xy, height))
    return footprints


def trim_strays(xy: np.ndarray, k: int, ratio: float) -> np.ndarray:
    """The 2-D points (M, 2) of one footprint without its strays.

    Surface points crowd along the sides and over the top in the top view; a
    stray triangulation next to an obstacle sits alone and would push the hull
    out. A point whose k-th nearest neighbour (within this footprint) is farther
    than ``ratio`` times the median such distance is dropped.
    """
    from scipy.spatial import cKDTree

    if len(xy) <= k + 2:
        return xy
    distance = cKDTree(xy).query(xy, k=k + 1)[0][:, k]
    return xy[distance <= ratio * np.median(distance)]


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


def navigable_region(floor_xy: np.ndarray, camera_xy: np.ndarray, walls: list[Wall], grid: Grid) -> np.ndarray:
    """Mask of the navigable region: observed floor and camera path, closed (0.3 m), hole-filled, cut at the walls.

    When the walls close into a loop, everything inside the loop is navigable
    too (floor near walls and in corners is often unseen, not absent).
    """
    mask = np.zeros(grid.shape, np.uint8)
    mask[grid.cells(floor_xy)] = 1
    mask[grid.cells(camera_xy)] = 1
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
    floor = np.abs(points[:, 2]) < conf.min_height_m
    lo = np.minimum(np.percentile(points[floor, :2], 0.5, axis=0), centers[:, :2].min(axis=0)) - 0.5
    hi = np.maximum(np.percentile(points[floor, :2], 99.5, axis=0), centers[:, :2].max(axis=0)) + 0.5
    shape = tuple(np.ceil((hi - lo) / conf.cell_m).astype(int)[::-1].tolist())
    grid = Grid(float(lo[0]), float(lo[1]), conf.cell_m, shape)
    above = np.flatnonzero(points[:, 2] >= conf.min_height_m)
    above = above[reliable_points(points[above], world_model.track_lengths[above], world_model.errors[above], conf)]
    walls, on_wall = find_walls(points[above], centers, conf)
    walls = join_walls(walls)
    candidates = points[above][~on_wall]
    region = navigable_region(points[floor, :2], centers[:, :2], walls, grid)
    inside_region = region[grid.cells(candidates[:, :2])]
    footprints = find_obstacles(candidates[inside_region], grid, conf)
    boundary = grid.contour_polygon(region)
    free = region.copy()
    for fp in footprints:
        free &= ~grid.rasterize(fp.polygon)
    data = {
        "walls": [w.__dict__ for w in walls],
        "obstacles": [
            {"shape": f.shape, "footprint": f.polygon.tolist(), "height": f.height, "center": list(f.center), "size": list(f.size), "yaw": f.yaw, "radius": f.radius}
            for f in footprints
        ],
        "boundary": boundary.tolist(),
        "grid": {"x0": grid.x0, "y0": grid.y0, "cell_m": grid.cell, "shape": list(grid.shape)},
        "free_area_m2": float(free.sum() * grid.cell**2),
    }
    return data, free


def main(conf: ObstaclesConfig, sfm_dir: Path, align_json: Path, out_dir: Path) -> Path:
    """Stage: geometry of the SfM model moved into W; returns ``out_dir/geometry.json`` (skips if it and free_space.png exist)."""
    from reconstruct.align import load_world_model

    out_dir = Path(out_dir)
    out_file = out_dir / GEOMETRY_JSON
    if out_file.is_file() and (out_dir / FREE_SPACE_PNG).is_file():
        _log.info("obstacles: %s exists, skipping", out_file)
        return out_file
    data, free = build_geometry(conf, load_world_model(sfm_dir, align_json))
    out_dir.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_dir / FREE_SPACE_PNG), free.astype(np.uint8) * 255)
    out_file.write_text(json.dumps(data, indent=1))
    _log.info("obstacles: %d walls, %d footprints, free space %.1f m^2", len(data["walls"]), len(data["obstacles"]), data["free_area_m2"])
    return out_file
