"""Perception targets and encoders: the visibility label is the teacher's "seen" (any of the three frames), the
image-space target marks the human's columns, the stride-4 encoder keeps a finer grid, old files still load."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from student_synthetic import FAST_EVAL, PUBLISHED, TINY_MODEL, write_blob_dataset

from student_edge import data as sdata
from student_edge import labels
from student_edge.checkpoint import load_student
from student_edge.model import StudentConfig, StudentNet, default_student
from student_edge.train import TrainConfig, make_split, open_datasets, train
from teacher_drake.cbf.perception import estimate_human
from teacher_drake.dataset.store import open_dataset


@pytest.fixture(scope="module")
def blob_data(tmp_path_factory):
    return write_blob_dataset(tmp_path_factory.mktemp("blob37") / "data", n_episodes=10, steps=24, n_aug=0, seed=3)


def test_visibility_label_is_the_teachers_seen_and_counts_a_sighting_at_t_minus_2D_only(blob_data):
    ds = open_dataset(blob_data)
    rows = np.arange(ds.n_transitions)
    block = sdata.load_states(ds, rows, augment=False)
    b = ds.privileged(rows)
    seen = estimate_human(b.human_track, b.human_visible, b.stride_s, b.history_age_s).seen
    np.testing.assert_array_equal(block.visible, seen)
    only_oldest = np.all(b.human_visible == [True, False, False], axis=1)
    assert only_oldest.sum() >= 5 and np.all(block.visible[only_oldest])


def test_human_columns_are_the_columns_the_box_overlaps():
    box = np.array([[10.3, 12.6, 0.0, 5.0], [10.0, 12.0, 1.0, 2.0], [5.5, 5.5, 3.0, 3.0], [np.nan] * 4, [-0.0, 0.4, 0.0, 1.0]])
    cols = labels.human_columns(box, 16)
    assert cols.shape == (5, 16) and cols.dtype == np.float32
    assert [np.flatnonzero(c).tolist() for c in cols] == [[10, 11, 12], [10, 11], [5], [], [0]]


def test_image_head_learns_the_blob_columns_from_each_frame(blob_data, tmp_path):
    """The image-space target trains a head that finds the blob's columns in each frame; without the target the same
    head (untrained) finds none."""
    config = TrainConfig(epochs=20, patience=0, batch_states=16, lr=3e-3, val_fraction=0.2, model=TINY_MODEL, eval=FAST_EVAL, threads=1,
                         **{**PUBLISHED, "aux_weight": 0.0}, image_weight=1.0)
    net, _ = load_student(train([blob_data], tmp_path / "run", config, quiet=True))
    assert net.config.aux_image
    datasets = open_datasets([blob_data])
    block = sdata.load_states(datasets[0], make_split(datasets, config).rows(datasets, "val")[0], augment=False)
    with torch.no_grad():
        logits = net.aux_outputs(net.encode(torch.from_numpy(block.frames)))["columns"].numpy()
    target = labels.human_columns(block.human_box, block.frames.shape[3]) > 0.5
    assert target.any(axis=2).sum() > 20  # held-out frames with a blob
    framed = target.any(axis=2)
    # where a blob shows, the most confident column lies on it (chance: 5 of 32 columns)
    peak = logits.argmax(axis=2)[framed]
    hit = np.take_along_axis(target[framed], peak[:, None], axis=1)[:, 0]
    assert hit.mean() > 0.6, hit.mean()
    # and a frame without a blob scores below 0 in every column, one with a blob above 0 on it (medians)
    assert np.median(logits.max(axis=2)[~framed]) < 0.0 < np.median(logits.max(axis=2)[framed])


def test_image_head_is_not_in_the_exported_file(tmp_path):
    import onnx

    from export.writer import export_student
    from student_edge.checkpoint import default_meta, save_checkpoint

    net = default_student(0, StudentConfig(aux_image=True))
    frames = torch.randint(0, 255, (2, 3, 40, 80, 3), dtype=torch.uint8)
    assert net.aux_outputs(net.encode(frames))["columns"].shape == (2, 3, 80)
    meta = {k: v for k, v in default_meta(net.config).items() if k not in ("model_config", "package_version", "report")}
    ckpt = save_checkpoint(tmp_path / "s.pt", net, model_config=net.config, dataset_meta=meta)
    export_student(str(ckpt), tmp_path / "s.onnx")
    model = onnx.load(tmp_path / "s.onnx")
    assert [o.name for o in model.graph.output] == ["u_safe"] and [i.name for i in model.graph.input] == ["frames", "speed", "u_nom"]
    assert not any("image_head" in t.name for t in model.graph.initializer)
    assert any("encoder" in t.name for t in model.graph.initializer)


def test_stride_4_encoder_keeps_a_grid_twice_as_fine_with_the_same_layers():
    coarse, fine = StudentNet(StudentConfig()), StudentNet(StudentConfig(grid_stride=4))
    assert coarse.encoder.grid == (5, 10) and fine.encoder.grid == (10, 20)
    shapes = lambda net: {k: v.shape for k, v in net.state_dict().items() if not k.startswith("encoder.linear")}  # noqa: E731
    assert shapes(coarse) == shapes(fine)
    assert fine.encoder.linear.in_features == 4 * coarse.encoder.linear.in_features
    frames = torch.randint(0, 255, (2, 3, 40, 80, 3), dtype=torch.uint8)
    assert fine(frames, torch.zeros(2, 1), torch.zeros(2, 2)).shape == (2, 2)
    with pytest.raises(ValueError, match="grid_stride"):
        StudentConfig(grid_stride=2)


def test_a_student_written_before_the_grid_option_loads_as_stride_8(tmp_path):
    """A file of the shipped format from before ``grid_stride`` and ``aux_image`` (the 2026-12-15 to -18 students):
    its model_config lacks both, and it loads as the stride-8 encoder it was."""
    from student_edge.checkpoint import default_meta, read_checkpoint, save_checkpoint

    torch.manual_seed(0)
    old = StudentNet(StudentConfig())
    path = save_checkpoint(tmp_path / "old.pt", old, model_config=old.config, dataset_meta=default_meta(old.config))
    record = read_checkpoint(path)
    for config in (record["model_config"], record["meta"]["model_config"]):
        del config["grid_stride"], config["aux_image"]
    torch.save(record, path)
    net, _ = load_student(path)
    assert net.config.grid_stride == 8 and net.encoder.grid == (5, 10)
    frames = torch.randint(0, 256, (2, 3, 40, 80, 3), dtype=torch.uint8)
    speed, u_nom = torch.full((2, 1), 0.4), torch.tensor([[0.5, 0.2], [-1.0, 0.0]])
    assert torch.equal(net(frames, speed, u_nom), old(frames, speed, u_nom))


def test_a_version_1_dataset_reads_without_boxes_and_cannot_be_extended(blob_data, tmp_path):
    import json
    import shutil

    from student_edge.train import student_config_for
    from teacher_drake.dataset.store import META_FILE, DatasetError, DatasetWriter, EpisodeData

    old = tmp_path / "v1"
    shutil.copytree(blob_data, old)
    meta = json.loads((old / META_FILE).read_text())
    (old / META_FILE).write_text(json.dumps({**meta, "schema_version": 1}))
    shutil.rmtree(old / "store.zarr" / "human_box")
    ds = open_dataset(old)
    assert ds.schema_version == 1
    block = sdata.load_states(ds, np.arange(10), augment=False)
    assert np.all(np.isnan(block.human_box)) and block.visible.shape == (10,)
    with pytest.raises(ValueError, match="schema version 1"):
        student_config_for([ds], {}, image=True)
    with DatasetWriter.open(old, {k: v for k, v in meta.items() if k not in ("schema_version", "config_hash")}) as writer:
        with pytest.raises(DatasetError, match="cannot be extended"):
            writer.append_episode(EpisodeData({}, 0, 0, 0, 0, 0))
