"""A dataset relabelled by another teacher: labels equal that teacher's online answer, the rest is the stored dataset."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from teacher_drake.config import from_dict
from teacher_drake.dataset.augment import augment
from teacher_drake.dataset.relabel import Relabelled, parse_overrides
from teacher_drake.dataset.store import DatasetWriter, open_dataset
from teacher_drake.observation import PrivilegedObservation
from teacher_drake.cbf.teacher import Teacher, TeacherConfig


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory, make_meta, make_episode):
    """Three random episodes (humans seen in about half the frames) whose stored labels are the recorded teacher's."""
    folder = tmp_path_factory.mktemp("relabel") / "ds"
    rng = np.random.default_rng(7)
    meta = make_meta()
    teacher = Teacher(from_dict(TeacherConfig, meta["config"]["teacher"]))
    with DatasetWriter.open(folder, meta) as writer:
        for i, n in enumerate((30, 20, 25)):
            ep = make_episode(rng, n, index=i)
            ep.steps["human_track"][..., :2] = rng.uniform(0.5, 2.0, (n, 1, 4, 2))  # the human close, ahead of the robot
            ep.steps["x"][:, :2] = 0.0
            ep.steps["x"][:, 2] = 0.0
            writer.append_episode(_labelled(ep, teacher))
    augment(folder)
    return folder, teacher


def _labelled(ep, teacher):
    """The episode with u_safe / feasible / intervened replaced by ``teacher``'s labels of u_nom (what collection stores)."""
    s = ep.steps
    for k in range(len(s["speed"])):
        step = teacher.filter(_obs(s, k), s["u_nom"][k].astype(np.float32).astype(np.float64))
        s["feasible"][k] = step.feasible
        s["intervened"][k] = step.intervened
        s["u_safe"][k] = step.u_safe if step.feasible else np.nan
    return ep


def _obs(s, k, stride_s=0.2, period_s=0.1):
    return PrivilegedObservation(
        x=s["x"][k], ray_bearings=np.linspace(-0.9, 0.9, s["ray_ranges"].shape[1]), ray_ranges=s["ray_ranges"][k].astype(np.float32).astype(np.float64),
        human_track=s["human_track"][k, 0], human_visible=s["human_visible"][k, 0], human_radius=float(np.float32(s["human_radius"][k, 0])),
        stride_s=stride_s, history_age_s=(s["history"][k, 2] - s["history"][k]).astype(np.float64) * period_s,
    )


def _online(teacher, ds, state, u):
    batch = ds.privileged(state)
    out = []
    for i in range(state.size):
        obs = PrivilegedObservation(
            x=batch.x[i], ray_bearings=batch.ray_bearings[i], ray_ranges=batch.ray_ranges[i], human_track=batch.human_track[i],
            human_visible=batch.human_visible[i], human_radius=float(batch.human_radius[i]), stride_s=float(batch.stride_s[i]),
            history_age_s=batch.history_age_s[i],
        )
        out.append(teacher.filter(obs, u[i].astype(np.float64)))
    return out


def test_relabelled_samples_equal_the_overridden_teacher_online(synthetic):
    folder, recorded = synthetic
    ds = open_dataset(folder)
    nomargin = Relabelled(ds, {"beta": 0.0})
    assert nomargin.teacher.config.beta == 0.0 and recorded.config.beta > 0.0
    rows = np.arange(ds.n_transitions)
    s = nomargin.samples(rows)
    online = _online(Teacher(replace(recorded.config, beta=0.0)), ds, s["state"], s["u"])
    assert all(step.feasible for step in online)
    np.testing.assert_allclose(np.array([step.u_safe for step in online]), s["u_safe"], atol=1e-6)
    assert np.array_equal(np.array([step.intervened for step in online]), s["intervened"])
    # the margin matters in this data: the stored (beta = 1) labels differ from the beta = 0 ones somewhere
    stored = ds.samples(rows)
    assert s["state"].size == stored["state"].size  # removing the margin only relaxes: no sample dropped
    assert np.abs(stored["u_safe"] - s["u_safe"]).max() > 1e-2
    # the logged command's label columns follow the new teacher too
    feasible = nomargin.read("feasible", rows)
    assert np.array_equal(feasible, ds.read("feasible", rows))
    logged = nomargin.read("u_safe", rows)
    first = np.flatnonzero(feasible)[0]
    np.testing.assert_allclose(logged[first], s["u_safe"][np.flatnonzero(s["state"] == first)[0]], atol=1e-6)


def test_an_override_to_the_recorded_value_reproduces_the_stored_labels(synthetic):
    folder, recorded = synthetic
    ds = open_dataset(folder)
    same = Relabelled(ds, {"beta": recorded.config.beta})
    rows = np.arange(ds.n_transitions)
    a, b = same.samples(rows), ds.samples(rows)
    for key in ("state", "u", "intervened"):
        assert np.array_equal(a[key], b[key]), key
    np.testing.assert_allclose(a["u_safe"], b["u_safe"], atol=1e-6)
    # frames, commands and episodes are the stored ones; the hash and the recorded teacher are not
    assert same.n_transitions == ds.n_transitions and same.episodes == ds.episodes
    np.testing.assert_array_equal(same.history_frames(rows[:4]), ds.history_frames(rows[:4]))
    assert Relabelled(ds, {"beta": 0.0}).config_hash not in (ds.config_hash, same.config_hash)
    assert Relabelled(ds, {"beta": 0.0}).meta["config"]["teacher"]["beta"] == 0.0 and ds.meta["config"]["teacher"]["beta"] == recorded.config.beta


def test_parse_overrides():
    assert parse_overrides("beta=0") == {"beta": 0.0}
    assert parse_overrides("") == {}
    with pytest.raises(ValueError, match="TeacherConfig field"):
        parse_overrides("betta=0")
    with pytest.raises(ValueError, match="not a number"):
        parse_overrides("beta=zero")
