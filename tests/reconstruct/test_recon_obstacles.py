"""Walls, footprints and free space from synthetic points sampled on known surfaces (W, m)."""

from types import SimpleNamespace

import numpy as np
import pytest

from reconstruct.config import ObstaclesConfig
from reconstruct.errors import ReconstructionError
from reconstruct.evaluate import polygon_iou
from reconstruct.obstacles import main
from reconstruct.obstacles.footprints import fit_footprint, split_convex
from reconstruct.obstacles.grid import Grid, signed_area
from reconstruct.obstacles.sparse_geometry import build_geometry
from reconstruct.obstacles.walls import Wall, join_walls, wall_loop


def box_corners(center, size, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * np.asarray(size) / 2
    return local @ np.array([[c, s], [-s, c]]) + center


def sample_prism(rng, poly, height, n):
    """Points on the side faces and the top of a convex prism."""
    edges = np.roll(poly, -1, axis=0) - poly
    lengths = np.linalg.norm(edges, axis=1)
    k = rng.choice(len(poly), size=n, p=lengths / lengths.sum())
    t = rng.random(n)[:, None]
    sides = np.column_stack([poly[k] + t * edges[k], rng.uniform(0, height, n)])
    w = rng.dirichlet(np.ones(len(poly)), size=n // 2)
    top = np.column_stack([w @ poly, np.full(n // 2, height)])
    return np.vstack([sides, top])


def disc(center, r, n=48):
    t = np.arange(n) * 2 * np.pi / n
    return np.asarray(center) + r * np.column_stack([np.cos(t), np.sin(t)])


@pytest.fixture(scope="module")
def room():
    rng = np.random.default_rng(0)
    hx, hy = 3.0, 2.5
    floor = np.column_stack([rng.uniform(-hx, hx, 6000), rng.uniform(-hy, hy, 6000), rng.normal(0, 0.005, 6000)])
    walls = []
    for axis, value in ((0, hx), (0, -hx), (1, hy), (1, -hy)):
        other = rng.uniform(-hy if axis == 0 else -hx, hy if axis == 0 else hx, 2500)
        xy = np.column_stack([np.full(2500, value), other]) if axis == 0 else np.column_stack([other, np.full(2500, value)])
        walls.append(np.column_stack([xy, rng.uniform(0, 2.4, 2500)]))
    truth = {
        "box": (box_corners((0.8, 0.5), (0.6, 0.4), 0.3), 0.8),
        "drum": (disc((-0.7, 0.6), 0.25), 1.0),
        "ell_a": (box_corners((0.0, -1.2), (1.2, 0.3), 0.0), 0.6),
        "ell_b": (box_corners((0.45, -0.75), (0.3, 0.6), 0.0), 0.6),
    }
    objects = [sample_prism(rng, poly, h, 1500) for poly, h in truth.values()]
    noise = np.column_stack([rng.uniform(-hx, hx, 30), rng.uniform(-hy, hy, 30), rng.uniform(0.1, 2, 30)])
    a = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    centers = np.column_stack([2.2 * np.cos(a), 1.8 * np.sin(a), np.full(40, 1.4)])
    points = np.vstack([floor, *walls, *objects, noise])
    # Each point seen from 3 random cameras (the free-space carving needs viewing rays; occlusion is left out:
    # every obstacle here is sampled all round, so its footprint needs no completion).
    observers = rng.integers(0, len(centers), (len(points), 3))
    observations = [(np.zeros((0, 2)), np.flatnonzero((observers == i).any(axis=1))) for i in range(len(centers))]
    model = SimpleNamespace(points=points, centers=centers, observations=observations, track_lengths=np.full(len(points), 5), errors=np.full(len(points), 0.3))
    return truth, model


def test_obstacles_walls_and_free_space(room):
    truth, model = room
    geometry, free = build_geometry(ObstaclesConfig(), model)
    footprints = [np.asarray(ob["footprint"]) for ob in geometry["obstacles"]]
    for name in ("box", "drum"):
        best = max(polygon_iou(fp, truth[name][0]) for fp in footprints)
        assert best > 0.8, name
    ell = [fp for fp in footprints if np.linalg.norm(fp.mean(axis=0) - [0.2, -1.0]) < 0.8]
    assert len(ell) >= 2  # the L was cut into convex parts
    shapes = {ob["shape"] for ob in geometry["obstacles"]}
    assert {"box", "cylinder"} <= shapes
    heights = sorted(round(ob["height"], 1) for ob in geometry["obstacles"])
    assert heights[-1] == pytest.approx(1.0, abs=0.05)
    assert len(geometry["walls"]) == 4
    corners = np.array([w["p1"] for w in geometry["walls"]] + [w["p2"] for w in geometry["walls"]])
    for corner in ([3, 2.5], [-3, 2.5], [3, -2.5], [-3, -2.5]):
        assert np.linalg.norm(corners - corner, axis=1).min() < 0.05
    boundary = np.asarray(geometry["boundary"])
    assert signed_area(boundary) > 0  # counter-clockwise
    assert polygon_iou(boundary, box_corners((0, 0), (6, 5), 0)) > 0.97  # the walls close the room
    obstacle_area = sum(signed_area(fp) for fp in footprints)
    assert geometry["free_area_m2"] == pytest.approx(signed_area(boundary) - obstacle_area, rel=0.05)
    assert free.sum() * 0.05**2 == pytest.approx(geometry["free_area_m2"])


def test_a_model_with_no_floor_points_is_refused_with_the_reason(room):
    """A broken SfM model whose fitted floor holds no points (a folded model; family room 1 on a bad day) ends in a
    ReconstructionError that names the cause and the remedy, not an IndexError from inside numpy."""
    _, model = room
    lifted = SimpleNamespace(**{**vars(model), "points": model.points + [0.0, 0.0, 0.5]})  # nothing within 0.1 m of z = 0
    with pytest.raises(ReconstructionError, match="points lie on the fitted floor.*film slowly with the floor in view"):
        build_geometry(ObstaclesConfig(), lifted)


def test_stage_skips_when_output_exists_from_this_stage_version_and_config(tmp_path):
    import json
    from dataclasses import asdict

    from reconstruct.obstacles import STAGE_VERSION

    conf = ObstaclesConfig(source="sparse")  # the dense source also keys on the dense stage's output (test_dense_stage_reuse)
    made_by = {"stage_version": STAGE_VERSION, "config": json.loads(json.dumps(asdict(conf))), "align": None}  # no align.json: made by none
    (tmp_path / "geometry.json").write_text(json.dumps({"made_by": made_by}))
    (tmp_path / "free_space.png").write_bytes(b"")
    # Complete output: the stage returns without reading its (here missing) inputs.
    assert main(conf, tmp_path / "no_sfm", tmp_path / "no_align.json", tmp_path) == tmp_path / "geometry.json"
    # Output of an older stage version or another config is recomputed (here: the missing inputs are read and fail).
    for stale in ({}, {"made_by": {**made_by, "stage_version": STAGE_VERSION - 1}}):
        (tmp_path / "geometry.json").write_text(json.dumps(stale))
        with pytest.raises(FileNotFoundError):
            main(conf, tmp_path / "no_sfm", tmp_path / "no_align.json", tmp_path)
    (tmp_path / "geometry.json").write_text(json.dumps({"made_by": made_by}))
    with pytest.raises(FileNotFoundError):
        main(ObstaclesConfig(source="sparse", min_area_m2=0.05), tmp_path / "no_sfm", tmp_path / "no_align.json", tmp_path)
    # An align stage rerun (its own made_by changed) recomputes the obstacles made from the old one.
    (tmp_path / "align.json").write_text(json.dumps({"made_by": {"stage_version": 1}}))
    with pytest.raises(FileNotFoundError):
        main(conf, tmp_path / "no_sfm", tmp_path / "align.json", tmp_path)


def test_fit_footprint_shapes():
    rng = np.random.default_rng(1)
    box = box_corners((1.0, 2.0), (0.8, 0.3), 0.5)
    pts = sample_prism(rng, box, 1.0, 2000)[:, :2]
    fp = fit_footprint(pts, 1.0)
    assert fp.shape == "box" and fp.size[0] * fp.size[1] == pytest.approx(0.24, rel=0.05)
    assert polygon_iou(fp.polygon, box) > 0.95
    circle = disc((0.0, 0.0), 0.3, 200)
    fp = fit_footprint(circle, 0.5)
    assert fp.shape == "cylinder" and fp.radius == pytest.approx(0.3, rel=0.02)
    tri = np.array([[0, 0], [1, 0], [0, 1.0]])
    fp = fit_footprint(np.vstack([tri, tri.mean(axis=0)]), 0.5)
    assert fp.shape == "prism" and signed_area(fp.polygon) == pytest.approx(0.5)


def test_split_convex_cuts_an_l_shape_into_convex_parts():
    mask = np.zeros((40, 40), bool)
    mask[5:35, 5:12] = True
    mask[28:35, 5:35] = True
    parts = split_convex(mask)
    assert len(parts) >= 2
    assert np.array_equal(np.logical_or.reduce(parts), mask)
    assert sum(p.sum() for p in parts) == mask.sum()  # a partition


def test_join_walls_moves_ends_to_the_corner():
    walls = [Wall((-2.0, 1.0), (1.7, 1.0), (0.0, -1.0), 2.4, 100), Wall((2.0, 0.7), (2.0, -2.0), (-1.0, 0.0), 2.4, 100)]
    joined = join_walls(walls)
    assert joined[0].p2 == pytest.approx((2.0, 1.0)) and joined[1].p1 == pytest.approx((2.0, 1.0))
    assert joined[0].p1 == walls[0].p1 and joined[1].p2 == walls[1].p2


def test_wall_loop_closes_only_when_every_end_meets_another():
    square = [((0, 0), (4, 0)), ((4, 0), (4, 3)), ((0, 3), (4, 3)), ((0, 3), (0, 0))]  # one wall stored backwards
    walls = [Wall(a, b, (0.0, 0.0), 2.4, 100) for a, b in square]
    loop = wall_loop(walls)
    assert loop is not None and signed_area(loop) == pytest.approx(12.0)
    assert wall_loop(walls[:3]) is None
    assert wall_loop(walls[:3] + [Wall((0, 3), (0, 0.5), (0.0, 0.0), 2.4, 100)]) is None  # a gap at a corner


def test_grid_rasterize_and_contour_round_trip():
    grid = Grid(-1.0, -1.0, 0.02, (100, 150))
    poly = box_corners((0.5, 0.0), (1.2, 0.8), 0.2)
    mask = grid.rasterize(poly)
    assert mask.sum() * 0.02**2 == pytest.approx(0.96, rel=0.05)
    assert polygon_iou(grid.contour_polygon(mask), poly) > 0.95


def test_convex_parts_cuts_an_l_shaped_desk_but_not_a_ragged_small_column():
    from reconstruct.obstacles.footprints import _solidity, convex_parts

    desk = np.zeros((40, 40), bool)
    desk[5:11, 5:35] = True  # a 1.5 x 0.3 m arm (5 cm cells)
    desk[5:35, 5:11] = True  # and a second one: an L
    parts = convex_parts(desk, 0.05, 0.8)
    assert len(parts) == 2 and all(_solidity(p) > 0.9 for p in parts) and np.array_equal(np.logical_or(*parts), desk)
    column = np.zeros((20, 20), bool)
    column[5:13, 5:13] = True  # 0.4 x 0.4 m
    column[5:10, 8:13] = False  # a notch where no face was seen: solidity 0.76
    assert _solidity(column) < 0.8 and len(convex_parts(column, 0.05, 0.0)) == 2  # the cut rule alone cuts it
    (one,) = convex_parts(column, 0.05, 0.8)
    assert np.array_equal(one, column)
