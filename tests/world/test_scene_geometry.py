"""Exact footprint queries: known geometry of a hand-built scene, and agreement with Drake's SceneGraph."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_drake.world.drake_scene import DrakeScene
from teacher_drake.world.scene import Obstacle, Scene
from teacher_drake.world.scene_geometry import Footprints, is_convex_ccw, points_in_polygon

# A 10 m x 10 m room: a wall 4 m east (its face at x = 3.9), a disc of radius 0.5 at (0, 2),
# a triangle south-east. The robot sits at the origin.
SCENE = Scene(
    name="hand",
    boundary=((-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)),
    obstacles=(
        Obstacle("wall", "box", 2.0, center=(4.0, 0.0), size=(0.2, 6.0)),
        Obstacle("pole", "cylinder", 1.0, center=(0.0, 2.0), radius=0.5),
        Obstacle("tri", "prism", 0.8, vertices=((2.0, -2.0), (3.0, -2.0), (2.5, -1.0))),
        Obstacle("turned", "box", 1.0, center=(-3.0, 0.0), size=(1.0, 1.0), yaw=np.pi / 4),
    ),
)
FP = Footprints.from_scene(SCENE)


def test_rays_hit_known_surfaces():
    angles = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2, np.arctan2(-1.5, 2.5)])
    r = FP.ray_ranges(np.zeros(2), angles, max_range=30.0)
    assert r[0] == pytest.approx(3.9)  # wall face
    assert r[1] == pytest.approx(1.5)  # pole: 2 - 0.5
    assert r[2] == pytest.approx(3.0 - np.sqrt(0.5))  # rotated box: corner at x = -3 + sqrt(0.5)
    assert r[3] == np.inf  # nothing south (the boundary is not an obstacle)
    # towards (2.5, -1.5): enters the triangle through its left edge (2,-2)-(2.5,-1)
    direction = np.array([2.5, -1.5]) / np.hypot(2.5, -1.5)
    t = r[4]
    hit = t * direction
    rel = hit - np.array([2.0, -2.0])
    assert np.isclose(0.5 * rel[1] - 1.0 * rel[0], 0.0, atol=1e-9)
    assert FP.ray_ranges(np.zeros(2), np.array([0.0]), max_range=3.0)[0] == np.inf
    assert FP.ray_ranges(np.array([0.0, 2.0]), np.array([0.3]))[0] == 0.0  # inside the pole


def test_rays_and_distances_agree_with_drake(tmp_path):
    drake = DrakeScene(SCENE, tmp_path, robot_radius=0.25)
    rng = np.random.default_rng(0)
    angles = np.linspace(-np.pi, np.pi, 73)
    for p in rng.uniform(-4.5, 3.5, (6, 2)):
        if FP.signed_distance(p[None, :])[0] < 0.3:
            continue
        ranges = FP.ray_ranges(p, angles)
        for a, t in zip(angles, ranges, strict=True):
            if not np.isfinite(t):
                continue
            d = np.array([np.cos(a), np.sin(a)])
            # at the hit Drake sees a surface; just before it, free space as far as the ray says
            assert abs(drake.static_distance_to_point([*(p + t * d), 0.3])) < 1e-6
            assert drake.static_distance_to_point([*(p + 0.5 * t * d), 0.3]) > 0.0
        # robot disc distance: footprints vs Drake's cylinder-vs-obstacle signed distance
        drake.set_robot_pose(p[0], p[1], 0.0)
        assert drake.robot_distances()[0] == pytest.approx(FP.signed_distance(p[None, :])[0] - 0.25, abs=1e-5)


def test_signed_distance_inside_and_out():
    d = FP.signed_distance(np.array([[0.0, 2.0], [0.0, 0.0], [4.0, 0.0], [2.5, -1.5]]))
    assert d[0] == pytest.approx(-0.5)
    assert d[1] == pytest.approx(1.5)
    assert d[2] == pytest.approx(-0.1)
    assert d[3] < 0.0


def test_free_grid_and_polygon_helpers():
    xs, ys, free = FP.free_grid(0.25, 0.3)
    assert free.any() and not free.all()
    pts = np.column_stack([np.meshgrid(xs, ys)[0].ravel(), np.meshgrid(xs, ys)[1].ravel()])[free.ravel()]
    assert np.all(FP.signed_distance(pts) > 0.3)
    assert is_convex_ccw(np.array([[0, 0], [1, 0], [0, 1.0]])) and not is_convex_ccw(np.array([[0, 0], [0, 1], [1, 0.0]]))
    assert points_in_polygon(np.array(SCENE.boundary), np.array([[0.0, 0.0], [6.0, 0.0]])).tolist() == [True, False]
    assert FP.segment_clear(np.array([-1.0, -1.0]), np.array([1.0, -1.0]), 0.3)
    assert not FP.segment_clear(np.array([-1.0, 2.0]), np.array([1.0, 2.0]))


@pytest.mark.parametrize("name", ["lobby", "outside", "library", "hand", "discs only", "polygons only", "empty"])
def test_compiled_signed_distance_equals_the_numpy_reference(name):
    # Bit for bit: the world's distances, the human's steering and so every stored episode depend on them.
    from dataclasses import replace

    from hypothesis import given, settings, strategies as st

    from teacher_drake.world.scene import load_scene
    from teacher_drake.world.scene_geometry import signed_distance_reference

    if name in ("lobby", "outside", "library"):
        scene = load_scene(name)[0]
    else:
        keep = {"hand": lambda ob: True, "discs only": lambda ob: ob.shape == "cylinder", "polygons only": lambda ob: ob.shape != "cylinder", "empty": lambda ob: False}[name]
        scene = replace(SCENE, obstacles=tuple(ob for ob in SCENE.obstacles if keep(ob)))
    fp = Footprints.from_scene(scene)
    lo, hi = fp.boundary.min(axis=0) - 1.0, fp.boundary.max(axis=0) + 1.0
    coordinate = st.floats(0.0, 1.0)

    @settings(max_examples=60, deadline=None)
    @given(st.lists(st.tuples(coordinate, coordinate), min_size=1, max_size=5))
    def check(unit):
        points = lo + np.asarray(unit) * (hi - lo)
        np.testing.assert_array_equal(fp.signed_distance(points), signed_distance_reference(fp, points))

    check()
    # On the surfaces and at the vertices too, where inside/outside is decided by the sign of a zero.
    edge_points = np.concatenate([fp.seg_a, 0.5 * (fp.seg_a + fp.seg_b), fp.disc_centers, fp.disc_centers + [[0.0, 1.0]] * fp.disc_radii[:, None]]) if len(fp.seg_a) or len(fp.disc_radii) else np.zeros((1, 2))
    np.testing.assert_array_equal(fp.signed_distance(edge_points), signed_distance_reference(fp, edge_points))
    assert fp.signed_distance(np.zeros(2)).shape == (1,)


@pytest.mark.parametrize("name", ["lobby", "outside", "hand", "discs only", "polygons only", "empty"])
def test_compiled_ray_ranges_equal_the_numpy_reference(name):
    # Bit for bit, rays from outside and from inside obstacles, with and without a range limit.
    from dataclasses import replace

    from teacher_drake.world.scene import load_scene
    from teacher_drake.world.scene_geometry import ray_ranges_reference

    if name in ("lobby", "outside"):
        scene = load_scene(name)[0]
    else:
        keep = {"hand": lambda ob: True, "discs only": lambda ob: ob.shape == "cylinder", "polygons only": lambda ob: ob.shape != "cylinder", "empty": lambda ob: False}[name]
        scene = replace(SCENE, obstacles=tuple(ob for ob in SCENE.obstacles if keep(ob)))
    fp = Footprints.from_scene(scene)
    rng = np.random.default_rng(7)
    lo, hi = fp.boundary.min(axis=0) - 1.0, fp.boundary.max(axis=0) + 1.0
    on_discs = fp.disc_centers + np.c_[fp.disc_radii, np.zeros(len(fp.disc_radii))]  # on the surface (exactly, for the hand pole)
    starts = [rng.uniform(lo, hi) for _ in range(150)] + list(fp.disc_centers) + list(on_discs) + list(fp.seg_a)
    for p in starts:
        angles = rng.uniform(-4.0, 4.0, int(rng.integers(1, 40)))
        for max_range in (np.inf, 3.0):
            np.testing.assert_array_equal(fp.ray_ranges(p, angles, max_range), ray_ranges_reference(fp, p, angles, max_range))
