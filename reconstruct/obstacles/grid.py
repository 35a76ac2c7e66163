"""The x-y grid every footprint step works on, and the polygon primitives it shares (W, m).

``Grid`` maps points to cells and back, rasterizes polygons and dilates masks; ``signed_area``,
``convex_hull``, ``in_convex`` and ``fill_holes`` are the polygon and mask operations of walls,
footprints and free space alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import ConvexHull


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

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(M,) whether each point (M, 2), m, lies on the grid (``cells`` clips the others to its edge)."""
        col = (xy[:, 0] - self.x0) / self.cell
        row = (xy[:, 1] - self.y0) / self.cell
        return (col >= 0) & (col < self.shape[1]) & (row >= 0) & (row < self.shape[0])

    def dilate(self, mask: np.ndarray, radius_m: float) -> np.ndarray:
        """Boolean mask of the cells within about ``radius_m`` (m) of ``mask``: dilated by an ellipse
        2 round(radius_m / cell) + 1 cells across."""
        k = 2 * int(round(radius_m / self.cell)) + 1
        return cv2.dilate(mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)


def signed_area(poly: np.ndarray) -> float:
    """Signed area of a polygon (K, 2), m^2: positive when counter-clockwise."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1))


def convex_hull(points: np.ndarray) -> np.ndarray:
    """CCW convex hull polygon (K, 2) of 2-D points (M >= 3, not collinear)."""
    return points[ConvexHull(points).vertices]


def in_convex(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(M,) whether each point (M, 2) lies inside or on the convex CCW polygon (K, 2), m."""
    edges = np.roll(poly, -1, axis=0) - poly
    rel = pts[:, None, :] - poly[None, :, :]
    cross = edges[None, :, 0] * rel[:, :, 1] - edges[None, :, 1] * rel[:, :, 0]
    return np.all(cross >= -1e-9, axis=1)


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """``mask`` (uint8 grid) with every region it encloses filled (those not connected to the border), uint8."""
    padded = np.pad(mask, 1).astype(np.uint8)
    flood = padded.copy()
    cv2.floodFill(flood, None, (0, 0), 1)
    holes = flood == 0
    return (padded.astype(bool) | holes)[1:-1, 1:-1].astype(np.uint8)


def floor_extent(floor_xy: np.ndarray, camera_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The x-y box (lo, hi) the grid covers, m: the floor's sparse points (0.5 to 99.5 percentile, so a stray does
    not stretch it) and the camera path, 0.5 m wider each way."""
    lo = np.minimum(np.percentile(floor_xy, 0.5, axis=0), camera_xy.min(axis=0)) - 0.5
    hi = np.maximum(np.percentile(floor_xy, 99.5, axis=0), camera_xy.max(axis=0)) + 0.5
    return lo, hi
