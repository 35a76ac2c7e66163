"""The reconstruction's own yardsticks: ``polygon_iou`` against shapely and hand cases, ``compare`` on a report
that is a known similarity of the truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from shapely.geometry import Polygon

from reconstruct.evaluate import compare, polygon_iou


def square(x0, y0, side, clockwise=False):
    pts = np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]], float)
    return pts[::-1] if clockwise else pts


def star(rng, centre, radius, k=9):
    """A simple (possibly non-convex) polygon: k vertices at increasing angles, radii in [0.5, 1] x radius."""
    angles = np.sort(rng.uniform(0, 2 * np.pi, k))
    r = radius * rng.uniform(0.5, 1.0, k)
    return np.asarray(centre) + np.column_stack([r * np.cos(angles), r * np.sin(angles)])


def shapely_iou(a, b):
    pa, pb = Polygon(a), Polygon(b)
    return pa.intersection(pb).area / pa.union(pb).area


def test_polygon_iou_hand_cases():
    unit = square(0, 0, 1)
    assert polygon_iou(unit, unit) == 1.0
    assert polygon_iou(unit, square(0, 0, 1, clockwise=True)) == 1.0  # vertex order does not matter
    assert polygon_iou(unit, square(3, 0, 1)) == 0.0  # disjoint
    # Half-overlapping squares: intersection 1/2, union 3/2.
    assert polygon_iou(unit, square(0.5, 0, 1)) == pytest.approx(1 / 3, abs=0.005)
    assert polygon_iou(unit, square(0.25, 0.25, 0.5)) == pytest.approx(0.25, abs=0.005)  # nested: area ratio
    ell = np.array([[0, 0], [1, 0], [1, 0.5], [0.5, 0.5], [0.5, 1], [0, 1]], float)  # L: 3/4 of the square
    assert polygon_iou(ell, unit) == pytest.approx(0.75, abs=0.005)
    assert polygon_iou(ell, square(0.5, 0.5, 0.5)) < 0.01  # the missing quarter: they share only edges


def test_polygon_iou_matches_shapely_on_random_polygons():
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(40):
        radius = rng.uniform(0.3, 1.2)
        a = star(rng, (0.0, 0.0), radius)
        b = star(rng, rng.uniform(-radius, radius, 2), rng.uniform(0.3, 1.2))
        errors.append(abs(polygon_iou(a, b) - shapely_iou(a, b)))
    assert max(errors) < 0.01, max(errors)  # 5 mm cells on footprints 0.3-1.2 m across
    a, b = star(rng, (0, 0), 0.5), star(rng, (0.2, 0.1), 0.5)
    assert abs(polygon_iou(a, b, cell_m=0.001) - shapely_iou(a, b)) < 0.002  # finer cells, closer


def similar_report(X_WC_true, footprints_true, registered, s, R, t):
    """A report in a W' with p_true = s R p' + t: cameras of the ``registered`` frames, obstacles' footprints."""

    def to_report(p):
        return ((np.asarray(p, float) - t) @ R) / s  # R^T (p - t) / s, row-wise

    cams = [{"frame_index": int(i), "center": to_report(X_WC_true[i, :3, 3]).tolist()} for i in registered]
    obstacles = []
    for name, fp in footprints_true.items():
        moved = to_report(np.column_stack([fp, np.zeros(len(fp))]))
        obstacles.append({"name": name, "kind": "object", "footprint": moved[:, :2].tolist(), "height": 0.7})
    return {"cameras": cams, "obstacles": obstacles, "frames": {"kept": len(X_WC_true)}}


def circle_of_cameras(n=10):
    X = np.tile(np.eye(4), (n, 1, 1))
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    X[:, :3, 3] = np.column_stack([2.5 * np.cos(a), 1.8 * np.sin(a), 1.4 + 0.1 * np.sin(3 * a)])
    return X


def test_compare_recovers_a_known_similarity():
    X = circle_of_cameras()
    table = np.array([[0.2, -0.3], [1.2, -0.3], [1.2, 0.3], [0.2, 0.3]])
    shelf = np.array([[-1.5, 0.5], [-0.9, 0.5], [-0.9, 1.4], [-1.5, 1.4]])
    R = Rotation.from_euler("z", 40, degrees=True).as_matrix()
    t = np.array([0.7, -1.1, 0.0])
    report = similar_report(X, {"table": table}, [0, 2, 3, 5, 6, 8, 9], 1.25, R, t)  # the shelf was not reconstructed
    acc = compare(report, X, {"table": table, "shelf": shelf})
    assert acc["registered_fraction"] == pytest.approx(0.7)
    assert acc["center_error_max_m"] < 1e-9 and acc["center_error_rms_m"] < 1e-9
    assert acc["scale_error"] == pytest.approx(0.25, abs=1e-9)  # the report is 1.25 times too small
    assert acc["floor_normal_error_deg"] == pytest.approx(0.0, abs=1e-5)  # arccos near 1: ~1e-6 deg of round-off
    assert acc["obstacle_iou"]["table"] > 0.98  # moved back into the truth frame before comparing
    assert acc["obstacle_iou"]["shelf"] == 0.0


def test_compare_measures_a_tilted_floor_and_a_misplaced_obstacle():
    X = circle_of_cameras()
    table = np.array([[0.2, -0.3], [1.2, -0.3], [1.2, 0.3], [0.2, 0.3]])
    tilt = Rotation.from_euler("zx", [25, 3], degrees=True).as_matrix()  # the report's up is 3 deg off
    report = similar_report(X, {"table": table}, range(10), 1.0, tilt, np.zeros(3))
    acc = compare(report, X, {"table": table})
    assert acc["floor_normal_error_deg"] == pytest.approx(3.0, abs=1e-6)
    assert acc["scale_error"] == pytest.approx(0.0, abs=1e-9)
    # The same table 0.5 m off in the report: IoU of two 1.0 x 0.6 rectangles overlapping by half.
    shifted = similar_report(X, {"table": table + [0.5, 0.0]}, range(10), 1.0, np.eye(3), np.zeros(3))
    assert compare(shifted, X, {"table": table})["obstacle_iou"]["table"] == pytest.approx(1 / 3, abs=0.01)
