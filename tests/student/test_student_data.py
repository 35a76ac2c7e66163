"""Episode split, source selection, and the state/sample bookkeeping of streamed batches."""

from __future__ import annotations

import numpy as np
import pytest

from student_edge import data as sdata
from student_synthetic import write_blob_dataset


def _episodes(n_per=(5, 3, 1)):
    out, k = [], 0
    for g, n in enumerate(n_per):
        for _ in range(n):
            out.append({"index": k, "nominal": f"n{g}", "rollout": "nominal"})
            k += 1
    return out


def test_split_holds_out_whole_episodes_from_every_source():
    eps = _episodes()
    train, val = sdata.split_episodes(eps, 0.3, seed=0)
    assert set(train).isdisjoint(val) and sorted(train + val) == list(range(9))
    groups = {e["index"]: e["nominal"] for e in eps}
    assert {groups[v] for v in val} == {"n0", "n1"}  # the single-episode source stays in training
    assert sdata.split_episodes(eps, 0.3, seed=0) == (train, val)
    assert sdata.split_episodes(eps, 0.3, seed=1) != (train, val)
    with pytest.raises(ValueError, match="at least 2 episodes"):
        sdata.split_episodes(eps[:1], 0.3, 0)


def test_split_of_an_episode_survives_the_dataset_growing():
    """Collection resumed with more episodes: every episode of the smaller dataset keeps its side."""
    eps = [{"index": i, "nominal": ("a", "b")[i % 2], "rollout": "nominal", "trial_seed": 1_000_000, "trial_index": i} for i in range(60)]
    _, val_all = sdata.split_episodes(eps, 0.15, seed=0)
    _, val_part = sdata.split_episodes(eps[:40], 0.15, seed=0)
    assert set(val_part) == {v for v in val_all if v < 40}
    assert 0.05 < len(val_all) / 60 < 0.3


def test_subsample_is_nested():
    train = list(range(20))
    half = sdata.subsample_episodes(train, 0.5, 0)
    quarter = sdata.subsample_episodes(train, 0.25, 0)
    assert len(half) == 10 and len(quarter) == 5 and set(quarter) <= set(half)


def test_source_filter():
    f = sdata.SourceFilter.parse("il:nominal, expert")
    assert f.keeps({"nominal": "il", "rollout": "nominal"}) and not f.keeps({"nominal": "il", "rollout": "teacher"})
    assert f.keeps({"nominal": "expert", "rollout": "teacher"}) and not f.keeps({"nominal": "rl", "rollout": "nominal"})
    assert sdata.SourceFilter.parse("").keeps({"nominal": "x", "rollout": "y"})
    with pytest.raises(ValueError, match="no nominal"):
        sdata.SourceFilter.parse(":teacher")


def test_streamed_batches_keep_every_sample_with_its_state(tmp_path):
    """Shuffled buffers and batches: each sample still sits with its own state's frames and speed."""
    from teacher_drake.dataset.store import open_dataset

    ds = open_dataset(write_blob_dataset(tmp_path / "d", n_episodes=3, steps=10, n_aug=2))
    blocks = sdata.episode_blocks(ds, [0, 2], block_rows=4)
    seen_states, seen_samples = [], 0
    for buf in sdata.stream([ds], blocks, buffer_blocks=2, rng=np.random.default_rng(0), augment=True):
        for batch in buf.batches(3):
            assert np.all(np.diff(batch.sample_state) >= 0)
            ref = ds.samples(np.sort(batch.rows))
            for i, row in enumerate(batch.rows):
                mine = batch.u[batch.sample_state == i]
                assert np.array_equal(np.sort(mine, axis=0), np.sort(ref["u"][ref["state"] == row], axis=0))
            assert np.array_equal(batch.speed, ds.read("speed", batch.rows))
            assert np.array_equal(batch.frames, ds.history_frames(batch.rows))
            seen_states += batch.rows.tolist()
            seen_samples += batch.n_samples
    expect = list(range(0, 10)) + list(range(20, 30))
    assert sorted(seen_states) == expect
    assert seen_samples == 3 * len(expect)


def test_without_augmentation_only_the_logged_command(tmp_path):
    from teacher_drake.dataset.store import open_dataset

    ds = open_dataset(write_blob_dataset(tmp_path / "d", n_episodes=2, steps=6, n_aug=3))
    rows = np.arange(12)
    block = sdata.load_states(ds, rows, augment=False)
    assert np.array_equal(block.u, ds.read("u_nom", rows)) and np.array_equal(block.sample_state, rows)
    assert sdata.load_states(ds, rows, augment=True).n_samples == 4 * 12


def test_frame_sharing_batches_give_the_loss_of_per_state_encoding(tmp_path):
    """A batch built from runs of consecutive states: encoding each distinct frame once (``encode_shared``) gives the
    loss and gradients of encoding every state's three frames (``encode``), while encoding far fewer frames."""
    import torch
    from student_synthetic import write_wall_dataset

    from student_edge import labels
    from student_edge.model import StudentConfig, StudentNet
    from student_edge.train import TrainConfig, TrainStep, _to, training_loss
    from teacher_drake.dataset.store import open_dataset

    ds = open_dataset(write_wall_dataset(tmp_path / "wall", n_episodes=3, steps=40, seed=2))
    blocks = sdata.episode_blocks(ds, range(3), 64)
    buf = next(sdata.stream([ds], blocks, buffer_blocks=2, rng=np.random.default_rng(0), augment=False, run_states=16))
    batch = next(buf.batches(48))
    keys = sdata.frame_keys(batch)
    assert np.unique(keys).size < 0.5 * keys.size  # the batch shares frames
    torch.manual_seed(0)
    net = StudentNet(StudentConfig(image_height=16, image_width=32, width=8, hidden=32, vis_hidden=16, head="safe-set", aux_rays=8, aux_human=True))
    with torch.no_grad():
        for p in net.parameters():
            p.add_(torch.randn(p.shape) * 0.05)
    config = TrainConfig()
    targets = labels.batch_targets(batch, [labels.teacher_rows_for(ds)], np.zeros((4, 2)), np.random.default_rng(1), fresh=7, infeasible="fallback",
                                   logged_share=0.5, decisive_weight=4.0, rest_weight=0.25, u_min=np.array([-2.0, -1.5]), u_max=np.array([1.0, 1.5]))
    inputs, t = _to(batch, targets, "cpu")
    grid_z = torch.tensor([[-0.5, 0.0], [0.5, 0.5], [0.0, -0.9], [0.9, 0.9]])
    step = TrainStep(net)
    shared, _ = training_loss(step(*inputs), t, grid_z, config)
    grads_shared = torch.autograd.grad(shared, list(net.parameters()), allow_unused=True)
    per_state_keys = torch.arange(3 * len(batch)).reshape(-1, 3)  # every frame of every state distinct
    per_state, _ = training_loss(step(*inputs[:4], per_state_keys), t, grid_z, config)
    grads_per_state = torch.autograd.grad(per_state, list(net.parameters()), allow_unused=True)
    assert torch.allclose(net.encode_shared(inputs[0], inputs[4]), net.encode(inputs[0]), atol=1e-6)
    assert shared.item() == pytest.approx(per_state.item(), rel=1e-6)
    for a, b in zip(grads_shared, grads_per_state):
        if a is not None:
            assert torch.allclose(a, b, atol=1e-6, rtol=1e-4)


def test_run_order_shuffles_runs_and_keeps_them_whole():
    order = sdata.run_order(50, 16, np.random.default_rng(0))
    assert sorted(order.tolist()) == list(range(50))
    i = 0
    while i < 50:  # the order is the runs [0, 16), [16, 32), [32, 48), [48, 50), each whole, in some order
        start = int(order[i])
        n = min(16, 50 - start)
        assert start % 16 == 0 and np.array_equal(order[i : i + n], np.arange(start, start + n))
        i += n
    assert not np.array_equal(order, np.arange(50))
    assert np.array_equal(sdata.run_order(20, 1, np.random.default_rng(3)), np.random.default_rng(3).permutation(20))
