"""Training targets and selection on a dataset labelled by the real teacher (walls, an approaching human, a fifth of
the states QP-infeasible): the safe-set student learns, infeasible states reach training with the teacher's fallback,
train() only ever sees training episodes whatever the order of the datasets, DDP ranks split the blocks, and the
boundary IoU scores each state against its own realisable box."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from student_synthetic import FAST_EVAL, TINY_MODEL, write_wall_dataset

from student_edge import labels
from student_edge.checkpoint import load_student
from student_edge.evaluate import EvalConfig, evaluate
from student_edge.model import StudentConfig, default_student
from student_edge.train import Dist, TrainConfig, _my_blocks, make_split, open_datasets, train
from teacher_drake.cbf.qp import braking_fallback
from teacher_drake.dataset.store import open_dataset
from teacher_drake.limits import RobotLimits

SAFE_SET = {**TINY_MODEL, "head": "safe-set"}


@pytest.fixture(scope="module")
def wall(tmp_path_factory):
    root = tmp_path_factory.mktemp("wall")
    return write_wall_dataset(root / "data", n_episodes=12, steps=24, seed=0), write_wall_dataset(root / "other", n_episodes=6, steps=16, seed=1)


def _capture(monkeypatch):
    """Record (dataset index, rows, targets) of every batch train() builds."""
    seen = []
    original = labels.batch_targets

    def spy(batch, *args, **kwargs):
        out = original(batch, *args, **kwargs)
        seen.append((batch.dataset.copy(), batch.rows.copy(), out))
        return out

    monkeypatch.setattr(labels, "batch_targets", spy)
    return seen


def _fallback(ds, row: int) -> np.ndarray:
    """The teacher's executed fallback at ``row`` (``Teacher.filter``'s braking_fallback over the static box), braking clipped to the realisable box."""
    from student_edge.labels import teacher_of

    teacher = teacher_of(ds)
    c = teacher.constraints(ds.privileged(np.array([row])))
    u = braking_fallback(c.G[0], c.b[0], teacher.config.u_min, teacher.config.u_max, omega_nom=float(ds.read("u_nom", [row])[0, 1]))
    lo, _ = RobotLimits().action_box(np.array(float(ds.read("speed", [row])[0])), 0.1)
    return np.array([max(u[0], lo[0]), u[1]])


def test_safe_set_student_learns_the_teachers_set(tmp_path, wall):
    ds_path, _ = wall
    config = TrainConfig(epochs=15, patience=0, batch_states=16, lr=3e-3, val_fraction=0.2, model=SAFE_SET, eval=FAST_EVAL, threads=1)
    student = train([ds_path], tmp_path / "run", config, quiet=True)
    net, meta = load_student(student)
    assert net.config.head == "safe-set" and net.config.aux_rays == 8 and net.config.aux_human
    datasets = open_datasets([ds_path])
    val = make_split(datasets, config).rows(datasets, "val")
    learned = evaluate(datasets, val, net=net, config=FAST_EVAL)
    passthrough = evaluate(datasets, val, filter_name="passthrough", config=FAST_EVAL)
    assert learned["logged_teacher_interventions"] > 20 and learned["logged_samples"] == sum(r.size for r in val)  # infeasible states included
    assert learned["logged_mse"] < 0.5 * passthrough["logged_mse"]
    assert learned["logged_recall"] > 0.8 and learned["logged_precision"] > 0.8
    assert learned["boundary_iou"] > passthrough["boundary_iou"] + 0.1
    assert meta["report"]["held_out"]["logged_mse"] == pytest.approx(learned["logged_mse"], rel=1e-5)


@pytest.mark.parametrize("head, fresh", [("mlp", 7), ("safe-set", 7), ("mlp", 0)])
def test_infeasible_states_reach_training_with_the_fallback_label(tmp_path, wall, monkeypatch, head, fresh):
    ds_path, _ = wall
    ds = open_dataset(ds_path)
    seen = _capture(monkeypatch)
    config = TrainConfig(epochs=1, batch_states=16, model={**TINY_MODEL, "head": head}, eval=FAST_EVAL, threads=1, fresh_candidates=fresh)
    train([ds_path], tmp_path / "run", config, quiet=True)
    feasible = ds.read("feasible", slice(0, ds.n_transitions))
    checked = 0
    for _, rows, t in seen:
        for s in np.flatnonzero(~feasible[rows]):
            mine = t["sample_state"] == s
            assert mine.any() and t["sample_weight"][mine].sum() > 0 and t["state_weight"][s] > 0
            np.testing.assert_allclose(t["u_safe"][mine], np.broadcast_to(_fallback(ds, int(rows[s])), (int(mine.sum()), 2)), atol=1e-6)
            if head == "safe-set":  # the set loss's grid targets (the mlp head has none)
                assert not t["grid_admissible"][s].any() and t["grid_mask"][s].any()  # nothing admissible in its box
            else:
                assert "grid_admissible" not in t
            checked += 1
    assert checked > 20


def test_infeasible_drop_gives_those_states_no_action_or_set_weight(tmp_path, wall, monkeypatch):
    ds_path, _ = wall
    ds = open_dataset(ds_path)
    seen = _capture(monkeypatch)
    train([ds_path], tmp_path / "run", TrainConfig(epochs=1, batch_states=16, model=SAFE_SET, eval=FAST_EVAL, threads=1, infeasible="drop"), quiet=True)
    feasible = ds.read("feasible", slice(0, ds.n_transitions))
    dropped = [(t["state_weight"][~feasible[rows]], t["sample_weight"][~feasible[rows][t["sample_state"]]]) for _, rows, t in seen]
    assert sum(w.size for w, _ in dropped) > 20 and all(np.all(w == 0) and np.all(sw == 0) for w, sw in dropped)
    assert all(np.all(t["state_weight"][feasible[rows]] > 0) for _, rows, t in seen)


def test_logged_command_weighs_as_much_as_all_candidates_of_its_state(tmp_path, wall, monkeypatch):
    ds_path, _ = wall
    seen = _capture(monkeypatch)
    train([ds_path], tmp_path / "run", TrainConfig(epochs=1, batch_states=16, model=TINY_MODEL, eval=FAST_EVAL, threads=1), quiet=True)
    _, _, t = seen[0]
    for s in range(len(t["state_weight"])):
        w = t["sample_weight"][t["sample_state"] == s]
        assert w.size == 8 and w[0] == pytest.approx(w[1:].sum()) and w.sum() == pytest.approx(t["state_weight"][s])


def test_train_never_sees_a_held_out_episode_whatever_the_dataset_order(tmp_path, wall, monkeypatch):
    a, b = wall
    config = TrainConfig(epochs=2, batch_states=8, model=TINY_MODEL, eval=FAST_EVAL, threads=1, val_fraction=0.3)
    ab, ba = open_datasets([a, b]), open_datasets([b, a])
    split_ab, split_ba = make_split(ab, config), make_split(ba, config)
    assert split_ab.val_episodes == split_ba.val_episodes[::-1] and split_ab.train_episodes == split_ba.train_episodes[::-1]  # finding 6
    seen = _capture(monkeypatch)
    train([a, b], tmp_path / "run", config, quiet=True)
    val = [set(r.tolist()) for r in split_ab.rows(ab, "val")]
    trained = [set(), set()]
    for dataset, rows, _ in seen:
        for d, r in zip(dataset.tolist(), rows.tolist()):
            trained[d].add(r)
    train_rows = [set(r.tolist()) for r in split_ab.rows(ab, "train")]
    assert trained == train_rows  # every training state, once an epoch, and nothing else
    assert all(v and trained[d].isdisjoint(v) for d, v in enumerate(val))


def test_ddp_ranks_get_disjoint_blocks_covering_the_epoch():
    blocks = [(d, s, s + 5) for d in range(2) for s in range(0, 100, 5)]
    for world in (2, 3):
        parts = [_my_blocks(blocks, np.random.default_rng([0, 4]), Dist(rank, world)) for rank in range(world)]
        flat = [b for p in parts for b in p]
        assert len(flat) == len(set(flat)) == len(blocks) and set(flat) == set(blocks)
        assert max(len(p) for p in parts) - min(len(p) for p in parts) <= 1


def test_boundary_iou_scores_each_state_against_its_own_realisable_box(wall):
    """The untrained student is the clip onto the realisable box; IoU by hand with the teacher's rows and each state's box,
    on states (a fifth at rest: a in [0, 1]) spread over several chunks."""
    ds_path, _ = wall
    ds = open_dataset(ds_path)
    cfg = EvalConfig(boundary_states=9, grid=11, chunk_states=16)
    net = default_student(0, StudentConfig(image_height=16, image_width=32, **TINY_MODEL))
    rows = np.arange(40, 140)
    got = evaluate([ds], [rows], net=net, config=cfg)["boundary_iou"]
    scored = rows[np.linspace(0, rows.size - 1, 9).round().astype(int)]
    from student_edge.labels import teacher_of

    c = teacher_of(ds).constraints(ds.privileged(scored))
    a, w = np.meshgrid(np.linspace(-2.0, 1.0, 11), np.linspace(-1.5, 1.5, 11), indexing="ij")
    grid = np.stack([a.ravel(), w.ravel()], 1)
    ious = []
    for k, row in enumerate(scored):
        lo, hi = RobotLimits().action_box(np.array(float(ds.read("speed", [row])[0])), 0.1)
        live = np.isfinite(c.b[k])
        rows_hold = np.all(grid @ c.G[k, live].T - c.b[k, live] >= -1e-6 * (1 + np.abs(c.b[k, live])), axis=1)
        teacher = rows_hold & np.all((grid >= lo - 1e-9) & (grid <= hi + 1e-9), axis=1)
        untouched = np.linalg.norm(np.clip(grid, lo, hi) - grid, axis=1) <= 0.05
        union = (teacher | untouched).sum()
        ious.append((teacher & untouched).sum() / union if union else 1.0)
    speeds = ds.read("speed", scored)
    assert (speeds == 0).any() and (speeds > 0.5).any()  # the box differs between scored states
    assert got == pytest.approx(float(np.mean(ious)), abs=1e-12)


def test_train_cli_takes_the_head_and_the_infeasible_policy(tmp_path, wall, capsys):
    from dcbf.cli import main

    ds_path, _ = wall
    out = tmp_path / "cli"
    argv = ["train", str(ds_path), "--out", str(out), "--epochs", "1", "--batch-states", "16", "--width", "8", "--hidden", "32",
            "--threads", "1", "--quiet", "--head", "safe-set", "--infeasible", "drop", "--fresh-candidates", "3", "--aux-weight", "0"]
    assert main(argv) == 0
    net, meta = load_student(out / "student.pt")
    cfg = meta["report"]["train_config"]
    assert net.config.head == "safe-set" and net.config.aux_rays == 0
    assert (cfg["infeasible"], cfg["fresh_candidates"], cfg["aux_weight"]) == ("drop", 3, 0.0)


def test_state_weights_on_hand_built_states():
    """Six states, one per clause: moving + hard braking, moving + obstacle ahead, hard steering (decisive, 4); at rest
    (0.25); moving with an obstacle only to the side, and slow with hard braking (neither, 1)."""
    n = 6
    rows = labels.StateRows(np.zeros((n, 1, 2)), np.full((n, 1), -np.inf), np.zeros((n, 2)), np.ones((n, 2)), np.ones(n, bool), np.full((n, 2), np.nan))
    speed = np.array([0.5, 0.5, 0.1, 0.0, 0.5, 0.2])
    u_nom = np.array([[0.5, 0.0], [0.5, 0.0], [0.0, 0.0], [0.5, 0.0], [0.5, 0.0], [0.0, 0.0]])
    label = np.array([[-1.0, 0.0], [0.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.5, 0.0], [-2.0, 0.0]])
    ranges = np.full((n, 3), np.inf)
    ranges[1, 1] = 1.4  # ahead
    ranges[4, 0] = 0.5  # to the side
    ahead = np.array([False, True, False])
    w, decisive, rest = labels.state_weights(rows, speed, u_nom, label, ranges, ahead, -2.0, 1.5, 4.0, 0.25)
    assert w.tolist() == [4.0, 4.0, 4.0, 0.25, 1.0, 1.0]
    assert decisive.tolist() == [True, True, True, False, False, False] and rest.tolist() == [False, False, False, True, False, False]


def test_human_target_in_the_robot_frame_by_hand():
    """Robot at (1, 2) heading +y (psi = pi/2); human at (1, 5) moving +x at 1 m/s (0.1 m per 0.1 s stride):
    in R it is 3 m ahead (x forward) and moves to the robot's right (-y), scaled by 5 m and 1.5 m/s."""
    x = np.array([[1.0, 2.0, np.pi / 2, 0.0]])
    track = np.array([[[0.7, 5.0], [0.8, 5.0], [0.9, 5.0], [1.0, 5.0]]])
    np.testing.assert_allclose(labels.human_in_robot_frame(x, track, 0.1)[0], [3.0 / 5.0, 0.0, 0.0, -1.0 / 1.5], atol=1e-6)


def test_filled_teacher_rows_equal_the_rows_computed_per_batch(wall):
    ds = open_dataset(wall[0])
    n = ds.n_transitions
    rows = np.random.default_rng(3).permutation(n)[: n // 2]
    per_batch, filled = labels.teacher_rows_for(ds), labels.teacher_rows_for(ds)
    filled.fill(rows, chunk=7)
    assert filled._done.sum() == np.unique(rows).size  # exactly the rows asked for, nothing else
    for batch in np.array_split(rows, 5):
        a, b = per_batch.get(batch), filled.get(batch)
        for name in ("G", "b", "u_lo", "u_hi", "feasible", "fallback"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert (~filled.get(rows).feasible).any() and filled.get(rows).feasible.any()  # both kinds of state compared


def _hand_rows(n: int) -> labels.StateRows:
    """Feasible states with no teacher rows over a unit box (``state_weights`` reads only the arguments beside it)."""
    return labels.StateRows(np.zeros((n, 1, 2)), np.full((n, 1), -np.inf), np.zeros((n, 2)), np.ones((n, 2)), np.ones(n, bool), np.full((n, 2), np.nan))


def test_each_decisive_clause_is_pinned_by_a_hand_built_state():
    """decisive = (moving & (brake | near)) | steer, one state per way the clauses could be regrouped: an obstacle ahead
    decides only while moving (slow: 1; at rest: the rest weight), hard steering decides at any speed (slow: 4), and
    steering is the change from u_nom: a label that keeps u_nom's omega = 1.0 (>= 2/3 omega_max = 1.0) steers nothing.
    (a_min = -2, omega_max = 1.5: hard braking is a <= -1, hard steering |omega - omega_nom| >= 1.)"""
    n = 6
    speed = np.array([0.2, 0.0, 0.2, 0.0, 0.2, 0.5])
    u_nom = np.array([[0.5, 0.0], [0.5, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 1.0], [0.5, 1.0]])
    label = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 1.2], [0.0, -1.2], [0.0, 1.0], [0.5, 1.0]])
    ranges = np.full((n, 3), np.inf)
    ranges[:2, 1] = 0.5  # an obstacle straight ahead, well inside 1.5 m
    ahead = np.array([False, True, False])
    w, decisive, rest = labels.state_weights(_hand_rows(n), speed, u_nom, label, ranges, ahead, -2.0, 1.5, 4.0, 0.25)
    assert decisive.tolist() == [False, False, True, True, False, False]
    assert rest.tolist() == [False, True, False, False, False, False]
    assert w.tolist() == [1.0, 0.25, 4.0, 4.0, 1.0, 1.0]


@pytest.mark.parametrize("augment", [False, True])
def test_a_states_only_sample_carries_its_states_whole_weight(wall, augment):
    """Without fresh candidates, an infeasible state has no stored sample: the logged u_nom with its fallback is its only
    one and carries the state's whole weight (share 1, not ``logged_share``); with ``augment=False`` every feasible state
    also has only its logged sample. A state with more samples gives the logged one ``logged_share`` (0.5)."""
    from student_edge.data import load_states
    from student_edge import metrics

    ds = open_dataset(wall[0])
    rows = np.arange(0, 96)
    batch = load_states(ds, rows, augment=augment)
    grid = metrics.action_grid(np.array([-2.0, -1.5]), np.array([1.0, 1.5]), 5)
    t = labels.batch_targets(batch, [labels.teacher_rows_for(ds)], grid, np.random.default_rng(0), fresh=0, infeasible="fallback", logged_share=0.5,
                             decisive_weight=4.0, rest_weight=0.25, u_min=np.array([-2.0, -1.5]), u_max=np.array([1.0, 1.5]))
    feasible = ds.read("feasible", rows).astype(bool)
    counts = np.bincount(t["sample_state"], minlength=rows.size)
    only = np.flatnonzero(counts == 1)
    assert (~feasible).sum() > 5 and set(np.flatnonzero(~feasible)) <= set(only)
    if not augment:
        assert only.tolist() == list(range(rows.size))
    for s in only:
        np.testing.assert_allclose(t["sample_weight"][t["sample_state"] == s], [t["state_weight"][s]], rtol=1e-6)
    assert set(np.unique(t["state_weight"])) >= {0.25, 1.0, 4.0}  # every kind of state weight checked
    more = np.flatnonzero(counts > 1)
    assert more.size > 0 if augment else more.size == 0
    for s in more:
        w = t["sample_weight"][t["sample_state"] == s]
        assert w[0] == pytest.approx(0.5 * t["state_weight"][s]) and w.sum() == pytest.approx(t["state_weight"][s])
