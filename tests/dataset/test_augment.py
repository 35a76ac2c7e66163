"""Offline augmentation: labels equal the online teacher, cut samples lie in the row/box intersection, idempotence."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from dcbf.cli import main
from teacher_drake.dataset.augment import BLOCK_STATES, KINDS, AugmentConfig, augment, block_streams, box_cuts, draw_candidates
from teacher_drake.dataset.store import AUG_ARRAYS, DatasetWriter, open_dataset
from teacher_drake.cbf.teacher import teacher_config_for
from teacher_drake.observation import PrivilegedObservation
from teacher_drake.cbf.teacher import Teacher
from teacher_drake.world.simulation import World

LO, HI = np.array([-2.0, -1.5]), np.array([1.0, 1.5])


@pytest.fixture(scope="module")
def augmented(tiny_dataset, tmp_path_factory):
    folder = tmp_path_factory.mktemp("aug") / "tiny"
    shutil.copytree(tiny_dataset[0], folder)
    return folder, augment(folder, AugmentConfig())


def test_labels_equal_the_online_teacher(augmented, tiny_config):
    folder, report = augmented
    ds = open_dataset(folder)
    assert report.samples == ds.n_aug_samples == 7 * ds.n_transitions and ds.aug_states == ds.n_transitions
    assert ds.n_samples == ds.n_feasible + int(ds.read_augmented("feasible", slice(None)).sum())
    teacher = Teacher(teacher_config_for(World(tiny_config.scene, tiny_config.world)))
    rng = np.random.default_rng(0)
    picks = rng.choice(ds.n_aug_samples, 60, replace=False)
    state, u = ds.read_augmented("state", picks), ds.read_augmented("u", picks).astype(np.float64)
    u_safe, feasible, moved = (ds.read_augmented(n, picks) for n in ("u_safe", "feasible", "intervened"))
    batch = ds.privileged(state)
    for i in range(picks.size):
        obs = PrivilegedObservation(
            x=batch.x[i], ray_bearings=batch.ray_bearings[i], ray_ranges=batch.ray_ranges[i], human_track=batch.human_track[i],
            human_visible=batch.human_visible[i], human_radius=float(batch.human_radius[i]), stride_s=float(batch.stride_s[i]),
            history_age_s=batch.history_age_s[i],
        )
        step = teacher.filter(obs, u[i])
        assert step.feasible == feasible[i] and step.intervened == moved[i]
        if step.feasible:
            np.testing.assert_array_equal(step.u_safe.astype(np.float32), u_safe[i])
        else:
            assert np.all(np.isnan(u_safe[i]))
    assert 0 < feasible.sum()


def test_candidates_per_state_and_samples_order(augmented):
    ds = open_dataset(augmented[0])
    kind = ds.read_augmented("kind", slice(None)).reshape(ds.n_transitions, 7)
    assert np.all((kind[:, :3] == 0)) and np.all(kind[:, 3:5] == 1) and np.all(np.isin(kind[:, 5:], (1, 2)))
    assert (kind == 2).any(), "some state in view of an obstacle has a row that cuts the box"
    u = ds.read_augmented("u", slice(None))
    assert np.all(u >= LO.astype(np.float32)) and np.all(u <= HI.astype(np.float32))
    row = int(np.flatnonzero(ds.read("feasible", slice(None)))[0])
    s = ds.samples([row])
    assert s["state"].tolist() == [row] * s["state"].size and np.array_equal(s["u"][0], ds.read("u_nom", [row])[0])
    aug_ok = ds.read_augmented("feasible", np.arange(7 * row, 7 * row + 7))
    np.testing.assert_array_equal(s["u"][1:], ds.read_augmented("u", np.arange(7 * row, 7 * row + 7))[aug_ok])


def test_rerun_is_idempotent_and_other_settings_replace(augmented, tmp_path):
    folder = tmp_path / "again"
    shutil.copytree(augmented[0], folder)
    first = augmented[1]
    before = {n: open_dataset(folder).read_augmented(n, slice(None)) for n in ("u", "u_safe", "feasible", "state")}
    again = augment(folder, AugmentConfig())
    assert again.new_samples == 0 and again.samples == first.samples
    after = open_dataset(folder)
    for name, value in before.items():
        np.testing.assert_array_equal(after.read_augmented(name, slice(None)), value)
    four = augment(folder, AugmentConfig(per_state=4, seed=1))
    assert four.samples == 3 * after.n_transitions and open_dataset(folder).aug_settings["per_state"] == 4
    assert main(["augment", str(folder), "--per-state", "4", "--seed", "1", "--quiet"]) == 0
    assert main(["augment", str(folder / "missing"), "--quiet"]) == 2


def test_augmenting_a_grown_dataset_equals_augmenting_it_once(tmp_path, make_meta, make_episode):
    # Draws depend on (seed, state row) only: augment, add an episode (a resumed collection), augment again.
    rng = np.random.default_rng(4)
    episodes = [make_episode(rng, n, index=i) for i, n in enumerate((30, 17, 25))]
    grown, once = (DatasetWriter.open(tmp_path / name, make_meta()) for name in ("grown", "once"))
    for ep in episodes[:2]:
        grown.append_episode(ep)
    grown.close()
    augment(tmp_path / "grown")
    with DatasetWriter.open(tmp_path / "grown", make_meta()) as grown:
        grown.append_episode(episodes[2])
    assert augment(tmp_path / "grown").new_states == 25
    for ep in episodes:
        once.append_episode(ep)
    once.close()
    augment(tmp_path / "once")
    a, b = open_dataset(tmp_path / "grown"), open_dataset(tmp_path / "once")
    for name in AUG_ARRAYS:
        np.testing.assert_array_equal(a.read_augmented(name, slice(None)), b.read_augmented(name, slice(None)), err_msg=name)
    assert a.n_samples == b.n_samples


def _one_row_states(g, rhs):
    G = np.asarray(g, float)[:, None, :]
    b = np.asarray(rhs, float)[:, None]
    return G, b


@settings(max_examples=40, deadline=None)
@given(st.floats(0, 2 * np.pi), st.floats(-2.5, 2.5), st.integers(0, 1000))
def test_cut_samples_lie_in_the_row_box_intersection(angle, offset, seed):
    g = np.array([[np.cos(angle), np.sin(angle)]])
    G, b = _one_row_states(np.repeat(g, 64, axis=0), np.full(64, offset))
    cfg = AugmentConfig(per_state=8, seed=seed)
    streams = {k: v[:64] for k, v in block_streams(cfg, 0).items()}
    cand, kind = draw_candidates(np.zeros((64, 2)), G, b, cfg, LO, HI, streams)
    cuts = box_cuts(G, b, LO, HI)[:, 0]
    assert np.all(kind[:, 5:] == np.where(cuts, 2, 1)[:, None])
    cut = cand[kind == 2]
    assert np.all(cut @ g[0] >= offset - 1e-9) and np.all(cut >= LO - 1e-12) and np.all(cut <= HI + 1e-12)


def test_cut_samples_uniform_over_the_intersection_and_sliver_fallback():
    cfg = AugmentConfig(per_state=8, seed=0)
    n = BLOCK_STATES
    streams = block_streams(cfg, 0)
    # a + omega >= -0.5 cuts the box; the mean of the samples is the centroid of box ∩ half-plane.
    G, b = _one_row_states(np.tile([1.0, 1.0], (n, 1)), np.full(n, -0.5))
    cand, kind = draw_candidates(np.zeros((n, 2)), G, b, cfg, LO, HI, streams)
    cut = cand[kind == 2]
    region = box(LO[0], LO[1], HI[0], HI[1]).intersection(Polygon([(-0.5 - 10, 10), (-0.5 + 10, -10), (30, 30)]))
    assert np.all(cut.sum(axis=1) >= -0.5 - 1e-9)
    np.testing.assert_allclose(cut.mean(axis=0), [region.centroid.x, region.centroid.y], atol=0.02)
    # A sliver at the corner (a, omega) = (1, 1.5): 16 uniform tries rarely hit it; the projection lands inside.
    G, b = _one_row_states(np.tile([1.0, 1.0], (n, 1)), np.full(n, 2.49))
    cand, kind = draw_candidates(np.zeros((n, 2)), G, b, cfg, LO, HI, streams)
    cut = cand[kind == 2]
    assert cut.shape[0] == 2 * n and np.all(cut.sum(axis=1) >= 2.49 - 1e-9) and np.all(cut <= HI + 1e-12)
    assert KINDS[2] == "cut"


def test_half_written_augmentation_block_is_dropped_on_resume(tmp_path, make_meta, make_episode):
    # A crash after a block's samples were written but before its commit: the resumed run equals a clean one.
    rng = np.random.default_rng(6)
    episodes = [make_episode(rng, n, index=i) for i, n in enumerate((20, 11))]
    for name in ("crashed", "clean"):
        with DatasetWriter.open(tmp_path / name, make_meta()) as writer:
            for ep in episodes:
                writer.append_episode(ep)
    with DatasetWriter.open(tmp_path / "crashed", make_meta()) as writer:
        writer.start_augmentation(AugmentConfig().settings())
        for name, (dtype, tail) in AUG_ARRAYS.items():  # rows written, never committed
            writer.group[name].resize((50, *tail))
            writer.group[name][:] = np.ones((50, *tail), dtype)
    assert open_dataset(tmp_path / "crashed").n_aug_samples == 0
    augment(tmp_path / "crashed")
    augment(tmp_path / "clean")
    a, b = open_dataset(tmp_path / "crashed"), open_dataset(tmp_path / "clean")
    for name in AUG_ARRAYS:
        np.testing.assert_array_equal(a.read_augmented(name, slice(None)), b.read_augmented(name, slice(None)), err_msg=name)
