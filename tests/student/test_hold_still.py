"""Holding still where the teacher holds still (issue 36): the loss at the box's edge, the slow/at-rest decisive
clauses, the cap on a long rest's weight and the held-out metrics that see the creep, on hand-built arrays."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from student_edge import labels, metrics
from student_edge.evaluate import CREEP_WEIGHT, IOU_WEIGHT, YAW_WEIGHT, selection_score
from student_edge.train import TrainConfig, deployed_at_edge, training_loss
from teacher_drake.dataset.info import rest_run_lengths

T = 0.1  # control period, s


def box(v):
    """The realisable box at speeds v (the default limits, T = 0.1 s)."""
    from teacher_drake.limits import RobotLimits

    lo, hi = RobotLimits().action_box(np.asarray(v, dtype=np.float64), T)
    return torch.tensor(lo, dtype=torch.float32), torch.tensor(hi, dtype=torch.float32)


# ---------------------------------------------------------------- the loss at the box's edge


def action_loss(u_raw, u_label, v, config=TrainConfig(vis_weight=0.0)):
    """The action term of ``training_loss`` (mlp head: pred None) on P samples of equal weight."""
    lo, hi = box(v)
    u_raw = torch.tensor(u_raw, dtype=torch.float32, requires_grad=True)
    t = {"u_safe": torch.tensor(u_label, dtype=torch.float32), "u_lo": lo, "u_hi": hi, "sample_weight": torch.ones(len(v)),
         "visible": torch.zeros(1)}
    _, terms = training_loss((u_raw, torch.zeros(1), None, {}), t, torch.zeros((1, 2)), config)
    terms["action"].backward()
    return float(terms["action"].detach()), u_raw.grad.numpy()


def test_raw_output_beyond_the_edge_costs_what_its_clipped_command_costs():
    # At rest the box is a in [0, 1] (-v/T = 0), omega in [-1.5, 1.5]; the teacher's label holds still: a = 0 (the edge).
    # A raw a of -0.3 deploys as 0: the label itself, cost 0. A raw a of +0.2 deploys as +0.2: cost 0.04, gradient 0.4.
    loss, grad = action_loss([[-0.3, 0.0]], [[0.0, 0.0]], [0.0])
    assert loss == pytest.approx(0.0, abs=1e-12) and np.allclose(grad, 0.0)
    loss, grad = action_loss([[0.2, 0.0]], [[0.0, 0.0]], [0.0])
    assert loss == pytest.approx(0.04, abs=1e-7) and grad[0, 0] == pytest.approx(0.4, abs=1e-6)
    # omega on its edge: label +1.5, raw 1.7 deploys as 1.5 (cost 0), raw 1.2 as 1.2 (cost 0.09)
    assert action_loss([[0.0, 1.7]], [[0.0, 1.5]], [0.0])[0] == pytest.approx(0.0, abs=1e-12)
    assert action_loss([[0.0, 1.2]], [[0.0, 1.5]], [0.0])[0] == pytest.approx(0.09, abs=1e-6)
    # a moving state's braking label on the edge -v/T = -2 (v = 0.2 m/s): raw -2.5 deploys as -2, cost 0
    assert action_loss([[-2.5, 0.0]], [[-2.0, 0.0]], [0.2])[0] == pytest.approx(0.0, abs=1e-12)


def test_the_ablation_fits_the_raw_output_at_the_edge_too():
    """``edge_loss=False`` (``dcbf train --no-edge-loss``): the loss before issue 36, a raw a of -0.3 against the at-rest
    label 0 costs 0.09 though it deploys as the label."""
    assert action_loss([[-0.3, 0.0]], [[0.0, 0.0]], [0.0], TrainConfig(vis_weight=0.0, edge_loss=False))[0] == pytest.approx(0.09, abs=1e-6)


def test_inside_the_box_the_raw_output_is_fitted():
    # v = 0.5 m/s: a in [-2, 1]. Label a = -0.5 (inside): raw -0.8 costs its own error 0.09, and a raw output past the
    # far edge (label at rest on a = 0, raw a = 1.4 > a_max = 1) keeps its gradient (clipped towards the label's edge only).
    assert action_loss([[-0.8, 0.0]], [[-0.5, 0.0]], [0.5])[0] == pytest.approx(0.09, abs=1e-6)
    loss, grad = action_loss([[1.4, 0.0]], [[0.0, 0.0]], [0.0])
    assert loss == pytest.approx(1.96, abs=1e-5) and grad[0, 0] == pytest.approx(2.8, abs=1e-5)


def test_deployed_at_edge_by_hand():
    lo, hi = box([0.0, 0.0, 0.5])
    raw = torch.tensor([[-0.3, 1.7], [0.2, -1.9], [-2.4, 0.3]])
    label = torch.tensor([[0.0, 1.5], [0.0, -1.5], [-0.5, 0.3]])
    expected = torch.tensor([[0.0, 1.5], [0.2, -1.5], [-2.4, 0.3]])
    assert torch.equal(deployed_at_edge(raw, label, lo, hi), expected)


# ---------------------------------------------------------------- the decisive rule's new clause and the rest-run cap


def weights(speed, nearest_ahead, side=None, rest_run=None, cap=0, label=None):
    """``labels.state_weights`` of n states with u_nom = label = (0, 0) unless given, one ray ahead and one to the side."""
    n = len(speed)
    rows = labels.StateRows(np.zeros((n, 1, 2)), np.full((n, 1), -np.inf), np.zeros((n, 2)), np.ones((n, 2)), np.ones(n, bool), np.full((n, 2), np.nan))
    ranges = np.stack([np.asarray(nearest_ahead, float), np.full(n, np.inf) if side is None else np.asarray(side, float)], axis=1)
    u = np.zeros((n, 2)) if label is None else np.asarray(label, float)
    return labels.state_weights(rows, np.asarray(speed, float), np.zeros((n, 2)), u, ranges, np.array([True, False]), -2.0, 1.5, 4.0, 0.25,
                                None if rest_run is None else np.asarray(rest_run), cap)


def test_slow_near_an_obstacle_is_decisive():
    # 0.07 m/s with a wall 5 cm beyond the robot's disc (0.30 m from its centre), nothing braking or steering: decisive.
    # Beside it: the same speed with the wall at 0.6 m (beyond HOLD_RANGE), and the wall to the side only: weight 1.
    w, decisive, rest = weights([0.07, 0.07, 0.07, 0.3], [0.30, 0.6, np.inf, 0.49], side=[np.inf, np.inf, 0.3, np.inf])
    assert decisive.tolist() == [True, False, False, True] and not rest.any()
    assert w.tolist() == [4.0, 1.0, 1.0, 4.0]


def test_at_rest_facing_an_obstacle_is_decisive():
    # At rest (v = 0) facing a wall at 0.265 m (where today's teacher parks): decisive, not a rest state; at rest facing
    # nothing within 0.5 m: a rest state (0.25).
    w, decisive, rest = weights([0.0, 0.0, 0.04], [0.265, 0.51, 0.499])
    assert decisive.tolist() == [True, False, True] and rest.tolist() == [False, True, False]
    assert w.tolist() == [4.0, 0.25, 4.0]


def test_moving_faster_than_slow_uses_the_moving_clauses():
    # 0.31 m/s with a hit at 0.4 m: decisive by the moving clause (obstacle within 1.5 m); 0.31 m/s with nothing ahead: 1
    w, decisive, _ = weights([0.31, 0.31], [0.4, np.inf])
    assert decisive.tolist() == [True, False] and w.tolist() == [4.0, 1.0]


def test_a_long_rest_run_is_capped_in_total_weight():
    # A 300-step rest before a wall (decisive, 4 each) and a 100-step rest in the open (0.25 each), cap 30 steps:
    # every step of the first weighs 4 x 30 / 300, the run 120 in all = 30 decisive states; a 20-step run is uncapped.
    run = np.array([300] * 300 + [100] * 100 + [20] * 20)
    near = np.array([0.3] * 300 + [np.inf] * 120)
    w, _, _ = weights(np.zeros(run.size), near, rest_run=run, cap=30)
    assert w[:300].sum() == pytest.approx(4.0 * 30) and w[300:400].sum() == pytest.approx(0.25 * 30)
    assert np.allclose(w[400:], 0.25)
    w_off, _, _ = weights(np.zeros(run.size), near, rest_run=run, cap=0)
    assert w_off[:300].sum() == pytest.approx(4.0 * 300)


def test_rest_run_lengths_by_hand():
    # two episodes [0, 7) and [7, 11): runs of 2 (rows 1-2), 3 (rows 4-6; the episode ends there), 2 (rows 7-8) and 1 (row 10)
    speed = np.array([0.5, 0.0, 0.01, 0.2, 0.0, 0.0, 0.04, 0.0, 0.0, 0.3, 0.049])
    assert rest_run_lengths(speed, np.array([7, 11]), 0.05).tolist() == [0, 2, 2, 0, 3, 3, 3, 2, 2, 0, 1]
    with pytest.raises(ValueError, match="episode_ends"):
        rest_run_lengths(speed, np.array([7, 10]), 0.05)


# ---------------------------------------------------------------- the metrics that see it


def test_hold_still_by_hand():
    # Five at-rest states near a wall: deployed a exceeds the label by 0.02 (creep), 0.005 (not), 0 with omega off by 0.1
    # (yaw), 0, -0.02 (brakes more: not creep); one at rest far away, one moving fast and one slow far away (left out);
    # two slow states near it, braking 0.1 less / 0.3 more.
    speed = np.array([0.0, 0.0, 0.01, 0.04, 0.0, 0.0, 0.8, 0.2, 0.1, 0.3])
    nearest = np.array([0.3, 0.45, 0.2, 0.49, 0.3, 0.6, 0.3, 0.6, 0.35, 0.4])
    label = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.2], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [-2.0, 0.0], [-1.0, 0.0], [-1.0, 0.0], [-0.5, 0.0]])
    deployed = label + np.array([[0.02, 0.0], [0.005, 0.0], [0.0, 0.1], [0.0, 0.04], [-0.02, 0.0], [0.9, 0.9], [2.0, 0.0], [1.0, 0.0],
                                 [0.1, 0.0], [-0.3, 0.0]])
    out = metrics.hold_still(speed, nearest, label, deployed)
    assert tuple(out) == metrics.HOLD_STILL_KEYS  # the curves' columns and the per-epoch merge name them from it
    assert out["rest_near_states"] == 5 and out["slow_near_states"] == 2
    rest, slow = metrics.hold_still_states(speed, nearest)
    assert rest.tolist() == [True] * 5 + [False] * 5 and slow.tolist() == [False] * 8 + [True] * 2
    assert out["rest_creep_share"] == pytest.approx(0.2) and out["rest_yaw_share"] == pytest.approx(0.2)
    assert out["rest_a_deployed"] == pytest.approx(0.005 / 5) and out["rest_a_label"] == 0.0
    assert out["rest_yaw_deployed"] == pytest.approx((0.3 + 0.04) / 5) and out["rest_yaw_label"] == pytest.approx(0.04)
    assert out["slow_brake_error"] == pytest.approx(-0.1) and out["slow_brake_abs_error"] == pytest.approx(0.2)


def test_hold_still_empty_sets_are_none_and_bad_input_is_refused():
    out = metrics.hold_still(np.array([0.5]), np.array([np.inf]), np.zeros((1, 2)), np.zeros((1, 2)))
    assert out["rest_near_states"] == 0 and out["rest_creep_share"] is None and out["slow_brake_error"] is None
    with pytest.raises(ValueError, match="hold_still needs"):
        metrics.hold_still(np.zeros(2), np.zeros(3), np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        metrics.hold_still(np.zeros(1), np.zeros(1), np.full((1, 2), np.nan), np.zeros((1, 2)))


def test_nearest_ahead_from_stored_ray_ranges():
    bearings = np.deg2rad([-40.0, -19.0, 0.0, 20.0, 35.0])
    ahead = metrics.ahead_mask(bearings)
    assert ahead.tolist() == [False, True, True, True, False]
    ranges = np.array([[0.1, np.inf, 2.0, 0.7, 0.2], [np.inf] * 5])
    assert metrics.nearest_ahead(ranges, ahead).tolist() == [0.7, np.inf]


def test_selection_score_sees_the_creep():
    base = {"logged_mse": 0.05, "boundary_iou": 0.9}
    assert selection_score(base) == pytest.approx(0.05 + IOU_WEIGHT * 0.1)
    creeping = {**base, "logged_rest_creep_share": 0.33, "logged_rest_yaw_share": 0.4}
    assert selection_score(creeping) == pytest.approx(0.05 + IOU_WEIGHT * 0.1 + CREEP_WEIGHT * 0.33 + YAW_WEIGHT * 0.4)
    # the two epochs of issue 36's stride-4 run: the creeping one loses although its MSE is lower
    epoch4 = {"logged_mse": 0.078, "boundary_iou": 0.73, "logged_rest_creep_share": 0.10, "logged_rest_yaw_share": 0.53}
    epoch6 = {"logged_mse": 0.102, "boundary_iou": 0.74, "logged_rest_creep_share": 0.008, "logged_rest_yaw_share": 0.47}
    assert selection_score(epoch6) < selection_score(epoch4)
    assert selection_score({**base, "logged_rest_creep_share": None}) == selection_score(base)
