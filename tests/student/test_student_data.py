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
