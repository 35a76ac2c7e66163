"""Completion behind seen faces: the unseen space an obstacle may fill beyond what the cameras saw (W, m).

A camera sees the faces turned towards it; the obstacle goes on behind them for a depth nobody saw.
Its points are swept away from their cameras (along :func:`viewing_directions`) until a ray saw the
space empty, at most as far as the blob is wide from the sparse points (:func:`complete_unseen`, for
a blob seen from one side, :func:`largest_view_gap_deg`) or ``max_fill_m`` in the fused grid
(:func:`sweep_behind`).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from reconstruct.obstacles.grid import Grid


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
    carved = (~grid.contains(flat) | ~room[r, c] | ((lowest[r, c] < carve_below_m) & ~own[r, c])).reshape(samples.shape[:2])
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
    stop = (~grid.contains(flat) | seen_free[r, c] | blocked[r, c]).reshape(samples.shape[:2])
    reached = np.where(stop.any(axis=1), stop.argmax(axis=1), len(offsets))
    swept = samples[np.arange(len(offsets))[None, :] < reached[:, None]]
    if len(swept):
        out[grid.cells(swept)] = True
    return out
