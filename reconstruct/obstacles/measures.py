"""What the quality gates measure on a geometry, no truth needed (reconstruct.quality reads them; W, m).

The obstacle points no footprint explains (:func:`coverage`, the missed-obstacle gate), the frames an
obstacle was measured from (:func:`frames_in_view`) and the share of its perimeter seen
(:func:`perimeter_share`, the observed-share gates).
"""

from __future__ import annotations

import numpy as np

from reconstruct.config import ObstaclesConfig
from reconstruct.obstacles.footprints import Footprint
from reconstruct.obstacles.grid import Grid
from reconstruct.obstacles.walls import Wall, near_walls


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
    near = grid.dilate(near, conf.explained_within_m)
    explained = near[grid.cells(obstacle_points[:, :2])] if len(obstacle_points) else np.zeros(0, bool)
    return {
        "obstacle_points": int(len(obstacle_points)),
        "unexplained_points": int((~explained).sum()),
        "one_sided_footprints": int(sum(fp.one_sided for fp in footprints)),
    }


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
