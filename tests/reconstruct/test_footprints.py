"""Free-space carving, one-sided footprints and the missed-obstacle gate on point clouds with known visibility (W, m).

The cameras walk a straight line at x = 0 (1.4 m high) and see a box at x = 1.8-2.2 only
from its -x side: its visible face, the front part of its top, and the floor wherever the box
does not occlude it. Each point is observed by the cameras whose line of sight to it does
not pass through the box, as a renderer would.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from reconstruct.config import ObstaclesConfig, QualityConfig
from reconstruct.evaluate import polygon_iou
from reconstruct.obstacles.completion import largest_view_gap_deg, viewing_directions
from reconstruct.obstacles.free_space import lowest_ray_heights
from reconstruct.obstacles.grid import Grid, convex_hull
from reconstruct.obstacles.sparse_geometry import build_geometry, find_obstacles
from reconstruct.quality import unexplained_check

BOX = np.array([[1.8, -0.3], [2.2, -0.3], [2.2, 0.3], [1.8, 0.3]])
BOX_H = 0.8


def occluded(camera, points, box=BOX, height=BOX_H):
    """(P,) whether the segment from ``camera`` (3,) to each point (P, 3) passes through the box (3 cm inside its faces)."""
    t = np.linspace(0.0, 0.97, 200)[None, :, None]
    samples = camera + t * (points[:, None, :] - camera)
    lo, hi = box.min(axis=0) + 0.03, box.max(axis=0) - 0.03
    inside = np.all((samples[..., :2] > lo) & (samples[..., :2] < hi), axis=-1) & (samples[..., 2] < height - 0.03)
    return inside.any(axis=1)


def model_of(points, centers):
    observations = []
    for c in centers:
        rows = np.flatnonzero(~occluded(c, points))
        observations.append((np.zeros((len(rows), 2)), rows))
    return SimpleNamespace(points=points, centers=centers, observations=observations,
                           track_lengths=np.full(len(points), 5), errors=np.full(len(points), 0.3))


@pytest.fixture(scope="module")
def one_sided():
    """The box seen from -x only (face and top), floor around it, cameras on x = 0."""
    rng = np.random.default_rng(0)
    centers = np.column_stack([np.zeros(12), np.linspace(-1.5, 1.5, 12), np.full(12, 1.4)])
    face = np.column_stack([np.full(300, 1.8), rng.uniform(-0.3, 0.3, 300), rng.uniform(0.1, BOX_H, 300)])
    top = np.column_stack([rng.uniform(1.8, 1.9, 60), rng.uniform(-0.3, 0.3, 60), np.full(60, BOX_H)])
    floor = np.column_stack([rng.uniform(-0.5, 4.0, 4000), rng.uniform(-2.0, 2.0, 4000), rng.normal(0, 0.003, 4000)])
    floor = floor[~np.all((floor[:, :2] > BOX.min(axis=0)) & (floor[:, :2] < BOX.max(axis=0)), axis=1)]
    points = np.vstack([face, top, floor])
    return model_of(points, centers), len(face) + len(top)


def test_lowest_ray_heights_follow_the_ray_down_to_the_point():
    grid = Grid(-0.5, -0.5, 0.05, (20, 60))
    lowest = lowest_ray_heights(grid, np.array([[0.0, 0.0, 1.4]]), np.array([[2.0, 0.0, 0.0]]), [(None, np.array([0]))], stop_m=0.15, floor_height_m=0.1)
    row = grid.cells(np.array([[0.0, 0.0]]))[0][0]
    for x in (0.5, 1.0, 1.5, 1.95):
        col = grid.cells(np.array([[x, 0.0]]))[1][0]
        assert lowest[row, col] == pytest.approx(1.4 * (1 - x / 2.0), abs=0.05)  # a floor point's ray reaches the floor
    assert np.isinf(lowest[grid.cells(np.array([[1.0, 0.4]]))]).all()  # off the ray: never seen
    # A point above the floor: the last stop_m of its ray is left out, so its own cell is not carved.
    above = lowest_ray_heights(grid, np.array([[0.0, 0.0, 1.4]]), np.array([[2.0, 0.0, 0.5]]), [(None, np.array([0]))], stop_m=0.15, floor_height_m=0.1)
    assert np.isinf(above[grid.cells(np.array([[2.0, 0.0]]))]).all()


def test_a_box_seen_from_one_side_is_completed_behind_its_face(one_sided):
    model, n_box = one_sided
    conf = ObstaclesConfig()
    grid = Grid(-1.0, -2.5, conf.cell_m, (100, 110))
    lowest = lowest_ray_heights(grid, model.centers, model.points, model.observations, conf.ray_stop_m, conf.min_height_m)
    view = viewing_directions(model.centers, model.points, model.observations)
    box_points = model.points[:n_box]
    assert largest_view_gap_deg(view[:n_box]) > 180.0  # seen from one side
    # What the cameras saw alone (the face and the front of the top) covers a sliver of the box.
    assert polygon_iou(convex_hull(box_points[:, :2]), BOX) < 0.3
    footprints = find_obstacles(box_points, view[:n_box], lowest, np.ones(grid.shape, bool), grid, conf)
    assert len(footprints) == 1 and footprints[0].one_sided
    fp = footprints[0].polygon
    assert polygon_iou(fp, BOX) >= 0.5
    # The unseen back is covered (a safe over-approximation), the seen floor in front and beside it is not.
    assert fp[:, 0].max() >= 2.15 and fp[:, 0].min() >= 1.75
    assert np.abs(fp[:, 1]).max() <= 0.4


def test_the_missed_obstacle_gate_trips_when_an_obstacle_is_dropped_and_passes_when_it_is_built(one_sided):
    model, n_box = one_sided
    qconf = QualityConfig()
    geometry, _ = build_geometry(ObstaclesConfig(), model)
    good = unexplained_check(qconf, geometry["coverage"])
    assert geometry["coverage"]["obstacle_points"] >= n_box * 0.9 and good.passed, good
    # Blobs need 10x more points than the box has: the box is seen but dropped, and the gate names it.
    geometry, _ = build_geometry(ObstaclesConfig(min_cluster_points=10 * n_box), model)
    assert geometry["obstacles"] == []
    missed = unexplained_check(qconf, geometry["coverage"])
    assert not missed.passed and missed.value > 0.9
    assert "not reconstructed" in missed.cause and missed.remedy
