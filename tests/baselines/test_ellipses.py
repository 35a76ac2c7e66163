"""Ellipse primitives: the cover contains every footprint point and stays close to it; exact distances."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from teacher_drake.baselines.ellipses import MAX_PIECE_M, Ellipses, cover_obstacle, cover_polygon, cover_scene, ellipse_distance, enclosing_ellipse
from teacher_drake.world.scene import Obstacle, Scene, builtin_scenes, load_scene
from teacher_drake.world.scene_geometry import Footprints, footprint_polygon, points_in_polygon

EXCESS_BOUND = (np.sqrt(2.0) - 1.0) / 2.0 * MAX_PIECE_M
"""Farthest any cover reaches beyond its footprint, m (module docstring of ``ellipses``)."""


def _footprint_points(ob: Obstacle, rng: np.random.Generator, n: int = 4000, edge_points: int = 101) -> np.ndarray:
    """Points inside and on the boundary of ``ob``'s footprint: random interior ones, vertices, edge points."""
    if ob.shape == "cylinder":
        r = ob.radius * np.sqrt(rng.uniform(0.0, 1.0, n))
        t = rng.uniform(0.0, 2.0 * np.pi, n)
        rim = np.linspace(0.0, 2.0 * np.pi, 4 * edge_points, endpoint=False)
        inner = np.column_stack([r * np.cos(t), r * np.sin(t)])
        return np.asarray(ob.center) + np.vstack([inner, ob.radius * np.column_stack([np.cos(rim), np.sin(rim)])])
    poly = footprint_polygon(ob)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    cand = rng.uniform(lo, hi, (4 * n, 2))
    inner = cand[points_in_polygon(poly, cand)][:n]
    s = np.linspace(0.0, 1.0, edge_points)[:, None]
    edges = np.concatenate([a + s * (b - a) for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True)])
    return np.vstack([inner, poly, edges])


def _boundary_points(ell: Ellipses, n: int = 720) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    out = []
    for c, yaw, (a, b) in zip(ell.centers, ell.yaws, ell.axes, strict=True):
        R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        out.append(c + np.column_stack([a * np.cos(t), b * np.sin(t)]) @ R.T)
    return np.concatenate(out)


PRISM = Obstacle("hexagon", "prism", 1.0, vertices=((0.0, 0.0), (1.3, -0.2), (2.1, 0.5), (1.9, 1.4), (0.7, 1.7), (-0.3, 0.9)))
TILTED_WALL = Obstacle("wall", "box", 2.0, center=(1.0, -2.0), yaw=0.7, size=(6.3, 0.25))


@pytest.mark.parametrize("name", builtin_scenes())
def test_cover_contains_every_footprint_point_of_builtin_scenes(name):
    scene, _ = load_scene(name)
    cover = cover_scene(scene)
    rng = np.random.default_rng(0)
    for i, ob in enumerate(scene.obstacles):
        mine = cover.take(cover.owner == i)
        assert len(mine) >= 1
        pts = _footprint_points(ob, rng, 300, edge_points=21)
        assert ellipse_distance(pts[:, None, :], mine).d.min(axis=1).max() <= 1e-9, ob.name


@pytest.mark.parametrize("ob", [PRISM, TILTED_WALL, Obstacle("pole", "cylinder", 2.0, center=(3.0, 1.0), radius=0.2)], ids=lambda o: o.name)
def test_cover_contains_footprint_and_stays_within_its_bound(ob):
    cover = cover_obstacle(ob, owner=0)
    pts = _footprint_points(ob, np.random.default_rng(1))
    assert np.all(cover.contains(pts).any(axis=1))
    # every point of every ellipse lies within the documented excess of the footprint
    fp = Footprints.from_scene(Scene(name="one", boundary=((-9, -9), (9, -9), (9, 9), (-9, 9)), obstacles=(ob,)))
    excess = fp.signed_distance(_boundary_points(cover))
    # proved for boxes (rectangular cells); measured 0.077 m on this hexagon, whose slanted edges cut cells
    assert excess.max() <= (EXCESS_BOUND if ob.shape != "prism" else 0.08) + 1e-9
    if ob.shape == "cylinder":
        assert len(cover) == 1 and np.allclose(np.abs(excess), 0.0, atol=1e-12)


def test_enclosing_ellipse_of_a_rectangle_is_the_minimum_area_one():
    c, yaw, axes = enclosing_ellipse(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.5], [0.0, 0.5]]))
    np.testing.assert_allclose(c, [0.5, 0.25], atol=1e-6)
    np.testing.assert_allclose(np.sort(axes), np.sqrt(2.0) * np.array([0.25, 0.5]), rtol=1e-5)


def test_box_pieces_are_minimum_area_ellipses_through_the_corners():
    # a 1.2 x 0.3 box cut into 3 cells 0.4 x 0.3: each ellipse has semi-axes sqrt(2) (0.2, 0.15) and passes
    # through its cell's four corners (the minimum-area ellipse containing a rectangle)
    cover = cover_polygon(np.array([[0.0, 0.0], [1.2, 0.0], [1.2, 0.3], [0.0, 0.3]]))
    assert len(cover) == 3
    np.testing.assert_allclose(np.sort(cover.axes, axis=1), np.tile(np.sqrt(2.0) * np.array([0.15, 0.2]), (3, 1)), atol=1e-12)
    corners = np.array([[x, y] for x in (0.0, 0.4, 0.8, 1.2) for y in (0.0, 0.3)])
    d = ellipse_distance(corners[:, None, :], cover).d
    assert np.allclose(np.abs(d).min(axis=1), 0.0, atol=1e-12)


RANDOM = Ellipses(
    centers=np.array([[1.0, 2.0], [0.0, 0.0], [0.5, -1.0], [-1.0, 1.0]]),
    yaws=np.array([0.3, 0.0, 2.0, -1.1]),
    axes=np.array([[2.0, 0.5], [1.0, 1.0], [0.3, 1.2], [0.05, 0.8]]),
    owner=np.arange(4),
)


def test_distance_matches_dense_boundary_sampling_and_sign():
    pts = np.random.default_rng(2).uniform(-4.0, 4.0, (1000, 2))
    res = ellipse_distance(pts[:, None, :], RANDOM)
    boundary = _boundary_points(RANDOM, 50_000).reshape(len(RANDOM), -1, 2)
    for k in range(len(RANDOM)):
        nearest, _ = cKDTree(boundary[k]).query(pts)
        # dense sampling overestimates by at most the sampling's sagitta (< 2e-6 m here)
        assert np.abs(np.abs(res.d[:, k]) - nearest).max() < 2e-6
        c, s = np.cos(RANDOM.yaws[k]), np.sin(RANDOM.yaws[k])
        local = (pts - RANDOM.centers[k]) @ np.array([[c, -s], [s, c]])
        implicit = (local[:, 0] / RANDOM.axes[k, 0]) ** 2 + (local[:, 1] / RANDOM.axes[k, 1]) ** 2 - 1.0
        assert np.array_equal(res.d[:, k] < 0.0, implicit < 0.0)


def test_distance_on_the_axes_and_at_the_centre():
    ell = Ellipses(np.zeros((1, 2)), np.zeros(1), np.array([[2.0, 1.0]]), np.zeros(1, int))
    pts = np.array([[3.0, 0.0], [0.0, 1.5], [0.0, 0.0], [0.5, 0.0], [1.9, 0.0], [0.0, -0.2]])
    d = ellipse_distance(pts[:, None, :], ell).d[:, 0]
    # inside on the major axis near the centre the nearest point is off the axis: x = e0^2 z / (e0^2 - e1^2)
    x_in = 4.0 * 0.5 / 3.0
    inner = -np.hypot(x_in - 0.5, np.sqrt(1.0 - (x_in / 2.0) ** 2))
    np.testing.assert_allclose(d, [1.0, 0.5, -1.0, inner, -0.1, -0.8], atol=1e-12)


def test_gradient_and_hessian_match_finite_differences():
    pts = np.random.default_rng(3).uniform(-4.0, 4.0, (400, 2))
    res = ellipse_distance(pts[:, None, :], RANDOM)
    off_medial = res.d > -0.02  # the Hessian formula holds off the medial axis; take outside and near-surface points
    eps = 1e-6
    for axis in range(2):
        step = np.zeros(2)
        step[axis] = eps
        plus, minus = ellipse_distance(pts[:, None, :] + step, RANDOM), ellipse_distance(pts[:, None, :] - step, RANDOM)
        grad = (plus.d - minus.d) / (2 * eps)
        np.testing.assert_allclose(grad, res.normal[..., axis], atol=1e-7)
        hess = (plus.normal - minus.normal) / (2 * eps)
        np.testing.assert_allclose(hess[off_medial], res.hessian()[..., :, axis][off_medial], atol=1e-5)
