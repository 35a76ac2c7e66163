"""The dataset store without the world: round trips, commit protocol, crash leftovers, config guard, reader errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from teacher_drake.dataset.store import (
    META_FILE,
    SCHEMA_VERSION,
    DatasetError,
    DatasetWriter,
    EpisodeData,
    config_hash,
    open_dataset,
    step_schema,
)

H, W, N_RAYS = 4, 6, 5  # as the conftest's synthetic stores


def test_round_trip_histories_and_episodes(tmp_path, make_meta, make_episode):
    rng = np.random.default_rng(0)
    writer = DatasetWriter.open(tmp_path / "ds", make_meta())
    eps = [make_episode(rng, n, nominal=i % 2, rollout=i // 2, index=i) for i, n in enumerate((7, 1, 12))]
    for ep in eps:
        writer.append_episode(ep)
    ds = open_dataset(tmp_path / "ds")
    assert ds.n_episodes == 3 and ds.n_transitions == 20 and ds.image_shape == (H, W) and ds.history_stride == 2
    assert ds.episode_ends.tolist() == [7, 8, 20] and ds.episode_slice(2) == slice(8, 20)
    assert ds.n_samples == sum(int(ep.steps["feasible"].sum()) for ep in eps)
    assert [(e["nominal"], e["rollout"], e["trial_index"], e["outcome"], e["start"], e["stop"]) for e in ds.episodes] == [
        ("expert", "nominal", 0, "TO", 0, 7), ("forward", "nominal", 1, "TO", 7, 8), ("expert", "teacher", 2, "TO", 8, 20)]
    for name, (dtype, _) in step_schema(H, W, N_RAYS).items():
        stored = ds.read(name, slice(None))
        expected = np.concatenate([ep.steps[name] for ep in eps]).astype(dtype)
        if name == "history":
            expected = expected + np.repeat([0, 7, 8], [7, 1, 12])[:, None]
        np.testing.assert_array_equal(stored, expected, err_msg=name)
        assert stored.dtype == np.dtype(dtype)
    # History of row 8 + 5 (step 5 of episode 2, stride 2): steps 1, 3, 5 of that episode, never another's frames.
    frames = ds.history_frames([13, 0, 13])
    assert frames.shape == (3, 3, H, W, 3)
    assert frames[0, :, 0, 0, 0].tolist() == [21, 23, 25] and frames[1, :, 0, 0, 0].tolist() == [0, 0, 0]
    # Unsorted, repeated rows read the same as one by one.
    rows = np.array([19, 3, 3, 11, 0])
    np.testing.assert_array_equal(ds.read("x", rows), np.stack([ds.read("x", [r])[0] for r in rows]))


def test_samples_are_feasible_logged_commands_before_augmentation(tmp_path, make_meta, make_episode):
    rng = np.random.default_rng(1)
    writer = DatasetWriter.open(tmp_path / "ds", make_meta())
    ep = make_episode(rng, 9)
    writer.append_episode(ep)
    ds = open_dataset(tmp_path / "ds")
    s = ds.samples(np.array([8, 2, 5]))
    keep = [r for r in (8, 2, 5) if ep.steps["feasible"][r]]
    assert s["state"].tolist() == keep
    np.testing.assert_array_equal(s["u"], ep.steps["u_nom"][keep].astype(np.float32))
    np.testing.assert_array_equal(s["u_safe"], ep.steps["u_safe"][keep].astype(np.float32))
    assert np.all(np.isfinite(s["u_safe"]))


def test_half_written_episode_is_invisible_and_truncated(tmp_path, make_meta, make_episode):
    # A crash after the rows were written but before the commit: readers see the committed prefix only,
    # and the next writer drops the leftover rows, so appending again gives exactly the clean store.
    rng = np.random.default_rng(2)
    a, b, c = make_episode(rng, 5, index=0), make_episode(rng, 6, index=1), make_episode(rng, 4, index=2)
    writer = DatasetWriter.open(tmp_path / "crashed", make_meta())
    writer.append_episode(a)
    for name, value in b.steps.items():  # append_episode without its final commit
        arr = writer.group[name]
        arr.resize((5 + 6, *arr.shape[1:]))
        arr[5:11] = value
    writer.group["episode_ends"].resize((2,))
    writer.close()  # the process died: its lock is gone
    ds = open_dataset(tmp_path / "crashed")
    assert ds.n_episodes == 1 and ds.n_transitions == 5
    with pytest.raises(DatasetError, match=r"rows must lie in \[0, 5\)"):
        ds.read("speed", [7])
    resumed = DatasetWriter.open(tmp_path / "crashed", make_meta())
    assert resumed.group["speed"].shape == (5,) and resumed.group["episode_ends"].shape == (1,)
    for ep in (b, c):
        resumed.append_episode(ep)
    clean = DatasetWriter.open(tmp_path / "clean", make_meta())
    for ep in (a, b, c):
        clean.append_episode(ep)
    x, y = open_dataset(tmp_path / "crashed"), open_dataset(tmp_path / "clean")
    for name in step_schema(H, W, N_RAYS):
        np.testing.assert_array_equal(x.read(name, slice(None)), y.read(name, slice(None)), err_msg=name)
    assert x.episodes == y.episodes


def test_other_config_refused_same_config_reopens(tmp_path, make_meta, make_episode):
    DatasetWriter.open(tmp_path / "ds", make_meta()).close()
    with pytest.raises(DatasetError, match=r"different config \(collect\.episodes: 2 -> 3\)"):
        DatasetWriter.open(tmp_path / "ds", make_meta(episodes=3))
    assert DatasetWriter.open(tmp_path / "ds", make_meta()).committed["episodes"] == 0
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not a dataset folder"):
        DatasetWriter.open(tmp_path / "other", make_meta())
    m = json.loads((tmp_path / "ds" / META_FILE).read_text())
    assert m["config_hash"] == config_hash(make_meta()["config"]) and m["schema_version"] == SCHEMA_VERSION


def test_reader_errors_are_clear(tmp_path, make_meta, make_episode):
    with pytest.raises(DatasetError, match="no such dataset folder"):
        open_dataset(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="not a dataset folder"):
        open_dataset(tmp_path / "empty")
    DatasetWriter.open(tmp_path / "ds", make_meta()).append_episode(make_episode(np.random.default_rng(3), 3))
    ds = open_dataset(tmp_path / "ds")
    with pytest.raises(DatasetError, match="no per-step array 'speeed'"):
        ds.read("speeed", [0])
    with pytest.raises(DatasetError, match="not augmented yet"):
        ds.read_augmented("u", [0])
    m = json.loads((tmp_path / "ds" / META_FILE).read_text())
    (tmp_path / "ds" / META_FILE).write_text(json.dumps({**m, "schema_version": 99}))
    with pytest.raises(DatasetError, match="schema_version 99"):
        open_dataset(tmp_path / "ds")
    assert issubclass(DatasetError, ValueError)


def test_a_schema_2_dataset_reads_but_is_not_extended(tmp_path, make_meta, make_episode):
    # schema 3 kept schema 2's layout and changed the visibility rule: old labels read, new episodes never mix in
    with DatasetWriter.open(tmp_path / "ds", make_meta()) as writer:
        writer.append_episode(make_episode(np.random.default_rng(5), 5))
    m = json.loads((tmp_path / "ds" / META_FILE).read_text())
    (tmp_path / "ds" / META_FILE).write_text(json.dumps({**m, "schema_version": 2}))
    ds = open_dataset(tmp_path / "ds")
    assert ds.schema_version == 2 and ds.read("human_box", [0]).shape == (1, 1, 4)
    writer = DatasetWriter.open(tmp_path / "ds", {k: v for k, v in m.items() if k not in ("schema_version", "config_hash")})
    with pytest.raises(DatasetError, match="schema_version 2, this package writes 3 \\(another visibility rule\\)"):
        writer.append_episode(make_episode(np.random.default_rng(6), 4))


def test_bad_episode_refused_before_anything_is_written(tmp_path, make_meta, make_episode):
    writer = DatasetWriter.open(tmp_path / "ds", make_meta())
    ep = make_episode(np.random.default_rng(4), 4)
    bad = EpisodeData({**ep.steps, "history": ep.steps["history"] + 10}, 0, 0, 0, 0, 0)
    with pytest.raises(DatasetError, match="history indices"):
        writer.append_episode(bad)
    assert open_dataset(tmp_path / "ds").n_transitions == 0


def test_reader_imports_without_drake_or_torch(tmp_path, make_meta, make_episode):
    DatasetWriter.open(tmp_path / "ds", make_meta()).append_episode(make_episode(np.random.default_rng(5), 3))
    code = (
        "import sys; from teacher_drake.dataset.store import open_dataset; "
        f"ds = open_dataset({str(tmp_path / 'ds')!r}); ds.history_frames([0, 2]); ds.samples(slice(None)); "
        "bad = [m for m in ('pydrake', 'torch', 'casadi', 'ray') if m in sys.modules]; assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_one_writer_at_a_time(tmp_path, make_meta, make_episode):
    with DatasetWriter.open(tmp_path / "ds", make_meta()) as writer:
        with pytest.raises(DatasetError, match="being written by another process"):
            DatasetWriter.open(tmp_path / "ds", make_meta())
        writer.append_episode(make_episode(np.random.default_rng(7), 3))
        assert open_dataset(tmp_path / "ds").n_episodes == 1  # readers need no lock
    with DatasetWriter.open(tmp_path / "ds", make_meta()) as again:
        assert again.committed["episodes"] == 1


def test_store_left_by_a_crash_during_creation_is_recreated(tmp_path, make_meta, make_episode):
    # Killed after store.zarr was made but before dataset.json: the folder is ours, the rerun starts over.
    with DatasetWriter.open(tmp_path / "ds", make_meta()):
        pass
    (tmp_path / "ds" / "dataset.json").unlink()
    with DatasetWriter.open(tmp_path / "ds", make_meta()) as writer:
        writer.append_episode(make_episode(np.random.default_rng(8), 4))
    assert open_dataset(tmp_path / "ds").n_transitions == 4


def test_buffered_writer_commits_whole_episodes_together(tmp_path, make_meta, make_episode):
    # Episodes wait in memory until commit_rows rows or commit_s seconds; readers see only committed ones,
    # and the store is row for row the one a writer committing every episode writes.
    rng = np.random.default_rng(11)
    eps = [make_episode(rng, n, nominal=i % 2, rollout=i % 2, index=i) for i, n in enumerate((5, 3, 9, 4, 2))]
    with DatasetWriter.open(tmp_path / "each", make_meta()) as each:
        for ep in eps:
            each.append_episode(ep)
            assert each.committed["episodes"] == each.episodes
    buffered = DatasetWriter.open(tmp_path / "buffered", make_meta(), commit_s=3600.0, commit_rows=17)
    seen = []
    for ep in eps:
        buffered.append_episode(ep)
        seen.append((buffered.committed["episodes"], buffered.episodes, open_dataset(tmp_path / "buffered").n_episodes))
    assert seen == [(0, 1, 0), (0, 2, 0), (3, 3, 3), (3, 4, 3), (3, 5, 3)]  # 5 + 3 + 9 = 17 rows wait: three committed at once
    buffered.close()  # commits the last two
    a, b = open_dataset(tmp_path / "each"), open_dataset(tmp_path / "buffered")
    assert a.episodes == b.episodes and a.n_transitions == b.n_transitions == 23 and a.n_feasible == b.n_feasible
    for name in list(step_schema(H, W, N_RAYS)) + ["episode_ends", "episode_outcome", "episode_trial_index"]:
        np.testing.assert_array_equal(a._group[name][:], b._group[name][:], err_msg=name)
    with pytest.raises(ValueError, match="commit_s"):
        DatasetWriter.open(tmp_path / "bad", make_meta(), commit_s=-1.0)
