"""Free space: the navigable region and what the viewing rays saw empty (W, m, z up, floor at z = 0).

The navigable region is the observed floor, the cells rays crossed just above the floor and the
walked path, closed, hole-filled and cut at the walls (:func:`navigable_region`). A camera sees through
the space between it and what it observes: from the sparse points, the lowest height a ray crossed
each cell at (:func:`lowest_ray_heights`); in the fused voxel grid, the columns a ray crossed below
an obstacle's top (:func:`seen_free_below`) and whether it passed over that top (:func:`top_seen`).
"""

from __future__ import annotations

import cv2
import numpy as np

from reconstruct.config import ObstaclesConfig
from reconstruct.errors import ReconstructionError
from reconstruct.obstacles.grid import Grid, fill_holes
from reconstruct.obstacles.walls import Wall, wall_loop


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
    mask = fill_holes(mask).astype(bool)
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
        keep = (p[:, 2] < max_height_m) & grid.contains(p[:, :2])
        r, c = grid.cells(p[keep, :2])
        np.minimum.at(lowest.reshape(-1), r * grid.shape[1] + c, p[keep, 2])
    return lowest


def column_any(mask3: np.ndarray) -> np.ndarray:
    """(rows = y, cols = x) grid mask of the voxel columns (mask3 indexed [x, y, z]) holding any True voxel."""
    return mask3.any(axis=2).T


def seen_free_below(free3: np.ndarray, zc: np.ndarray, height: float, min_height_m: float, voxel: float) -> np.ndarray:
    """Grid mask of the columns a ray crossed in a voxel layer from ``min_height_m`` up to a voxel or more below
    ``height`` (m): an obstacle extruded from the floor to that top is not there (above the top, rays to what lies
    behind pass; a voxel of margin for rays grazing the top on their way to it)."""
    return column_any(free3[:, :, (zc >= min_height_m) & (zc + 1.5 * voxel <= height)])


def top_seen(columns: np.ndarray, height: float, free3: np.ndarray, zc: np.ndarray, voxel: float) -> bool:
    """Whether an obstacle's top was seen: over its columns (grid mask), most voxels one to three layers above its
    height are free (rays passed over the top to what lies behind). A top above every view leaves them unknown, and
    the height is then only the highest part seen (a lower bound)."""
    layers = (zc > height + 0.5 * voxel) & (zc < height + 3.5 * voxel)
    if not layers.any() or not columns.any():
        return False
    above = free3[:, :, layers].transpose(1, 0, 2)[columns]
    return bool(above.mean() > 0.5)


def free_of(region: np.ndarray, footprints, grid: Grid) -> np.ndarray:
    """Grid mask of the free space: the navigable ``region`` minus the cells inside any footprint."""
    free = region.copy()
    for fp in footprints:
        free &= ~grid.rasterize(fp.polygon)
    return free
