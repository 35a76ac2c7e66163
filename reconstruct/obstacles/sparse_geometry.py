"""Geometry from the sparse SfM points (``source = 'sparse'``, the path before issue 26; W, m, z up, floor at z = 0).

Walls are vertical planes (RANSAC) with nearly all cameras on one side; their points (and those
just in front of them) are set aside. Every viewing ray (camera centre to an observed point) carves
free space: per grid cell, the lowest height a ray crossed it at. The other points between
``min_height_m`` and ``max_height_m`` fill an occupancy grid whose blobs become footprints
(:func:`find_obstacles`): a blob seen from all round keeps its outline (a non-convex one is cut into
convex parts); a blob seen from one side only is completed behind its visible faces into the space
no ray carved. Free space is the navigable region minus the footprints.
"""

from __future__ import annotations

import cv2
import numpy as np

from reconstruct.config import ObstaclesConfig
from reconstruct.obstacles.completion import complete_unseen, largest_view_gap_deg, viewing_directions
from reconstruct.obstacles.footprints import Footprint, fit_part, split_convex, trim_strays
from reconstruct.obstacles.free_space import floor_points, free_of, lowest_ray_heights, navigable_region
from reconstruct.obstacles.grid import Grid, fill_holes, floor_extent
from reconstruct.obstacles.measures import coverage
from reconstruct.obstacles.walls import find_walls, join_walls, near_walls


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
    lo, hi = floor_extent(points[floor, :2], centers[:, :2])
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
    near_region = grid.dilate(region, 0.3)
    inside_region = near_region[grid.cells(points[candidates, :2])]
    view = viewing_directions(centers, points, world_model.observations)
    footprints = find_obstacles(points[candidates[inside_region]], view[candidates[inside_region]], lowest, near_region, grid, conf)
    boundary = grid.contour_polygon(region)
    free = free_of(region, footprints, grid)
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
    occupied = fill_holes(cv2.morphologyEx((counts >= conf.min_points_per_cell).astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)))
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
                    footprints += fit_part(xy[trim_strays(xy, conf.outlier_neighbours, conf.outlier_distance_ratio)], above, False, conf.max_height_m)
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
            footprints += fit_part(xy, above, True, conf.max_height_m)
    return footprints
