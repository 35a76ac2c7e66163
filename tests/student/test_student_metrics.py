"""Distillation metrics against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from student_edge import metrics


def test_precision_recall_and_split_errors_by_hand():
    u = np.zeros((5, 2))
    teacher = np.array([[0.0, 0.0], [-1.0, 0.0], [-1.0, 0.0], [0.0, 0.0], [0.0, 0.5]])  # moved: 1, 2, 4
    student = np.array([[0.0, 0.01], [-1.0, 0.0], [0.0, 0.0], [0.3, 0.4], [0.0, 0.5]])  # moved: 1, 3, 4
    m = metrics.intervention_metrics(u, teacher, student)
    assert m["teacher_interventions"] == 3 and m["student_interventions"] == 3
    assert m["precision"] == pytest.approx(2 / 3) and m["recall"] == pytest.approx(2 / 3)
    # errors ||student - teacher||: 0.01, 0, 1, 0.5, 0
    assert m["action_error_intervened"] == pytest.approx((0 + 1 + 0) / 3)
    assert m["action_error_untouched"] == pytest.approx((0.01 + 0.5) / 2)
    assert m["mse"] == pytest.approx((0.01**2 + 1 + 0.25) / 5)


def test_empty_denominators_are_none_not_nan():
    u = np.zeros((3, 2))
    m = metrics.intervention_metrics(u, u, u)
    assert m["precision"] is None and m["recall"] is None and m["action_error_intervened"] is None
    assert m["action_error_untouched"] == 0.0
    with pytest.raises(ValueError, match="non-finite"):
        metrics.intervention_metrics(u, np.full((3, 2), np.nan), u)
    with pytest.raises(ValueError, match=r"\(P, 2\)"):
        metrics.intervention_metrics(u, u[:2], u)


def test_visibility_accuracy_and_majority():
    m = metrics.visibility_accuracy(np.array([2.0, -1.0, 0.5, -3.0]), np.array([True, False, False, False]))
    assert m["visibility_accuracy"] == 0.75 and m["visibility_majority"] == 0.75


def test_admissible_half_box_and_margin():
    """One row a >= 0 (G = (1, 0), b = 0): the admissible half of the grid, margin = a."""
    grid = metrics.action_grid(np.array([-2.0, -1.5]), np.array([1.0, 1.5]), 7)  # a in {-2, -1.5, ..., 1}
    G = np.array([[[1.0, 0.0], [0.0, 0.0]]])
    b = np.array([[0.0, -np.inf]])
    valid = np.array([[True, False]])
    ok = metrics.admissible(G, b, valid, grid)[0]
    assert np.array_equal(ok, grid[:, 0] >= 0.0)
    assert np.allclose(metrics.constraint_margin(G, b, valid, grid)[0], grid[:, 0])
    # no valid row: everything admissible, margin +inf
    assert metrics.admissible(G, b, ~valid & False, grid).all()
    assert np.isinf(metrics.constraint_margin(G, b, valid & False, grid)).all()


@pytest.mark.parametrize("shared", [True, False])
def test_admissible_and_margin_match_a_row_by_row_loop(shared):
    """Random rows (some invalid, some with an infinite bound) against the definition, one state, row and command at a time."""
    rng = np.random.default_rng(3)
    B, M, Q = 5, 7, 11
    G = rng.standard_normal((B, M, 2))
    u = rng.standard_normal((Q, 2) if shared else (B, Q, 2))
    b = rng.standard_normal((B, M))
    b[0, 2] = np.inf  # a valid row that no command meets
    b[1, 3] = -np.inf
    valid = rng.random((B, M)) < 0.7
    valid[0, 2] = True
    valid[2] = False
    valid[2, 0] = True  # state 2: one row, which command 4 misses by half the tolerance (it holds)
    b[2, 0] = float(G[2, 0] @ (u[4] if shared else u[2, 4])) + 0.5 * metrics.ADMISSIBLE_TOL
    ok = metrics.admissible(G, b, valid, u)
    margin = metrics.constraint_margin(G, b, valid, u)
    assert ok.shape == margin.shape == (B, Q)
    for i in range(B):
        for q in range(Q):
            uq = u[q] if shared else u[i, q]
            rows = [G[i, m] @ uq - b[i, m] for m in range(M) if valid[i, m]]
            holds = all(G[i, m] @ uq - b[i, m] >= -metrics.ADMISSIBLE_TOL * (1 + (abs(b[i, m]) if np.isfinite(b[i, m]) else 0.0))
                        for m in range(M) if valid[i, m])
            assert ok[i, q] == holds, (i, q)
            assert margin[i, q] == pytest.approx(min(rows, default=np.inf)), (i, q)
    assert ok[2, 4] and not ok[0].any()


def test_iou_by_hand():
    a = np.array([[1, 1, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0]], dtype=bool)
    b = np.array([[1, 0, 1, 0], [0, 0, 0, 0], [0, 1, 0, 0]], dtype=bool)
    assert np.allclose(metrics.iou(a, b), [1 / 3, 1.0, 0.0])
    summary = metrics.boundary_agreement(a, b)
    assert summary["boundary_iou"] == pytest.approx((1 / 3 + 1 + 0) / 3) and summary["boundary_states"] == 3


def test_grid_covers_the_box_corners():
    g = metrics.action_grid(np.array([-2.0, -1.5]), np.array([1.0, 1.5]), 3)
    assert g.shape == (9, 2)
    assert {tuple(p) for p in g} >= {(-2.0, -1.5), (1.0, 1.5), (-2.0, 1.5), (1.0, -1.5)}
    with pytest.raises(ValueError):
        metrics.action_grid(np.zeros(2), np.ones(2), 1)


def test_visibility_recall_by_distance_by_hand():
    """Seven states: at 1.0 m two visible (one found), at 1.5 m (the next band's lower edge) one visible and found, at
    5.0 m two visible (none found) and one unseen but said visible, one with no human (inf, left out)."""
    logits = np.array([2.0, -1.0, 0.5, -0.2, -3.0, 1.0, 4.0])
    visible = np.array([True, True, True, True, True, False, True])
    distance = np.array([1.0, 1.0, 1.5, 5.0, 5.0, 5.0, np.inf])
    by = metrics.visibility_by_distance(logits, visible, distance)
    assert list(by) == ["0-1.5", "1.5-2.5", "2.5-3.5", "3.5-4.5", "4.5-6", "6-8", ">8"]
    assert by["0-1.5"] == {"visible": 2, "recall": 0.5, "unseen": 0, "false_positive_rate": None}
    assert by["1.5-2.5"] == {"visible": 1, "recall": 1.0, "unseen": 0, "false_positive_rate": None}
    assert by["4.5-6"] == {"visible": 2, "recall": 0.0, "unseen": 1, "false_positive_rate": 1.0}
    assert by[">8"]["visible"] == 0 and by[">8"]["recall"] is None
    with pytest.raises(ValueError, match="differ in length"):
        metrics.visibility_by_distance(logits, visible, distance[:3])


def test_visibility_by_sighting_splits_each_band_into_steady_and_transient_sightings():
    # band 0-1.5 m: two steady sightings (one found, one missed), two transient ones (both missed), one unseen state
    # (not scored); band 6-8 m: one steady sighting, found
    logits = np.array([2.0, -1.0, -0.5, -3.0, 5.0, 1.0])
    visible = np.array([1, 1, 1, 1, 0, 1], bool)
    distance = np.array([1.0, 1.2, 0.8, 1.4, 1.0, 7.0])
    seen = np.array([[1, 1, 1], [1, 1, 1], [0, 0, 1], [1, 0, 0], [0, 0, 0], [1, 1, 1]], bool)
    by = metrics.visibility_by_sighting(logits, visible, distance, seen)
    near = by["0-1.5"]
    assert near["visible"] == 4 and near["recall"] == pytest.approx(0.25)
    assert near["steady_share"] == pytest.approx(0.5) and near["steady_recall"] == pytest.approx(0.5)
    assert near["transient_recall"] == 0.0 and near["transient_miss_share"] == pytest.approx(2 / 3)
    far = by["6-8"]
    assert far == {"visible": 1, "recall": 1.0, "steady_share": 1.0, "steady_recall": 1.0, "transient_recall": None, "transient_miss_share": None}
    assert by["1.5-2.5"]["visible"] == 0 and by["1.5-2.5"]["recall"] is None
    with pytest.raises(ValueError, match="seen_frames"):
        metrics.visibility_by_sighting(logits, visible, distance, seen[:, :2])


def test_human_distance_is_to_the_nearest_human_at_frame_t():
    x = np.array([[1.0, 2.0, 0.3, 0.5]])
    track = np.zeros((1, 2, 4, 2))
    track[0, 0] = [[9.0, 9.0], [9.0, 9.0], [9.0, 9.0], [4.0, 6.0]]  # 5 m away at t (3-4-5), far before
    track[0, 1, :, :] = [[1.0, 2.0], [1.0, 2.0], [1.0, 2.0], [1.0, 12.0]]  # 10 m at t, on the robot before
    assert metrics.human_distance(x, track) == pytest.approx([5.0])
