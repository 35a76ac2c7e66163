"""Shortest paths on a scene's static map, for the privileged expert and for RL reward shaping.

The map is a grid over the scene's navigable region in the world frame W (x-y
plane, m). Each cell centre gets its clearance: the signed distance to the
nearest obstacle footprint or to the boundary of the navigable region (negative
inside an obstacle or outside the region), m. A cell is free when its
clearance exceeds the robot radius plus a safety margin (the map "inflated by
the robot radius"). Dijkstra from the goal cell over the 8-connected free
cells gives, for every free cell, the geodesic cost-to-go and the next cell
towards the goal, so a path can be read off from wherever the robot is, even
after something (a safety filter) pushed it off the original route.

Edges cost their length times the mean cell cost of their two ends; a cell's
cost rises linearly from 1 to ``1 + wall_cost_gain`` as its clearance falls
from ``inflation + wall_cost_width_m`` to ``inflation``, which keeps paths
off walls without forbidding narrow passages.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from teacher_drake.world.scene import Scene
from teacher_drake.world.scene_geometry import Footprints

# 8-connected neighbourhood (row offset, column offset); the other four are their mirrors.
_HALF_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))


@dataclass(frozen=True)
class PlannerConfig:
    resolution_m: float = 0.1
    """Grid cell edge, m."""
    margin_m: float = 0.1
    """Clearance kept beyond the robot radius: a cell is free when clearance > radius + margin_m, m."""
    wall_cost_width_m: float = 0.6
    """Band beyond the inflated obstacles in which cells cost more, m."""
    wall_cost_gain: float = 2.0
    """Extra cost (times the edge length) of a cell touching the inflated obstacles; 0 disables."""

    def __post_init__(self) -> None:
        if self.resolution_m <= 0 or self.margin_m < 0 or self.wall_cost_width_m <= 0 or self.wall_cost_gain < 0:
            raise ValueError(f"invalid planner config: {self}")


def clearance(footprints: Footprints, p_W: np.ndarray) -> np.ndarray:
    """Signed distance from points p_W (M, 2) to the nearest static surface or region boundary, m.

    Positive in free space; negative inside an obstacle footprint or outside the navigable region.
    """
    p_W = np.asarray(p_W, dtype=float).reshape(-1, 2)
    to_boundary = footprints.boundary_distance(p_W)
    return np.minimum(np.where(footprints.inside_boundary(p_W), to_boundary, -to_boundary), footprints.signed_distance(p_W))


class GridMap:
    """The inflated occupancy grid of one scene for a robot of radius ``radius`` m.

    Cell (i, j) has its centre at p_W = origin + (j + 0.5, i + 0.5) * resolution.
    """

    def __init__(self, scene: Scene, radius: float, config: PlannerConfig = PlannerConfig()):
        if radius <= 0:
            raise ValueError(f"robot radius must be positive, got {radius}")
        self.scene = scene
        self.config = config
        self.radius = radius
        boundary = np.asarray(scene.boundary, dtype=float)
        if boundary.ndim != 2 or len(boundary) < 3:
            raise ValueError(f"scene {scene.name!r}: boundary needs at least 3 vertices")
        res = config.resolution_m
        self.origin = boundary.min(axis=0)
        shape = np.ceil((boundary.max(axis=0) - self.origin) / res).astype(int)
        self.shape = (int(shape[1]), int(shape[0]))  # rows along y, columns along x
        jj, ii = np.meshgrid(np.arange(self.shape[1]), np.arange(self.shape[0]))
        centres = self.origin + (np.stack([jj, ii], axis=-1).reshape(-1, 2) + 0.5) * res
        self.clearance = clearance(Footprints.from_scene(scene), centres).reshape(self.shape)
        """Clearance of each cell centre, m."""
        inflation = radius + config.margin_m
        self.free = self.clearance > inflation
        """Cells the robot centre may occupy."""
        if not self.free.any():
            raise ValueError(f"scene {scene.name!r}: no free cell for a robot of radius {radius} m")
        closeness = np.clip(1.0 - (self.clearance - inflation) / config.wall_cost_width_m, 0.0, 1.0)
        self.cell_cost = 1.0 + config.wall_cost_gain * closeness
        self._graph = self._build_graph()

    def cell_of(self, p_W: np.ndarray) -> tuple[int, int]:
        """(row, column) of the cell containing p_W (2,), clamped to the grid."""
        j, i = np.floor((np.asarray(p_W, dtype=float) - self.origin) / self.config.resolution_m).astype(int)
        return int(np.clip(i, 0, self.shape[0] - 1)), int(np.clip(j, 0, self.shape[1] - 1))

    def centre_of(self, flat: np.ndarray) -> np.ndarray:
        """Centres p_W (..., 2) of flat cell indices, m."""
        i, j = np.divmod(np.asarray(flat), self.shape[1])
        return self.origin + (np.stack([j, i], axis=-1) + 0.5) * self.config.resolution_m

    def nearest_free(self, p_W: np.ndarray) -> int:
        """Flat index of the free cell whose centre is nearest to p_W (2,)."""
        i, j = self.cell_of(p_W)
        if self.free[i, j]:
            return i * self.shape[1] + j
        free = np.flatnonzero(self.free)
        return int(free[np.argmin(np.linalg.norm(self.centre_of(free) - np.asarray(p_W), axis=1))])

    def segment_free(self, a_W: np.ndarray, b_W: np.ndarray) -> bool:
        """True when every grid cell the straight segment a_W-b_W passes through (sampled at half a cell) is free."""
        length = float(np.linalg.norm(np.asarray(b_W) - np.asarray(a_W)))
        n = max(2, int(np.ceil(length / (0.5 * self.config.resolution_m))) + 1)
        points = np.linspace(a_W, b_W, n)
        ij = np.floor((points - self.origin) / self.config.resolution_m).astype(int)[:, ::-1]
        inside = (ij >= 0).all(axis=1) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] < self.shape[1])
        return bool(inside.all() and self.free[ij[:, 0], ij[:, 1]].all())

    def plan_to(self, goal_W: np.ndarray) -> GoalField:
        """Dijkstra from the free cell nearest to goal_W (2,) over the whole free grid."""
        goal_cell = self.nearest_free(goal_W)
        dist, pred = scipy.sparse.csgraph.dijkstra(self._graph, directed=False, indices=goal_cell, return_predecessors=True)
        return GoalField(self, np.asarray(goal_W, dtype=float), goal_cell, dist, pred)

    def _build_graph(self) -> scipy.sparse.csr_matrix:
        rows, cols = self.shape
        index = np.arange(rows * cols).reshape(self.shape)
        res = self.config.resolution_m
        src, dst, weight = [], [], []
        for di, dj in _HALF_NEIGHBOURS:
            i0, i1 = 0, rows - di
            j0, j1 = max(0, -dj), cols - max(0, dj)
            a = (slice(i0, i1), slice(j0, j1))
            b = (slice(i0 + di, i1 + di), slice(j0 + dj, j1 + dj))
            ok = self.free[a] & self.free[b]
            if di and dj:  # no diagonal step squeezing between two blocked cells
                ok &= self.free[i0 + di : i1 + di, j0:j1] & self.free[i0:i1, j0 + dj : j1 + dj]
            length = res * np.hypot(di, dj)
            src.append(index[a][ok])
            dst.append(index[b][ok])
            weight.append(length * 0.5 * (self.cell_cost[a][ok] + self.cell_cost[b][ok]))
        n = rows * cols
        return scipy.sparse.csr_matrix((np.concatenate(weight), (np.concatenate(src), np.concatenate(dst))), shape=(n, n))


class GoalField:
    """Cost-to-go and next-cell pointers towards one goal, for every free cell of a ``GridMap``."""

    def __init__(self, grid: GridMap, goal_W: np.ndarray, goal_cell: int, cost: np.ndarray, predecessor: np.ndarray):
        self.grid = grid
        self.goal_W = goal_W
        """Goal in W, m."""
        self.goal_cell = goal_cell
        self.cost = cost
        """(rows*cols,) weighted cost-to-go per flat cell (inf where unreachable), m-equivalent."""
        self._next = predecessor
        """Predecessor in the tree rooted at the goal = next cell towards the goal; negative at the root/unreached."""

    def start_cell(self, p_W: np.ndarray) -> int:
        """The cell a path from p_W starts in: its own if free and connected, else the nearest free connected one."""
        i, j = self.grid.cell_of(p_W)
        flat = i * self.grid.shape[1] + j
        if self.grid.free[i, j] and np.isfinite(self.cost[flat]):
            return flat
        reachable = np.flatnonzero(np.isfinite(self.cost))
        return int(reachable[np.argmin(np.linalg.norm(self.grid.centre_of(reachable) - np.asarray(p_W), axis=1))])

    def path_from(self, p_W: np.ndarray, max_length_m: float = np.inf) -> np.ndarray:
        """Cell centres (K, 2) in W from the start cell of p_W towards the goal, m; the goal itself ends a full path.

        Stops once the path is ``max_length_m`` long (measured along the cells).
        """
        flat = self.start_cell(p_W)
        cells = [flat]
        length = 0.0
        res = self.grid.config.resolution_m
        while self._next[flat] >= 0 and length < max_length_m:
            nxt = int(self._next[flat])
            length += res * (1.0 if abs(nxt - flat) in (1, self.grid.shape[1]) else np.sqrt(2.0))
            cells.append(nxt)
            flat = nxt
        path = self.grid.centre_of(np.asarray(cells))
        if flat == self.goal_cell:
            path = np.vstack([path, self.goal_W])
        return path

    def geodesic_distance(self, p_W: np.ndarray) -> float:
        """Unweighted length of the path from p_W to the goal (plus the straight step onto the path), m."""
        path = self.path_from(p_W)
        steps = np.linalg.norm(np.diff(np.vstack([np.asarray(p_W, dtype=float), path]), axis=0), axis=1)
        return float(steps.sum())
