"""Fusion into occupied / free / unknown voxels and the footprints, shares and gates built on it (W, m).

Hand-built scenes with exact depth maps: a box on a floor inside four walls, ray cast
analytically from a few cameras. Seen from one side, its front face is occupied, the space
between the cameras and the face is free, and behind the face it is unknown. A box lower than
the cameras shows its top, which bounds its footprint. A box taller than the cameras (a shelf)
shows only its face: its footprint is completed behind the face only as far as ``max_fill_m``,
and marked so, and the observed-share gate refuses the twin and names it. Seen from all round,
the box is closed and the gate passes.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from reconstruct import fusion
from reconstruct.config import FusionConfig, ObstaclesConfig, QualityConfig
from reconstruct.dense import DepthFrames
from reconstruct.evaluate import polygon_iou
from reconstruct.obstacles.dense_geometry import build_geometry_dense
from reconstruct.quality import observed_checks

BOX_LO, BOX_HI = np.array([1.8, -0.3, 0.0]), np.array([2.2, 0.3, 0.8])
ROOM = 4.0
"""Walls at x, y = +-ROOM, 2.4 m high."""
W, H, F = 160, 120, 120.0
K = np.array([[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1.0]])


def slab_hit(origin, dirs, lo, hi):
    """Ray parameter of the first hit of rays (M, 3) from ``origin`` with the box [lo, hi] (inf where missed)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - origin) / dirs, (hi - origin) / dirs
    near = np.nanmax(np.minimum(t1, t2), axis=1)
    far = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((far >= near) & (far > 0), np.maximum(near, 0), np.inf)


def cast(X_WC, boxes):
    """Depth (H, W; along +z_C, m) of the floor (z = 0), walls and ``boxes`` [(lo, hi)] seen by a pinhole camera at X_WC."""
    v, u = np.indices((H, W))
    rays_C = np.column_stack([(u.ravel() - K[0, 2]) / F, (v.ravel() - K[1, 2]) / F, np.ones(u.size)])
    dirs = rays_C @ X_WC[:3, :3].T
    o = X_WC[:3, 3]
    t = np.full(len(dirs), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dirs[:, 2] < 0, -o[2] / dirs[:, 2], np.inf)
        for axis in (0, 1):
            for side in (-ROOM, ROOM):
                tw = (side - o[axis]) / dirs[:, axis]
                z = o[2] + tw * dirs[:, 2]
                t = np.where((tw > 0) & (z < 2.4) & (z > 0), np.minimum(t, tw), t)
    t = np.minimum(t, t_floor)
    for lo, hi in boxes:
        t = np.minimum(t, slab_hit(o, dirs, lo, hi))
    return np.where(np.isfinite(t), t, 0.0).reshape(H, W)  # rays_C has z = 1: t is the depth


def look(p, target):
    from teacher_drake.world.render import look_at

    return look_at(np.asarray(p, float), np.asarray(target, float))


def scene(cameras, box_hi=BOX_HI):
    """DepthFrames of the box room from camera poses X_WC (N, 4, 4), and a sparse model of its floor for the grid bounds."""
    depth = np.stack([cast(X, [(BOX_LO, box_hi)]) for X in cameras]).astype(np.float32)
    cam_from_world = np.stack([np.hstack([X[:3, :3].T, (-X[:3, :3].T @ X[:3, 3])[:, None]]) for X in cameras])
    frames = DepthFrames(tuple(f"f{k}" for k in range(len(cameras))), K, cam_from_world, depth, np.ones_like(depth, np.float16))
    rng = np.random.default_rng(0)
    floor = np.column_stack([rng.uniform(-ROOM, ROOM, (2000, 2)), np.zeros(2000)])
    model = SimpleNamespace(points=floor, centers=np.stack([X[:3, 3] for X in cameras]), cam_from_world=cam_from_world)
    return frames, model


def one_sided_cameras():
    """Six cameras on x = 0 (1.4 m high), |y| <= 0.25 m, looking at the box's -x face (never at its sides)."""
    return np.stack([look([0.0, y, 1.4], [2.0, 0.4 * y, 0.3]) for y in np.linspace(-0.25, 0.25, 6)])


def all_round_cameras():
    a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    return np.stack([look([2.0 + 1.6 * np.cos(t), 1.6 * np.sin(t), 1.4], [2.0, 0.0, 0.3]) for t in a])


def fused_one_sided(conf=FusionConfig()):
    frames, model = scene(one_sided_cameras())
    grid = fusion.grid_around(np.array([-ROOM - 0.5, -ROOM - 0.5]), np.array([ROOM + 0.5, ROOM + 0.5]), conf)
    return fusion.fuse(frames, grid, conf), grid


def state_at(fused, grid, p):
    ijk, inside = grid.index(np.atleast_2d(p))
    assert inside.all()
    return fused.state[tuple(ijk.T)]


def test_a_box_seen_from_one_side_has_an_occupied_front_free_space_before_it_and_an_unknown_back():
    fused, grid = fused_one_sided()
    y = np.linspace(-0.2, 0.2, 5)
    front = np.column_stack([np.full(5, BOX_LO[0] + 0.01), y, np.full(5, 0.4)])
    assert (state_at(fused, grid, front) == fusion.OCCUPIED).all()
    before = np.column_stack([np.full(5, 1.2), y, np.full(5, 0.4)])
    assert (state_at(fused, grid, before) == fusion.FREE).all()
    inside_and_behind = np.column_stack([np.repeat([1.95, 2.1, 2.3], 5), np.tile(y, 3), np.full(15, 0.4)])
    assert (state_at(fused, grid, inside_and_behind) == fusion.UNKNOWN).all()
    # Above the box the rays to the far floor carve free space; the near part of its top is occupied (farther back,
    # the rays that graze the top on their way to the floor beyond outvote its hits in the voxel layer it lies in).
    assert state_at(fused, grid, [2.0, 0.0, 1.2])[0] == fusion.FREE
    top = np.column_stack([np.full(3, 1.85), [-0.2, 0.0, 0.2], np.full(3, BOX_HI[2] + 0.01)])
    assert (state_at(fused, grid, top) == fusion.OCCUPIED).all()


def test_classify_votes_hits_against_passes():
    """Per voxel by hand (min_hits 5, a pass weighs free_weight / hit_weight = 2 hits): passes only -> free; a few hits
    and no pass -> unknown (seen, not enough to say); many hits -> occupied; many hits that rays kept crossing (a
    floater, or a fattened edge other views see through) -> free; nothing -> unknown."""
    conf = FusionConfig()
    assert (conf.min_hits, conf.free_weight / conf.hit_weight) == (5, 2.0)
    fused = fusion.empty(fusion.VoxelGrid(0.0, 0.0, 0.0, 0.05, (5, 1, 1)))
    fused.hits[:, 0, 0] = [0, 2, 10, 10, 0]
    fused.passes[:, 0, 0] = [3, 0, 4, 40, 0]
    state = fusion.classify(fused, conf)[:, 0, 0]
    assert state.tolist() == [fusion.FREE, fusion.UNKNOWN, fusion.OCCUPIED, fusion.FREE, fusion.UNKNOWN]


def test_hits_keep_their_sub_voxel_position():
    fused, _ = fused_one_sided()
    points, view, _ = fused.surface_points()
    face = (np.abs(points[:, 0] - BOX_LO[0]) < 0.05) & (np.abs(points[:, 1]) < 0.25) & (points[:, 2] > 0.1) & (points[:, 2] < 0.7)
    assert face.sum() > 20
    assert np.abs(points[face, 0] - BOX_LO[0]).max() < 0.01
    assert (view[face, 0] > 0.7).all()  # seen from -x: the cameras looked along +x


def test_the_carving_kernel_matches_its_numpy_reference():
    rng = np.random.default_rng(1)
    grid = fusion.VoxelGrid(-1.0, -1.0, -0.1, 0.05, (40, 40, 30))
    start = rng.uniform([-1, -1, 0], [1, 1, 1.4], (300, 3))
    end = rng.uniform([-1.2, -1.2, -0.2], [1.2, 1.2, 1.6], (300, 3))
    fast, slow = np.zeros(grid.shape, np.int32), np.zeros(grid.shape, np.int32)
    fusion._carve(fast, np.array([grid.x0, grid.y0, grid.z0]), start, end, grid.voxel)
    fusion.carve_reference(slow, grid, start, end)
    np.testing.assert_array_equal(fast, slow)
    assert slow.sum() > 1000


BOX = np.array([BOX_LO[:2], [BOX_HI[0], BOX_LO[1]], BOX_HI[:2], [BOX_LO[0], BOX_HI[1]]])


def test_a_low_box_seen_from_one_side_is_bounded_by_its_top():
    frames, model = scene(one_sided_cameras())
    geometry, _ = build_geometry_dense(ObstaclesConfig(), FusionConfig(), model, frames)
    assert len(geometry["obstacles"]) == 1
    ob = geometry["obstacles"][0]
    assert polygon_iou(np.asarray(ob["footprint"]), BOX) > 0.85
    assert ob["height"] == pytest.approx(BOX_HI[2], abs=0.05)
    assert not ob["back_inferred"] and ob["top_seen"]


def test_a_shelf_seen_from_one_side_is_completed_behind_its_face_marked_and_refused_by_the_gate():
    shelf_hi = np.array([BOX_HI[0], BOX_HI[1], 1.6])
    frames, model = scene(one_sided_cameras(), shelf_hi)
    geometry, free = build_geometry_dense(ObstaclesConfig(), FusionConfig(), model, frames)
    assert len(geometry["walls"]) >= 1  # the far wall (the cameras look along +x)
    assert len(geometry["obstacles"]) == 1, geometry["obstacles"]
    ob = geometry["obstacles"][0]
    fp = np.asarray(ob["footprint"])
    # The face was seen; the rest was swept into the unseen space behind it, and said so.
    assert ob["back_inferred"] and ob["inferred_area_m2"] > 0.05
    assert fp[:, 0].min() > BOX_LO[0] - 0.06 and fp[:, 0].max() >= BOX_HI[0] - 0.05
    # Nothing saw behind the faces, up to the wall: the fill goes as deep as it may (max_fill_m) and no further,
    # and covers the shelf (a safe over-approximation).
    from shapely.geometry import Polygon

    depth = ObstaclesConfig().max_fill_m
    assert BOX_LO[0] + depth - 0.05 <= fp[:, 0].max() <= BOX_HI[0] + depth + 0.06
    assert np.abs(fp[:, 1]).max() < BOX_HI[1] + 0.06
    assert Polygon(fp).intersection(Polygon(BOX)).area > 0.9 * Polygon(BOX).area
    assert ob["height"] > 1.3  # as high as the cameras saw it (their view ends below 1.4 m there)
    assert ob["observed_share"] < 0.5
    checks = {c.name: c for c in observed_checks(QualityConfig(), geometry)}
    gate = checks["observed_obstacle_surface"]
    assert not gate.passed and "walk around obstacle_0" in gate.remedy and "back was inferred" in gate.cause
    # Its top was above every view: the height is a lower bound, and the twin says so.
    assert not ob["top_seen"] and not checks["obstacle_tops_unseen"].passed and "obstacle_0 (seen up to" in checks["obstacle_tops_unseen"].cause
    # Most of its footprint is the fill behind its face: the inferred-area gate refuses it too, naming it.
    filled = checks["obstacle_inferred_area"]
    assert not filled.passed and filled.value > 0.5 and "obstacle_0" in filled.cause and filled.remedy.startswith("walk around obstacle_0")


def test_a_box_seen_from_all_round_is_closed_observed_and_passes_the_gate():
    frames, model = scene(all_round_cameras())
    geometry, _ = build_geometry_dense(ObstaclesConfig(), FusionConfig(), model, frames)
    assert len(geometry["obstacles"]) == 1
    ob = geometry["obstacles"][0]
    assert polygon_iou(np.asarray(ob["footprint"]), BOX) > 0.85
    assert not ob["back_inferred"] and ob["observed_share"] > 0.9
    checks = {c.name: c for c in observed_checks(QualityConfig(), geometry)}
    assert checks["observed_obstacle_surface"].passed and checks["obstacle_tops_unseen"].passed and ob["top_seen"]
    assert checks["obstacle_inferred_area"].passed and checks["obstacle_inferred_area"].value < 0.1


def test_the_observed_share_gates_name_the_worst_obstacle_and_trip_at_their_thresholds():
    conf = QualityConfig()
    square = [[0, 0], [1, 0], [1, 0.5], [0, 0.5]]
    shelf = [[3, 1], [4.6, 1], [4.6, 1.45], [3, 1.45]]
    geometry = {"observed": {"boundary_share": 0.9},
                "obstacles": [{"footprint": square, "height": 0.8, "observed_share": 0.9, "back_inferred": False},
                              {"footprint": shelf, "height": 1.6, "observed_share": 0.3, "back_inferred": True}]}
    checks = {c.name: c for c in observed_checks(conf, geometry)}
    assert checks["observed_boundary_share"].passed
    gate = checks["observed_obstacle_surface"]
    assert not gate.passed and gate.value == 0.3
    assert "obstacle_1 (1.60 x 0.45 m, 1.60 m tall" in gate.cause and gate.remedy.startswith("walk around obstacle_1")
    geometry["obstacles"][1]["observed_share"] = conf.min_observed_obstacle_share
    geometry["observed"]["boundary_share"] = conf.min_observed_boundary_share - 0.01
    checks = {c.name: c for c in observed_checks(conf, geometry)}
    assert checks["observed_obstacle_surface"].passed and not checks["observed_boundary_share"].passed


def test_the_inferred_area_gate_takes_the_most_filled_in_obstacle_and_trips_above_its_threshold():
    conf = QualityConfig()
    square = [[0, 0], [1, 0], [1, 0.5], [0, 0.5]]
    seen = {"footprint": square, "height": 0.8, "observed_share": 0.9, "back_inferred": False,
            "inferred_area_m2": 0.0, "observed_area_m2": 0.4, "enclosed_area_m2": 0.1}
    drum = {"footprint": [[3, 1], [3.8, 1], [3.8, 1.6], [3, 1.6]], "height": 0.6, "observed_share": 0.65, "back_inferred": True,
            "inferred_area_m2": 0.22, "observed_area_m2": 0.09, "enclosed_area_m2": 0.0}
    geometry = {"observed": {"boundary_share": 0.9}, "obstacles": [seen, drum]}
    gate = {c.name: c for c in observed_checks(conf, geometry)}["obstacle_inferred_area"]
    assert not gate.passed and gate.value == pytest.approx(0.22 / 0.31)
    assert "obstacle_1 (0.80 x 0.60 m" in gate.cause and "71 % of its footprint" in gate.cause and gate.remedy.startswith("walk around obstacle_1")
    drum["observed_area_m2"] = 0.22  # half filled in: at the threshold, passes
    assert {c.name: c for c in observed_checks(conf, geometry)}["obstacle_inferred_area"].passed
    drum["observed_area_m2"] = 0.21
    assert not {c.name: c for c in observed_checks(conf, geometry)}["obstacle_inferred_area"].passed


def test_a_drum_seen_along_an_arc_gives_its_disc_and_faces_give_none():
    from reconstruct.obstacles.footprints import arc_disc

    rng = np.random.default_rng(2)
    a = rng.uniform(np.pi / 2, 3 * np.pi / 2, 400)  # the half facing -x
    z = rng.uniform(0.1, 1.0, 400)
    drum = np.column_stack([1.0 + 0.3 * np.cos(a), 0.5 + 0.3 * np.sin(a), z]) + rng.normal(0, 0.005, (400, 3)) * [1, 1, 0]
    (cx, cy), r, span = arc_disc(drum, ObstaclesConfig())
    assert (cx, cy, r) == (pytest.approx(1.0, abs=0.01), pytest.approx(0.5, abs=0.01), pytest.approx(0.3, abs=0.01))
    assert 170 < span < 186
    face = np.column_stack([np.full(400, 1.0), rng.uniform(-0.3, 0.3, 400), z]) + rng.normal(0, 0.005, (400, 3)) * [1, 1, 0]
    corner = np.vstack([face[:200], np.column_stack([rng.uniform(1.0, 1.5, 200), np.full(200, -0.3), z[:200]])])
    assert arc_disc(face, ObstaclesConfig()) is None and arc_disc(corner, ObstaclesConfig()) is None


def test_a_wall_beyond_the_sparse_floor_points_is_inside_the_grid_and_found():
    """The sparse floor stops 2 m short of the far wall (x = 4; a wall seen at grazing angles has few floor points
    before it): the grid still reaches it through the dense depth, and the wall is found there."""
    frames, model = scene(one_sided_cameras())
    model.points = model.points[model.points[:, 0] < 2.0]
    geometry, _ = build_geometry_dense(ObstaclesConfig(), FusionConfig(), model, frames)
    far = [w for w in geometry["walls"] if abs(w["normal"][0]) > 0.98 and abs(w["p1"][0] - ROOM) < 0.1 and abs(w["p2"][0] - ROOM) < 0.1]
    assert len(far) == 1, geometry["walls"]


def test_an_obstacle_in_view_in_too_few_frames_is_refused_by_the_gate_and_named():
    """Six frames see the box (one side), twelve see it from all round: the gate needs ten (QualityConfig)."""
    conf = QualityConfig()
    frames, model = scene(one_sided_cameras())
    geometry, _ = build_geometry_dense(ObstaclesConfig(), FusionConfig(), model, frames)
    assert geometry["obstacles"][0]["frames_in_view"] == 6
    gate = {c.name: c for c in observed_checks(conf, geometry)}["obstacle_frames_in_view"]
    assert not gate.passed and gate.value == 6 and "obstacle_0" in gate.cause and "in only 6 frames" in gate.cause
    assert "walk past obstacle_0" in gate.remedy
    frames, model = scene(all_round_cameras())
    geometry, _ = build_geometry_dense(ObstaclesConfig(), FusionConfig(), model, frames)
    assert geometry["obstacles"][0]["frames_in_view"] == 12
    assert {c.name: c for c in observed_checks(conf, geometry)}["obstacle_frames_in_view"].passed


def test_frames_in_view_counts_the_frames_that_image_the_centre_within_reach():
    from reconstruct.obstacles.measures import frames_in_view

    cameras = np.stack([look([0.0, 0.0, 1.4], [2.0, 0.0, 0.4]),  # looking at it, 2 m away
                        look([0.0, 0.0, 1.4], [-2.0, 0.0, 0.4]),  # looking away
                        look([0.0, 0.0, 1.4], [2.0, 3.0, 0.4]),  # the box 56 deg off the axis: outside the 67 deg-wide view
                        look([-5.0, 0.0, 1.4], [2.0, 0.0, 0.4])])  # looking at it from 7 m
    frames, _ = scene(cameras)
    size = frames.depth.shape[:0:-1]
    assert frames_in_view(frames.cam_from_world, frames.K, size, BOX, 0.8, 6.0) == 1
    assert frames_in_view(frames.cam_from_world, frames.K, size, BOX, 0.8, 8.0) == 2


def with_stray_hits(frames: DepthFrames, strays: np.ndarray) -> DepthFrames:
    """``frames`` with every camera that sees a point of ``strays`` (S, 3) unoccluded reporting it in a 3 x 3 pixel block
    (depth bled from the floor onto a face's edge, seen alike from several views, so fusion makes it occupied)."""
    depth = frames.depth.copy()
    for i in range(len(frames.names)):
        p = strays @ frames.cam_from_world[i, :, :3].T + frames.cam_from_world[i, :, 3]
        for x, y, z in p[p[:, 2] > 0]:
            u, v = int(round(K[0, 0] * x / z + K[0, 2])), int(round(K[1, 1] * y / z + K[1, 2]))
            if 1 <= u < W - 1 and 1 <= v < H - 1 and depth[i, v, u] > z:
                depth[i, v - 1:v + 2, u - 1:u + 2] = z
    return DepthFrames(frames.names, frames.K, frames.cam_from_world, depth, frames.score)


def test_a_stray_hit_at_the_foot_of_a_box_does_not_pull_its_dense_footprint_out():
    """The box seen from all round, with a stray surface hit 10 cm beyond its +x face, 15 cm up: alone in its voxel
    column, it is dropped before the footprint is fitted (ObstaclesConfig.dense_min_column_voxels = 2); counted, as
    with 1, it pulls the hull out to it. (The box the faces lie on, choose_box, spans the points' 2nd to 98th
    percentile and would pass over it too, so the hull is checked with the box never chosen.)"""
    from dataclasses import replace

    frames, model = scene(all_round_cameras())
    frames = with_stray_hits(frames, np.array([[BOX_HI[0] + 0.10, 0.0, 0.15]]))
    hull_only = replace(ObstaclesConfig(), dense_box_max_free_share=-1.0)
    for conf in (ObstaclesConfig(), hull_only):
        geometry, _ = build_geometry_dense(conf, FusionConfig(), model, frames)
        (ob,) = geometry["obstacles"]
        fp = np.asarray(ob["footprint"])
        assert polygon_iou(fp, BOX) > 0.97 and fp[:, 0].max() < BOX_HI[0] + 0.03
    geometry, _ = build_geometry_dense(replace(hull_only, dense_min_column_voxels=1), FusionConfig(), model, frames)
    (ob,) = geometry["obstacles"]
    assert np.asarray(ob["footprint"])[:, 0].max() > BOX_HI[0] + 0.08  # the stray is in the fused grid


def test_a_box_seen_round_through_noisy_depth_gets_its_sides_on_its_faces():
    """The box seen from all round through depth with 2 % noise (about 4 cm at its faces): its fused surface spreads
    across each face, and the footprint's sides sit on the face points (fit_to_faces), not on their outermost: IoU
    0.92 here; the hull of the same points gives 0.84."""
    frames, model = scene(all_round_cameras())
    noisy = frames.depth * (1 + np.random.default_rng(0).normal(0, 0.02, frames.depth.shape)).astype(np.float32)
    geometry, _ = build_geometry_dense(ObstaclesConfig(), FusionConfig(), model, DepthFrames(frames.names, frames.K, frames.cam_from_world, noisy, frames.score))
    (ob,) = geometry["obstacles"]
    assert ob["shape"] == "box" and polygon_iou(np.asarray(ob["footprint"]), BOX) > 0.89


def test_a_tall_box_seen_only_at_one_corner_is_completed_as_a_box():
    """A 1.8 m box (its top above the 1.4 m cameras, never seen) walked past on its -x, -y corner only: its two seen
    faces form an L, whose hull would cut the unseen far corner off along the diagonal. Nobody saw that corner empty,
    so the footprint is the box the faces lie on (reconstruct.obstacles.faces.choose_box), its corner counted as inferred;
    with the box never chosen it is the hull."""
    from dataclasses import replace

    a = np.radians(np.linspace(200, 250, 8))
    cameras = np.stack([look([2.0 + 1.6 * np.cos(t), 1.6 * np.sin(t), 1.4], [2.0, 0.0, 0.6]) for t in a])
    frames, model = scene(cameras, box_hi=np.array([2.2, 0.3, 1.8]))
    geometry, _ = build_geometry_dense(ObstaclesConfig(), FusionConfig(), model, frames)
    (ob,) = geometry["obstacles"]
    assert ob["shape"] == "box" and polygon_iou(np.asarray(ob["footprint"]), BOX) > 0.85
    assert ob["inferred_area_m2"] > 0.02 and not ob["top_seen"]
    geometry, _ = build_geometry_dense(replace(ObstaclesConfig(), dense_box_max_free_share=-1.0), FusionConfig(), model, frames)
    (hull,) = geometry["obstacles"]
    assert hull["shape"] == "prism" and polygon_iou(np.asarray(hull["footprint"]), BOX) < polygon_iou(np.asarray(ob["footprint"]), BOX) - 0.15
