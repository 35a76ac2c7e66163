"""Training: the student learns an image-dependent rule, runs are deterministic and resumable, held-out episodes stay out."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from student_synthetic import FAST_EVAL, TINY_MODEL, write_blob_dataset

from student_edge.checkpoint import load_student, read_checkpoint
from student_edge.evaluate import evaluate
from student_edge.train import TrainConfig, make_split, open_datasets, train


def test_student_learns_the_image_rule_and_beats_pass_through(blob):
    """Brake-when-red-blob: the label depends on the image only, so only a student that reads it can score."""
    ds_path, run, student, config = blob
    net, meta = load_student(student)
    datasets = open_datasets([ds_path])
    val_rows = make_split(datasets, config).rows(datasets, "val")
    learned = evaluate(datasets, val_rows, net=net, config=FAST_EVAL)
    passthrough = evaluate(datasets, val_rows, filter_name="passthrough", config=FAST_EVAL)
    assert learned["teacher_interventions"] > 20  # the held-out part has braking states to learn
    assert learned["recall"] > 0.9 and learned["precision"] > 0.7
    assert learned["mse"] < 0.05 * passthrough["mse"]
    assert learned["action_error_intervened"] < 0.2 < passthrough["action_error_intervened"]
    assert learned["visibility_accuracy"] > 0.9 and learned["visibility_accuracy"] > learned["visibility_majority"] + 0.2
    # the blob's "human" stands 50 m away: every visible state is in the last distance band, and found there
    assert learned["visibility_recall_>8m"] > 0.9 and learned["visibility_recall_0-1.5m"] is None
    assert learned["visibility_fpr_>8m"] < 0.1 and learned["visibility_fpr_0-1.5m"] is None
    assert passthrough["recall"] == 0.0
    # the report in the checkpoint is these held-out numbers
    assert meta["trained"] and meta["report"]["held_out"]["mse"] == pytest.approx(learned["mse"], rel=1e-5)


def test_run_folder_holds_logs_and_a_self_describing_checkpoint(blob):
    ds_path, run, student, config = blob
    rows = (run / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + config.epochs and "val_boundary_iou" in rows[0] and "states_per_s" in rows[0]
    assert any(p.name.startswith("events.out.tfevents") for p in (run / "tb").iterdir())
    net, meta = load_student(student)
    from teacher_drake.dataset.store import open_dataset

    ds = open_dataset(ds_path)
    assert meta["dataset_config_hash"] == ds.config_hash
    assert (meta["image_height"], meta["image_width"]) == ds.image_shape and meta["history_stride"] == ds.history_stride
    assert meta["model_config"]["image_height"] == 16 and meta["model_config"]["width"] == 8
    for key in ("control_period_s", "a_min", "a_max", "omega_max", "fov_deg", "package_version"):
        assert key in meta
    assert "train_state" not in read_checkpoint(student)
    assert os.path.getsize(student) < 4 * 2**20
    # a checkpoint reloads to the same function
    net2, _ = load_student(student)
    frames = torch.from_numpy(ds.history_frames(np.arange(5)))
    speed = torch.from_numpy(ds.read("speed", np.arange(5)))[:, None]
    u = torch.from_numpy(ds.read("u_nom", np.arange(5)))
    assert torch.equal(net(frames, speed, u), net2(frames, speed, u))


def test_held_out_episodes_never_reach_training(tmp_path, blob):
    ds_path, run, _, config = blob
    saved = json.loads((run / "config.json").read_text())["split"]
    assert set(saved["train_episodes"][0]).isdisjoint(saved["val_episodes"][0]) and saved["val_episodes"][0]
    from student_edge import data as sdata

    datasets = open_datasets([ds_path])
    for variant in (config, TrainConfig(data_fraction=0.5), TrainConfig(sources="il")):
        split = make_split(datasets, variant)
        assert split.val_episodes == [saved["val_episodes"][0]]  # the ablations score on the same episodes
        val_rows = set(split.rows(datasets, "val")[0].tolist())
        blocks = sdata.episode_blocks(datasets[0], split.train_episodes[0], 7)
        streamed = [r for buf in sdata.stream(datasets, blocks, buffer_blocks=3, rng=np.random.default_rng(1), augment=True) for r in buf.rows.tolist()]
        assert streamed and val_rows.isdisjoint(streamed)


def _tiny(tmp_path: Path):
    return write_blob_dataset(tmp_path / "tiny", n_episodes=4, steps=10, height=16, width=32, n_aug=1, seed=3)


def _weights(path: Path) -> dict:
    return read_checkpoint(path)["state_dict"]


def test_training_is_deterministic_for_a_seed_and_resume_continues_exactly(tmp_path):
    ds = _tiny(tmp_path)
    config = TrainConfig(epochs=2, batch_states=8, model=TINY_MODEL, eval=FAST_EVAL, threads=1)
    a = train([ds], tmp_path / "a", config, quiet=True)
    b = train([ds], tmp_path / "b", config, quiet=True)
    wa, wb = _weights(a), _weights(b)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    # stopped after epoch 1 (as a crash would), then resumed
    partial = train([ds], tmp_path / "c", config, quiet=True, stop_after_epoch=1)
    assert partial.name == "last.pt" and not (tmp_path / "c" / "student.pt").exists()
    resumed = train([ds], tmp_path / "c", config, resume=True, quiet=True)
    wc = _weights(tmp_path / "c" / "last.pt")
    wa_last = _weights(tmp_path / "a" / "last.pt")
    assert all(torch.equal(wa_last[k], wc[k]) for k in wa_last)
    assert len((tmp_path / "c" / "metrics.csv").read_text().splitlines()) == 3
    assert resumed.exists()
    other = train([ds], tmp_path / "d", TrainConfig(epochs=1, batch_states=8, model=TINY_MODEL, eval=FAST_EVAL, seed=1), quiet=True)
    assert not torch.equal(_weights(other)["encoder.stem.weight"], wa["encoder.stem.weight"])


def test_run_folder_misuse_is_refused(tmp_path):
    ds = _tiny(tmp_path)
    config = TrainConfig(epochs=1, batch_states=8, model=TINY_MODEL, eval=FAST_EVAL)
    with pytest.raises(ValueError, match="nothing to resume"):
        train([ds], tmp_path / "r", config, resume=True, quiet=True)
    train([ds], tmp_path / "r", config, quiet=True)
    with pytest.raises(ValueError, match="--resume"):
        train([ds], tmp_path / "r", config, quiet=True)
    with pytest.raises(ValueError, match="other settings"):
        train([ds], tmp_path / "r", TrainConfig(epochs=1, batch_states=8, lr=0.1, model=TINY_MODEL, eval=FAST_EVAL), resume=True, quiet=True)
    with pytest.raises(ValueError, match="keeps no training episode"):
        train([ds], tmp_path / "s", TrainConfig(sources="vint"), quiet=True)
    with pytest.raises(ValueError, match="not allowed"):
        TrainConfig(model={"image_height": 40})


def test_ddp_with_two_gloo_processes(tmp_path):
    """torchrun with two CPU processes: gradients averaged over gloo, rank 0 writes the student."""
    ds = _tiny(tmp_path)
    out = tmp_path / "ddp"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
        "-m", "dcbf.cli", "train", str(ds), "--out", str(out), "--epochs", "1", "--batch-states", "4",
        "--width", "8", "--hidden", "32", "--threads", "1", "--quiet",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    _, meta = load_student(out / "student.pt")
    assert meta["report"]["world_size"] == 2
    assert meta["report"]["held_out"]["samples"] > 0


def test_init_starts_from_a_checkpoint_and_refuses_another_architecture(tmp_path, blob):
    """--init: fine-tuning starts where the given student ended (a DAgger round), not from fresh weights."""
    ds_path, _, student, config = blob
    datasets = open_datasets([ds_path])
    base = evaluate(datasets, make_split(datasets, config).rows(datasets, "val"), net=load_student(student)[0], config=FAST_EVAL)
    tuned_cfg = TrainConfig(epochs=1, batch_states=16, lr=1e-5, val_fraction=0.2, model=TINY_MODEL, eval=FAST_EVAL, threads=1, init=str(student))
    tuned = train([ds_path], tmp_path / "tuned", tuned_cfg, quiet=True)
    fresh = train([ds_path], tmp_path / "fresh", TrainConfig(**{**tuned_cfg.to_dict(), "init": "", "eval": FAST_EVAL}), quiet=True)
    held = lambda p: load_student(p)[1]["report"]["held_out"]["mse"]  # noqa: E731
    # one epoch at a tiny learning rate keeps the trained student's quality (batch-norm statistics move a little);
    # from fresh weights it is far worse
    assert held(tuned) < 1.5 * base["mse"]
    assert held(fresh) > 5 * held(tuned)
    # the report names the starting weights by their hash (a 'student:SCENE' spec means another file once one ships)
    from teacher_drake.provenance import file_sha256

    assert load_student(tuned)[1]["report"]["init_sha256"] == file_sha256(student)
    assert load_student(fresh)[1]["report"]["init_sha256"] is None
    with pytest.raises(ValueError, match="model differs"):
        train([ds_path], tmp_path / "wide", TrainConfig(epochs=1, model={**TINY_MODEL, "width": 4}, eval=FAST_EVAL, init=str(student)), quiet=True)


def test_training_loss_weighs_each_sample_and_each_state_by_hand():
    """Two states, one sample each: squared errors 1 and 2; sample weights [1, 0] give an action term of 1 (the
    unweighted mean would be 1.5). The set term with state weights [1, 0] is the first state's set loss alone, however
    wrong the second state's half-plane is (its labels flipped: the term does not move)."""
    from student_edge.model import SafeSet
    from student_edge.safe_set import set_loss
    from student_edge.train import training_loss

    u_out = torch.tensor([[0.0, 0.0], [1.0, 1.0]])
    t = {
        "u_safe": torch.tensor([[1.0, 0.0], [0.0, 0.0]]),
        "sample_weight": torch.tensor([1.0, 0.0]),
        "state_weight": torch.tensor([1.0, 0.0]),
        "visible": torch.tensor([1.0, 0.0]),
        "grid_mask": torch.ones(2, 3, dtype=torch.bool),
        "u_lo": torch.tensor([[-2.0, -1.5], [-2.0, -1.5]]),  # no label on the box's edge: the raw output is what is fitted
        "u_hi": torch.tensor([[2.0, 1.5], [2.0, 1.5]]),
    }
    logits = torch.tensor([2.0, -1.0])
    grid_z = torch.tensor([[-0.5, 0.0], [0.0, 0.0], [0.5, 0.0]])
    # one half-plane per state, z_a >= 0.25 (unit normal along a): the grid point z_a = 0.5 alone is admissible
    pred = SafeSet(torch.tensor([[[1.0, 0.0]], [[1.0, 0.0]]]), torch.tensor([[0.25], [0.25]]), torch.zeros(2, 1))
    right = torch.tensor([[False, False, True], [False, False, True]])
    config = TrainConfig(vis_weight=0.05, set_weight=1.0)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, t["visible"])

    _, mlp_terms = training_loss((u_out, logits, None, {}), t, grid_z, config)
    assert float(mlp_terms["action"]) == pytest.approx(1.0, abs=1e-6)

    total, terms = training_loss((u_out, logits, pred, {}), {**t, "grid_admissible": right}, grid_z, config)
    first = set_loss(pred.normal[:1], pred.offset[:1], grid_z, right[:1], t["grid_mask"][:1])
    assert float(terms["set"]) == pytest.approx(float(first[0]), rel=1e-6)
    assert float(total) == pytest.approx(1.0 + 0.05 * float(bce) + float(first[0]), rel=1e-6)
    wrong = right.clone()
    wrong[1] = ~wrong[1]  # the weight-0 state's labels contradict its half-plane
    _, moved = training_loss((u_out, logits, pred, {}), {**t, "grid_admissible": wrong}, grid_z, config)
    assert float(moved["set"]) == pytest.approx(float(terms["set"]), rel=1e-6)
    both = set_loss(pred.normal, pred.offset, grid_z, wrong, t["grid_mask"])
    assert float(both[1]) > 10.0 * float(both[0])  # the second state's loss is large: a mean over states would move


def test_the_split_follows_split_seed_not_the_training_seed(tmp_path):
    """Runs of different seeds are scored on the same held-out episodes: the split is keyed by ``split_seed`` alone."""
    ds = write_blob_dataset(tmp_path / "six", n_episodes=6, steps=2, n_aug=1, seed=0)
    datasets = open_datasets([ds])
    base = make_split(datasets, TrainConfig(seed=0, split_seed=0, val_fraction=0.3))
    other_seed = make_split(datasets, TrainConfig(seed=1, split_seed=0, val_fraction=0.3))
    other_split = make_split(datasets, TrainConfig(seed=0, split_seed=1, val_fraction=0.3))
    assert other_seed.val_episodes == base.val_episodes and other_seed.train_episodes == base.train_episodes
    assert other_split.val_episodes != base.val_episodes  # the seed that matters changes it


def test_fresh_candidates_are_drawn_anew_every_epoch(tmp_path, monkeypatch):
    """One training episode of 8 states, one batch an epoch in the same order (a run of 16 covers it): both epochs
    see the same states with the same logged u_nom, and every state's 7 fresh candidates differ between the epochs."""
    from student_edge import labels

    ds = write_blob_dataset(tmp_path / "two", n_episodes=2, steps=8, n_aug=1, seed=0)
    seen = []
    original = labels.batch_targets

    def spy(batch, *args, **kwargs):
        out = original(batch, *args, **kwargs)
        seen.append((batch.rows.copy(), out))
        return out

    monkeypatch.setattr(labels, "batch_targets", spy)
    config = TrainConfig(epochs=2, batch_states=16, run_states=16, model=TINY_MODEL, eval=FAST_EVAL, threads=1, fresh_candidates=7, aux_weight=0.0)
    train([ds], tmp_path / "run", config, quiet=True)
    assert len(seen) == 2  # one batch per epoch
    (rows0, t0), (rows1, t1) = seen
    assert rows0.size == 8 and np.array_equal(rows0, rows1)
    u0, u1 = t0["u"].reshape(8, 8, 2), t1["u"].reshape(8, 8, 2)
    np.testing.assert_array_equal(u0[:, 0], u1[:, 0])  # the logged u_nom
    assert all(np.any(u0[s, 1:] != u1[s, 1:]) for s in range(8))
