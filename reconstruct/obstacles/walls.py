"""Walls: vertical planes (RANSAC) with nearly all cameras on one side, joined at the corners (W, m).

A wall's points (and those just in front of it) are set aside before obstacles are sought; a loop of
joined walls bounds the navigable region. On fused dense depth a plane with surfaces seen behind it
(obstacles lined up in a row) is no wall (:func:`opaque_walls`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.config import ObstaclesConfig
from reconstruct.geometry import ransac_plane
from reconstruct.obstacles.grid import signed_area


WALL_THICKNESS_M = 0.1


@dataclass(frozen=True)
class Wall:
    """A vertical wall plane seen from the inside: segment p1 -> p2 on the floor, unit normal towards the room."""

    p1: tuple[float, float]
    p2: tuple[float, float]
    normal: tuple[float, float]
    height: float
    inliers: int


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
