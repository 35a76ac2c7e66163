"""Fusion of depth maps into a 3-D grid whose voxels are occupied, free or unknown (W: metres, z up, floor z = 0).

In the spirit of OctoMap: every depth pixel is a hit in the voxel its point falls
in, and its ray carves free space in every voxel it crosses from the camera up to
a margin short of the depth (depth noise would otherwise carve the surface it
hit). Per voxel, hits and passes are counted; a voxel with at least ``min_hits``
hits whose weighted hits outvote its weighted passes is occupied, one that a ray
crossed and is not occupied is free, and one that nothing reached is unknown.
The hit points are averaged per voxel, so surfaces keep sub-voxel positions, and
so are the horizontal directions of the rays that hit them (where the cameras
looked from).

The grid is numpy; the ray walk is a small numba kernel (a clear numpy version,
:func:`carve_reference`, is the test's reference).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.config import FusionConfig

UNKNOWN, FREE, OCCUPIED = 0, 1, 2


@dataclass(frozen=True)
class VoxelGrid:
    """Voxel (i, j, k) covers x0 + i*voxel .., y0 + j*voxel .., z0 + k*voxel .., m (arrays are indexed [i, j, k])."""

    x0: float
    y0: float
    z0: float
    voxel: float
    shape: tuple[int, int, int]

    def index(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer voxel indices (M, 3) of points (M, 3) and whether each lies inside the grid."""
        ijk = np.floor((p - [self.x0, self.y0, self.z0]) / self.voxel).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < np.asarray(self.shape)), axis=1)
        return ijk, inside

    def centers_z(self) -> np.ndarray:
        """(nz,) height of each voxel layer's centre, m."""
        return self.z0 + (np.arange(self.shape[2]) + 0.5) * self.voxel


@dataclass
class Fused:
    """Evidence per voxel and the resulting state."""

    grid: VoxelGrid
    hits: np.ndarray
    """(nx, ny, nz) int32 depth points within ``max_range_m`` of their camera that fell in the voxel."""
    far_hits: np.ndarray
    """(nx, ny, nz) int32 the farther ones (noisier: counted for walls, not for obstacles)."""
    passes: np.ndarray
    """(nx, ny, nz) int32 rays that crossed it before their margin."""
    point_sum: np.ndarray
    """(nx, ny, nz, 3) float32 sum of the hit points, m."""
    view_sum: np.ndarray
    """(nx, ny, nz, 2) float32 sum of the unit horizontal directions camera -> hit."""
    state: np.ndarray
    """(nx, ny, nz) uint8: UNKNOWN, FREE or OCCUPIED (from the near hits)."""
    far_occupied: np.ndarray | None = None
    """(nx, ny, nz) bool: occupied counting the far hits too (walls are often seen only from across the room)."""

    def surface_points(self, far: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mean hit point (M, 3, m), mean viewing direction (M, 2, unit) and index (M, 3) of the occupied voxels
        (``far``: of those occupied counting the far hits too)."""
        occ = self.far_occupied if far else self.state == OCCUPIED
        ijk = np.argwhere(occ)
        n = (self.hits[occ] + self.far_hits[occ]).astype(np.float32)[:, None]
        points = self.point_sum[occ] / n
        view = self.view_sum[occ]
        norm = np.linalg.norm(view, axis=1, keepdims=True)
        return points, np.where(norm > 1e-6, view / np.maximum(norm, 1e-6), 0.0), ijk


def grid_around(xy_lo: np.ndarray, xy_hi: np.ndarray, conf: FusionConfig) -> VoxelGrid:
    """A grid over the x-y box [xy_lo, xy_hi] (m) from just below the floor to ``conf.max_height_m``."""
    z0 = -2 * conf.voxel_m
    shape = tuple(int(v) for v in np.ceil((np.asarray(xy_hi) - xy_lo) / conf.voxel_m)) + (int(np.ceil((conf.max_height_m - z0) / conf.voxel_m)),)
    return VoxelGrid(float(xy_lo[0]), float(xy_lo[1]), z0, conf.voxel_m, shape)


def _carve_kernel(passes, origin, start, end, voxel):
    """Add one pass to every voxel on the segments start[r] -> end[r] (sampled every half voxel)."""
    nx, ny, nz = passes.shape
    for r in range(start.shape[0]):
        dx = end[r, 0] - start[r, 0]
        dy = end[r, 1] - start[r, 1]
        dz = end[r, 2] - start[r, 2]
        length = (dx * dx + dy * dy + dz * dz) ** 0.5
        n = int(length / (0.5 * voxel))
        li, lj, lk = -1, -1, -1
        for s in range(n):
            f = (s + 0.5) / n
            i = int(np.floor((start[r, 0] + f * dx - origin[0]) / voxel))
            j = int(np.floor((start[r, 1] + f * dy - origin[1]) / voxel))
            k = int(np.floor((start[r, 2] + f * dz - origin[2]) / voxel))
            if i == li and j == lj and k == lk:
                continue
            li, lj, lk = i, j, k
            if 0 <= i < nx and 0 <= j < ny and 0 <= k < nz:
                passes[i, j, k] += 1


try:
    import numba

    _carve = numba.njit(cache=True, nogil=True)(_carve_kernel)
except ImportError:  # pragma: no cover - numba is a listed dependency; the pure-Python loop is the slow fallback
    _carve = _carve_kernel


def carve_reference(passes: np.ndarray, grid: VoxelGrid, start: np.ndarray, end: np.ndarray) -> None:
    """The kernel's rule in plain numpy (slow; for tests): one pass per distinct voxel the half-voxel samples visit."""
    origin = np.array([grid.x0, grid.y0, grid.z0])
    for a, b in zip(start, end):
        n = int(np.linalg.norm(b - a) / (0.5 * grid.voxel))
        if n == 0:
            continue
        f = (np.arange(n) + 0.5) / n
        ijk = np.floor((a + f[:, None] * (b - a) - origin) / grid.voxel).astype(int)
        keep = np.ones(len(ijk), bool)
        keep[1:] = np.any(ijk[1:] != ijk[:-1], axis=1)
        ijk = ijk[keep]
        ijk = ijk[np.all((ijk >= 0) & (ijk < np.asarray(grid.shape)), axis=1)]
        np.add.at(passes, tuple(ijk.T), 1)


def integrate(fused: Fused, center: np.ndarray, points: np.ndarray, carve: np.ndarray, conf: FusionConfig) -> None:
    """Add one frame: its depth points (M, 3) in W as hits, the rays to those marked in ``carve`` (M,) as free space.

    Args:
        center: (3,) the camera centre in W, m.
    """
    grid = fused.grid
    near = np.linalg.norm(points - center, axis=1) <= conf.max_range_m
    ijk, inside = grid.index(points)
    flat = np.ravel_multi_index(tuple(ijk[inside].T), grid.shape)
    np.add.at(fused.hits.reshape(-1), flat[near[inside]], 1)
    np.add.at(fused.far_hits.reshape(-1), flat[~near[inside]], 1)
    for axis in range(3):
        np.add.at(fused.point_sum[..., axis].reshape(-1), flat, points[inside, axis].astype(np.float32))
    d = points[inside, :2] - center[:2]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    for axis in range(2):
        np.add.at(fused.view_sum[..., axis].reshape(-1), flat, d[:, axis].astype(np.float32))
    rays = points[carve] - center
    length = np.linalg.norm(rays, axis=1)
    stop = np.maximum(length - conf.carve_margin_m - conf.carve_margin_rel * length, 0.0)
    end = center + rays * (stop / np.maximum(length, 1e-9))[:, None]
    start = np.broadcast_to(center, end.shape)
    _carve(fused.passes, np.array([grid.x0, grid.y0, grid.z0]), np.ascontiguousarray(start, dtype=np.float64), np.ascontiguousarray(end, dtype=np.float64), float(grid.voxel))


def classify(fused: Fused, conf: FusionConfig) -> np.ndarray:
    """Set and return ``fused.state``: occupied where hits (at least ``min_hits``) outvote passes, free where a ray passed and it is not occupied,
    else unknown (a few hits and no pass: seen, but not enough to say)."""
    occupied = (fused.hits >= conf.min_hits) & (conf.hit_weight * fused.hits > conf.free_weight * fused.passes)
    state = np.full(fused.hits.shape, UNKNOWN, np.uint8)
    state[fused.passes > 0] = FREE
    state[occupied] = OCCUPIED
    fused.state = state
    total = fused.hits + fused.far_hits
    fused.far_occupied = (total >= conf.min_hits) & (conf.hit_weight * total > conf.free_weight * fused.passes)
    return state


def empty(grid: VoxelGrid) -> Fused:
    """A grid with no evidence (every voxel unknown)."""
    return Fused(grid, np.zeros(grid.shape, np.int32), np.zeros(grid.shape, np.int32), np.zeros(grid.shape, np.int32), np.zeros(grid.shape + (3,), np.float32),
                 np.zeros(grid.shape + (2,), np.float32), np.zeros(grid.shape, np.uint8))


def fuse(depth_frames, grid: VoxelGrid, conf: FusionConfig) -> Fused:
    """All frames of a reconstruct.dense.DepthFrames fused into ``grid``."""
    fused = empty(grid)
    centers = depth_frames.centers
    for i in range(len(depth_frames.names)):
        points, pixels = depth_frames.points(i)
        carve = (pixels[:, 0] % conf.ray_stride_px == 0) & (pixels[:, 1] % conf.ray_stride_px == 0)
        integrate(fused, centers[i], points, carve, conf)
    classify(fused, conf)
    return fused
