"""Issue 38's training infrastructure: the fixed held-out subsample, the curves CSV, the stopping rule, mid-epoch resume."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from student_synthetic import FAST_EVAL, TINY_MODEL, write_blob_dataset, write_wall_dataset

from student_edge import train as train_module
from student_edge.checkpoint import read_checkpoint
from student_edge.train import TrainConfig, make_split, open_datasets, train


def _data(tmp_path: Path) -> Path:
    """6 episodes of 12 states: about 2 held out (24 states), the rest trained on."""
    return write_blob_dataset(tmp_path / "data", n_episodes=6, steps=12, height=16, width=32, n_aug=1, seed=5)


def _config(**kw) -> TrainConfig:
    base = dict(epochs=2, batch_states=4, block_rows=4, buffer_blocks=1, run_states=2, model=TINY_MODEL, eval=FAST_EVAL, threads=1,
                val_fraction=0.3, val_subsample=6, patience=0)
    return TrainConfig(**{**base, **kw})


def test_the_held_out_subsample_is_one_fixed_set_disjoint_from_training(tmp_path, monkeypatch):
    """Every epoch scores the same held-out states, fewer than all of them and none trained on; the end scores them all."""
    ds = _data(tmp_path)
    scored = []
    original = train_module.HeldOut.score

    def spy(self, *args, **kwargs):
        scored.append([r.copy() for r in self.rows])
        return original(self, *args, **kwargs)

    monkeypatch.setattr(train_module.HeldOut, "score", spy)
    config = _config(epochs=3, hold_every_epoch=False)  # the hold-still rows: the next test
    train([ds], tmp_path / "run", config, quiet=True)
    datasets = open_datasets([ds])
    split = make_split(datasets, config)
    val, trained = split.rows(datasets, "val")[0], split.rows(datasets, "train")[0]
    per_epoch, final = scored[:3], scored[3]
    assert len(scored) == 4
    assert all(np.array_equal(e[0], per_epoch[0][0]) for e in per_epoch)  # the same set every epoch
    sub = per_epoch[0][0]
    assert 0 < sub.size < val.size and set(sub) <= set(val) and set(sub).isdisjoint(trained)
    assert np.array_equal(final[0], val)  # the best epoch on the full held-out set
    # the draw is fixed by the split seed, not the training seed
    assert np.array_equal(train_module.sdata.held_out_subsample([val], 6, 2, config.split_seed)[0], sub)


def test_every_epoch_scores_holding_still_on_every_held_out_state_at_rest_or_slow_near_an_obstacle(tmp_path):
    """The per-epoch rows' hold-still metrics are the full held-out set's (the same weights scored on every state they
    count), while the rest of the row is the subsample's; without ``hold_every_epoch`` the subsample sees fewer."""
    ds = write_wall_dataset(tmp_path / "wall", n_episodes=6, steps=12, seed=5)
    hold = ("val_logged_rest_near_states", "val_logged_slow_near_states")
    shares = ("val_logged_rest_creep_share", "val_logged_rest_yaw_share", "val_logged_rest_a_deployed", "val_logged_slow_brake_error")
    for every_epoch in (True, False):
        out = tmp_path / f"run-{every_epoch}"
        train([ds], out, _config(epochs=2, val_subsample=6, full_every=1, hold_every_epoch=every_epoch), quiet=True)
        rows = list(csv.DictReader((out / "metrics.csv").open()))
        for epoch in ("1", "2"):
            sub, full = (next(r for r in rows if r["epoch"] == epoch and r["row"] == kind) for kind in ("epoch", "full"))
            assert int(sub["held_out_states"]) < int(full["held_out_states"])
            if every_epoch:
                assert [sub[k] for k in hold] == [full[k] for k in hold] and int(full[hold[0]]) > 0
                assert [float(sub[k]) for k in shares] == pytest.approx([float(full[k]) for k in shares], abs=1e-6)
                assert sub["val_logged_mse"] != full["val_logged_mse"]  # the rest of the row: the subsample
            else:
                assert sum(int(sub[k]) for k in hold) < sum(int(full[k]) for k in hold)


EXPECTED_COLUMNS = [
    "epoch", "row", "held_out_set", "held_out_states",
    "train_loss", "train_action_mse", "train_vis_bce", "lr", "states_per_s", "samples_per_s", "wall_s",
    "val_selection_score", "val_loss", "val_logged_mse", "val_mse", "val_precision", "val_recall", "val_logged_precision", "val_logged_recall",
    "val_action_error_intervened", "val_action_error_untouched", "val_boundary_iou", "val_visibility_accuracy", "val_visibility_majority",
    "val_visibility_recall_0-1.5m", "val_visibility_recall_1.5-2.5m", "val_visibility_recall_2.5-3.5m", "val_visibility_recall_3.5-4.5m",
    "val_visibility_recall_4.5-6m", "val_visibility_recall_6-8m", "val_visibility_recall_>8m",
    "val_visibility_fpr_0-1.5m", "val_visibility_fpr_1.5-2.5m", "val_visibility_fpr_2.5-3.5m", "val_visibility_fpr_3.5-4.5m",
    "val_visibility_fpr_4.5-6m", "val_visibility_fpr_6-8m", "val_visibility_fpr_>8m",
    "val_logged_rest_near_states", "val_logged_rest_creep_share", "val_logged_rest_yaw_share", "val_logged_rest_a_deployed",
    "val_logged_rest_a_label", "val_logged_rest_yaw_deployed", "val_logged_rest_yaw_label", "val_logged_slow_near_states",
    "val_logged_slow_brake_error", "val_logged_slow_brake_abs_error",
    "epochs_without_gain", "best_epoch", "stopped",
]


def test_the_curves_csv_has_its_columns_and_marks_subsample_and_full_rows(tmp_path):
    ds = _data(tmp_path)
    train([ds], tmp_path / "run", _config(), quiet=True)
    with (tmp_path / "run" / "metrics.csv").open() as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert reader.fieldnames == EXPECTED_COLUMNS
    assert [(r["epoch"], r["row"], r["held_out_set"]) for r in rows[:2]] == [("1", "epoch", "subsample"), ("2", "epoch", "subsample")]
    final = rows[2]
    assert len(rows) == 3 and final["row"] == "final" and final["held_out_set"] == "full" and final["epoch"] == final["best_epoch"]
    assert int(final["held_out_states"]) > int(rows[0]["held_out_states"]) == 6
    assert float(final["val_visibility_recall_>8m"]) >= 0.0 and rows[0]["val_logged_rest_near_states"] != ""
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["held_out"]["states"] == int(final["held_out_states"])  # the report holds the full-set numbers
    # shippable beside a student
    from student_edge.curves import ship_curves

    (tmp_path / "pretrained").mkdir()
    shipped = ship_curves(tmp_path / "run", tmp_path / "pretrained", "blob")
    assert shipped.name == "blob.curves.csv" and shipped.read_text() == (tmp_path / "run" / "metrics.csv").read_text()


def test_full_every_scores_every_held_out_state_beside_the_subsample_and_checks_the_best_epoch(tmp_path):
    ds = _data(tmp_path)
    train([ds], tmp_path / "run", _config(epochs=3, full_every=1), quiet=True)
    rows = list(csv.DictReader((tmp_path / "run" / "metrics.csv").open()))
    assert [(r["epoch"], r["row"], r["held_out_set"]) for r in rows[:6]] == [
        ("1", "epoch", "subsample"), ("1", "full", "full"), ("2", "epoch", "subsample"), ("2", "full", "full"),
        ("3", "epoch", "subsample"), ("3", "full", "full")]
    final, full = rows[6], {int(r["epoch"]): r for r in rows if r["row"] == "full"}
    assert final["row"] == "final" and len(rows) == 7
    assert all(int(r["held_out_states"]) == int(final["held_out_states"]) > 6 for r in full.values())
    # the best epoch's full row scored the same weights on the same states as the final row
    assert float(full[int(final["epoch"])]["val_selection_score"]) == pytest.approx(float(final["val_selection_score"]), rel=1e-6)
    check = json.loads((tmp_path / "run" / "report.json").read_text())["best_epoch_check"]
    by_full = min(full, key=lambda e: (float(full[e]["val_selection_score"]), e))
    assert check["epochs"] == [1, 2, 3] and check["subsample_best"] == int(final["epoch"]) and check["full_best"] == by_full
    assert check["agree"] == (by_full == int(final["epoch"]))


def test_best_epoch_check_by_hand_and_full_rows_survive_a_redone_epoch(tmp_path):
    from student_edge.curves import CurveLog, best_epoch_check, read_rows

    def row(epoch, kind, score):
        return {"epoch": epoch, "row": kind, "held_out_set": "full" if kind == "full" else "subsample", "val_selection_score": score}

    log = CurveLog(tmp_path)
    for e, sub, full in [(1, 3.0, 3.1), (2, 1.0, 2.0), (3, 2.0, 1.5), (4, 1.0, 1.5)]:
        log.write(row(e, "epoch", sub))
        log.write(row(e, "full", full))
    log.write(row(3, "epoch", 0.5))  # epoch 3 redone (a resumed run): its rows and later ones go, earlier full rows stay
    rows = read_rows(log.path)
    assert [(r["epoch"], r["row"]) for r in rows] == [("1", "epoch"), ("1", "full"), ("2", "epoch"), ("2", "full"), ("3", "epoch")]
    log.write(row(3, "full", 1.5))
    log.write(row(4, "epoch", 0.5))
    log.write(row(4, "full", 1.5))
    check = best_epoch_check(read_rows(log.path))
    # subsample: epoch 3 (0.5, the first of a tie with 4); full: epoch 3 (1.5, the first of a tie with 4)
    assert check == {"epochs": [1, 2, 3, 4], "subsample_best": 3, "full_best": 3, "agree": True,
                     "full_score_of_subsample_best": 1.5, "full_score_best": 1.5}
    log.write(row(4, "full", 1.0))  # replaces epoch 4's full row
    assert [(r["epoch"], r["val_selection_score"]) for r in read_rows(log.path) if r["row"] == "full"] == [("1", "3.1"), ("2", "2.0"), ("3", "1.5"), ("4", "1.0")]
    check = best_epoch_check(read_rows(log.path))
    assert (check["full_best"], check["agree"], check["full_score_of_subsample_best"]) == (4, False, 1.5)
    assert best_epoch_check([row(1, "epoch", 1.0)]) is None
    log.close()


@pytest.mark.parametrize("scores, stopped_after", [
    ([3.0, 2.0, 2.5, 2.4, 1.0, 0.5, 0.4, 0.3], 4),  # epochs 3 and 4 bring no gain: stop after 4
    ([3.0, 2.0, 2.5, 1.9, 2.0, 2.1, 0.1, 0.1], 6),  # a gain at epoch 4 restarts the count: not before 6
    ([3.0, 2.0, 1.0, 0.9, 0.8, 0.7, 0.6, 0.5], 8),  # always improving: the budget ends it
    ([1.0, 2.0, 2.5, 0.9, 1.0, 1.1, 0.5, 0.4], 6),  # no gain in epochs 2-3, but before min_epochs (4): on to a gain at 4, stop after 6
])
def test_the_stopping_rule_stops_after_patience_epochs_without_gain_and_not_before(tmp_path, monkeypatch, scores, stopped_after):
    ds = _data(tmp_path)
    script = iter(scores + [0.0])  # the last: the final full-set row's score
    monkeypatch.setattr(train_module, "selection_score", lambda held: next(script))
    train([ds], tmp_path / "run", _config(epochs=8, patience=2, val_subsample=0), quiet=True)
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    best = int(np.argmin(scores[:stopped_after])) + 1
    assert report["epochs_done"] == stopped_after and report["best_epoch"] == best
    assert report["stopped"] == {"reason": "patience" if stopped_after < 8 else "epochs", "after_epoch": stopped_after, "patience": 2, "max_epochs": 8}
    rows = list(csv.DictReader((tmp_path / "run" / "metrics.csv").open()))
    assert [r["stopped"] for r in rows] == [""] * (stopped_after - 1) + [report["stopped"]["reason"]]
    assert rows[-1]["best_epoch"] == str(best)


def test_a_run_killed_mid_epoch_and_resumed_ends_with_the_uninterrupted_weights(tmp_path):
    """Stopped before the third buffer of the second epoch (as a kill after that mid-epoch checkpoint), then resumed. The
    wall dataset's labels come from the real teacher, so the fresh candidates drawn per batch move the weights."""
    ds = write_wall_dataset(tmp_path / "wall", n_episodes=6, steps=12, seed=5)
    # buffers of 8 states, two batches each (so a buffer's shuffle matters), fresh candidates drawn every batch
    config = _config(epochs=2, buffer_blocks=2, checkpoint_s=0.0, fresh_candidates=3, aux_weight=0.5)
    train([ds], tmp_path / "whole", config, quiet=True)
    stopped = train([ds], tmp_path / "killed", config, quiet=True, stop_at=(1, 2))
    state = read_checkpoint(stopped)["train_state"]
    assert stopped.name == "last.pt" and state["epoch"] == 1 and json.loads(state["mid_epoch_json"])["buffer"] == 2
    train([ds], tmp_path / "killed", config, quiet=True, resume=True)
    a, b = (read_checkpoint(tmp_path / f / "last.pt")["state_dict"] for f in ("whole", "killed"))  # the final weights (student.pt: the best)
    assert any(not torch.equal(a[k], read_checkpoint(stopped.with_name("best.pt"))["state_dict"][k]) for k in a)  # training moved on
    for k in a:
        torch.testing.assert_close(b[k], a[k], atol=1e-6, rtol=0)
    la, lb = (list(csv.DictReader((tmp_path / f / "metrics.csv").open())) for f in ("whole", "killed"))
    assert [r["row"] for r in lb] == [r["row"] for r in la]
    assert [float(r["train_loss"]) for r in lb if r["row"] == "epoch"] == pytest.approx([float(r["train_loss"]) for r in la if r["row"] == "epoch"], abs=1e-6)


def test_plot_curves_writes_a_png_from_a_csv(tmp_path):
    from dcbf.cli import main

    ds = _data(tmp_path)
    train([ds], tmp_path / "run", _config(), quiet=True)
    png = tmp_path / "curves.png"
    assert main(["plot", "curves", str(tmp_path / "run" / "metrics.csv"), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
