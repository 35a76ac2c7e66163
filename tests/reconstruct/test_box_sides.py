"""A dense box footprint's sides sit on its face points, not on their outermost (reconstruct.obstacles.faces.fit_box_sides; W, m).

A 1.0 x 0.6 m box turned 30 deg, three of its faces seen (front, left, right), each as voxel surface points spread
around the face by the fused depth's noise (2 cm, with a tail out to 8 cm as on the issue room's boxes); its back was
not seen: the fill behind the faces (the hull here) reaches past it.
"""

import numpy as np
import pytest

from reconstruct.evaluate import polygon_iou
from reconstruct.obstacles.faces import fit_box_sides, fit_to_faces
from reconstruct.obstacles.footprints import Footprint, fit_footprint
from reconstruct.obstacles.grid import convex_hull

YAW = np.radians(30.0)
AXES = np.array([[np.cos(YAW), np.sin(YAW)], [-np.sin(YAW), np.cos(YAW)]])
CENTRE = np.array([2.0, 1.0])
HALF = np.array([0.5, 0.3])
TRUTH = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * HALF @ AXES + CENTRE
FILL_BACK = 0.1
"""The fill behind the faces goes this far past the unseen back face (local +y), m."""


def faces(rng, n=400, sigma=0.02, tail=0.08):
    """Face points (M, 2) in W of the box's -y face and its two x faces (local frame -> W), noisy across each face."""
    t = rng.uniform(-1, 1, n)
    noise = lambda: rng.normal(0, sigma, n) + np.where(rng.random(n) < 0.05, rng.uniform(0, tail, n), 0.0)
    front = np.column_stack([t * HALF[0], -HALF[1] - noise()])
    left = np.column_stack([-HALF[0] - noise(), t * HALF[1]])
    right = np.column_stack([HALF[0] + noise(), t * HALF[1]])
    return np.vstack([front, left, right]) @ AXES + CENTRE


@pytest.fixture
def seen():
    rng = np.random.default_rng(3)
    pts = faces(rng)
    fill = np.column_stack([rng.uniform(-HALF[0], HALF[0], 300), rng.uniform(-HALF[1], HALF[1] + FILL_BACK, 300)]) @ AXES + CENTRE
    return pts, fit_footprint(np.vstack([pts, fill]), 0.9)


def local(poly):
    return (poly - CENTRE) @ AXES.T


def in_frame_of(box: Footprint, poly):
    """``poly`` in ``box``'s own frame (its centre and yaw, as fit_footprint builds it)."""
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    return (poly - np.asarray(box.center)) @ np.array([[c, s], [-s, c]]).T


def test_the_seen_sides_move_onto_their_faces_and_the_unseen_back_stays(seen):
    pts, hull_box = seen
    assert hull_box.shape == "box" and polygon_iou(hull_box.polygon, TRUTH) < 0.8  # the hull is on the outermost points
    fp = fit_box_sides(hull_box, pts, band_m=0.15, min_points=20, percentile=75.0)
    lo, hi = local(fp.polygon).min(axis=0), local(fp.polygon).max(axis=0)
    # The seen sides: within 2.5 cm outside their faces (the 75th percentile of a 2 cm spread and its tail), never inside.
    for got, true in ((-lo[0], HALF[0]), (hi[0], HALF[0]), (-lo[1], HALF[1])):
        assert true - 0.002 < got < true + 0.025
    # The back (no face points): where the hull put it (one of the box's own four sides, exactly).
    own, hull_own = in_frame_of(hull_box, fp.polygon), in_frame_of(hull_box, hull_box.polygon)
    moved = np.concatenate([own.min(axis=0) - hull_own.min(axis=0), own.max(axis=0) - hull_own.max(axis=0)])
    assert (np.abs(moved) < 1e-9).sum() == 1 and np.abs(moved).max() > 0.03
    # What is left over is the fill behind the unseen back (FILL_BACK: 0.6 / (1.03 x 0.71) m^2).
    assert polygon_iou(fp.polygon, TRUTH) > max(0.8, polygon_iou(hull_box.polygon, TRUTH) + 0.1)
    # Its record agrees with its polygon: size and centre in its own frame, the same yaw.
    assert fp.size == pytest.approx(tuple(own.max(axis=0) - own.min(axis=0))) and fp.yaw == hull_box.yaw
    assert np.allclose(in_frame_of(hull_box, np.array([fp.center])), (own.min(axis=0) + own.max(axis=0)) / 2)


def test_a_side_is_never_moved_out_and_other_shapes_and_too_few_points_are_left_alone(seen):
    pts, hull_box = seen
    # Thirty points 5 cm beyond the hull's back side (a face seen there, outside what the hull was fitted to).
    back = in_frame_of(hull_box, hull_box.polygon).max(axis=0)
    c, s = np.cos(hull_box.yaw), np.sin(hull_box.yaw)
    beyond = np.column_stack([np.full(30, back[0] + 0.05), np.linspace(-0.2, 0.2, 30) * back[1]]) @ np.array([[c, s], [-s, c]]) + hull_box.center
    out = np.vstack([pts, beyond])
    for q in (100.0, 75.0):
        moved = fit_box_sides(hull_box, out, band_m=0.15, min_points=20, percentile=q)
        assert (np.abs(in_frame_of(hull_box, moved.polygon)) <= np.abs(in_frame_of(hull_box, hull_box.polygon)) + 1e-9).all()
    small = fit_box_sides(hull_box, pts, band_m=0.15, min_points=20, percentile=0.0)  # the innermost: still inside the hull
    assert (np.abs(in_frame_of(hull_box, small.polygon)) <= np.abs(in_frame_of(hull_box, hull_box.polygon)) + 1e-9).all()
    disc = Footprint("cylinder", TRUTH, 0.9, center=tuple(CENTRE), radius=0.3)
    assert fit_box_sides(disc, pts, 0.15, 20, 75.0) is disc
    assert fit_box_sides(hull_box, pts[:10], 0.15, 20, 75.0) is hull_box


def test_inset_convex_moves_every_edge_in_and_agrees_with_shapely():
    from shapely.geometry import Polygon

    from reconstruct.obstacles.faces import inset_convex

    rng = np.random.default_rng(5)
    for _ in range(20):
        poly = convex_hull(rng.normal(0, 0.5, (40, 2)))
        delta = float(rng.uniform(0.01, 0.1))
        got = inset_convex(poly, delta)
        want = Polygon(poly).buffer(-delta, join_style="mitre")
        assert got is not None and polygon_iou(got, np.asarray(want.exterior.coords)[:-1], cell_m=0.001) > 0.98
        assert Polygon(got).area == pytest.approx(want.area, rel=0.02)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert np.allclose(sorted(map(tuple, inset_convex(square, 0.1))), [(0.1, 0.1), (0.1, 0.9), (0.9, 0.1), (0.9, 0.9)])
    assert inset_convex(square, 0.6) is None


def test_a_prism_and_a_disc_move_in_onto_their_faces():
    """A pentagon (0.5 m circumradius) and a disc (0.4 m), each seen all round as face points spread 2 cm about their
    outline: their hulls lie on the outermost points; moved in, they come within 2-3 cm of the truth (the hull's disc
    centre, the mean of its vertices, is itself 2.7 cm off here)."""
    from dataclasses import replace

    from reconstruct.config import ObstaclesConfig

    rng = np.random.default_rng(7)
    conf = replace(ObstaclesConfig(), dense_side_percentile=75.0)
    a = np.arange(5) * 2 * np.pi / 5 + 0.2
    pentagon = 0.5 * np.column_stack([np.cos(a), np.sin(a)])
    k, s = rng.integers(0, 5, 1500), rng.random(1500)
    edge = pentagon[k] + s[:, None] * (np.roll(pentagon, -1, axis=0)[k] - pentagon[k])
    out = edge / np.linalg.norm(edge, axis=1)[:, None]
    pts = edge + out * (rng.normal(0, 0.02, 1500) + np.where(rng.random(1500) < 0.05, rng.uniform(0, 0.08, 1500), 0))[:, None]
    hull = Footprint("prism", convex_hull(pts), 0.8)
    fp = fit_to_faces(hull, pts, conf)
    assert polygon_iou(fp.polygon, pentagon) > polygon_iou(hull.polygon, pentagon) + 0.05
    assert polygon_iou(fp.polygon, pentagon) > 0.88  # a 2 cm band round a 2.9 m perimeter is 0.06 of its 0.59 m^2
    t = rng.uniform(0, 2 * np.pi, 1500)
    ring = np.column_stack([np.cos(t), np.sin(t)]) * (0.4 + rng.normal(0, 0.02, 1500) + np.where(rng.random(1500) < 0.05, rng.uniform(0, 0.08, 1500), 0))[:, None]
    disc = fit_footprint(ring, 0.8)
    assert disc.shape == "cylinder" and disc.radius > 0.43
    moved = fit_to_faces(disc, ring, conf)
    assert 0.4 <= moved.radius < min(0.43, disc.radius - 0.01) and np.allclose(np.linalg.norm(moved.polygon - np.asarray(moved.center), axis=1), moved.radius)
    assert fit_to_faces(hull, pts[:10], conf) is hull


def corner_faces(rng, n=300, sigma=0.02):
    """The box's -y and -x faces only (an L: the box seen at one corner), noisy across each face, in W."""
    t = rng.uniform(-1, 1, n)
    front = np.column_stack([t * HALF[0], -HALF[1] - rng.normal(0, sigma, n)])
    left = np.column_stack([-HALF[0] - rng.normal(0, sigma, n), t * HALF[1]])
    return np.vstack([front, left]) @ AXES + CENTRE


def test_box_on_faces_completes_a_box_seen_at_one_corner():
    """Two faces of the box (an L): their hull cuts the unseen corner off along the diagonal (IoU 0.5); the box whose
    outline they lie on is the whole box, at its yaw (within a few degrees: the faces are noisy); three stray hits
    25-30 cm out do not move its sides."""
    from reconstruct.obstacles.faces import box_on_faces

    pts = corner_faces(np.random.default_rng(1))
    assert polygon_iou(convex_hull(pts), TRUTH) < 0.6
    strays = np.array([[0.0, -HALF[1] - 0.25], [0.2, -HALF[1] - 0.3], [-HALF[0] - 0.3, 0.1]]) @ AXES + CENTRE  # set no side
    box = box_on_faces(pts, np.vstack([pts, strays]))
    assert box.shape == "box" and polygon_iou(box.polygon, TRUTH) > 0.8  # its seen sides on the faces' outer 2 %
    assert min(abs(np.degrees(box.yaw - YAW) % 90.0), 90.0 - abs(np.degrees(box.yaw - YAW) % 90.0)) < 3.0
    assert box_on_faces(pts[:9], pts) is None


def test_outline_distance_agrees_with_shapely():
    import shapely

    from reconstruct.obstacles.faces import outline_distance

    rng = np.random.default_rng(2)
    for _ in range(20):
        poly = convex_hull(rng.normal(0, 1, (8, 2)))
        pts = rng.normal(0, 1.5, (50, 2))
        assert np.allclose(outline_distance(pts, poly), shapely.distance(shapely.points(pts), shapely.Polygon(poly).exterior), atol=1e-9)


def test_choose_box_takes_the_box_at_an_unseen_corner_and_not_where_rays_saw_it_empty_or_the_faces_are_round():
    """The L of two faces: the box wins when nobody saw its far corner, the hull when rays crossed it (seen free); an
    arc of a drum's face lies closer to its hull than to any box, which stays a prism."""
    from dataclasses import replace

    from reconstruct.config import ObstaclesConfig
    from reconstruct.obstacles.faces import box_on_faces, choose_box
    from reconstruct.obstacles.grid import Grid

    conf = ObstaclesConfig()
    grid = Grid(0.0, -1.0, 0.05, (60, 80))  # x 0..4 m, y -1..2 m: cells (row: y, col: x)
    rng = np.random.default_rng(4)
    pts = corner_faces(rng)
    prism = Footprint("prism", convex_hull(pts), 1.8)
    box = replace(box_on_faces(pts, pts), height=1.8)
    unseen = np.zeros(grid.shape, bool)
    chosen = choose_box(prism, box, pts, unseen, grid, conf)
    assert chosen.shape == "box" and polygon_iou(chosen.polygon, TRUTH) > 0.85  # moved onto the faces (fit_to_faces)
    seen_empty = grid.rasterize(box.polygon) & ~grid.rasterize(prism.polygon)
    chosen = choose_box(prism, box, pts, seen_empty, grid, conf)
    assert chosen.shape == "prism" and polygon_iou(chosen.polygon, TRUTH) < 0.6
    t = rng.uniform(-1.2, 1.2, 600)
    arc = CENTRE + np.column_stack([np.cos(t), np.sin(t)]) * (0.4 + rng.normal(0, 0.02, 600))[:, None]
    drum = Footprint("prism", convex_hull(arc), 1.0)
    assert choose_box(drum, replace(box_on_faces(arc, arc), height=1.0), arc, unseen, grid, conf).shape == "prism"
