"""Collection against the world it ran in: frames, histories, labels, seeds, the final report, the CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest
import zarr

from dcbf.cli import main
from teacher_drake.dataset.collect import CollectConfig, collect
from teacher_drake.dataset.store import DatasetError, open_dataset, step_schema
from teacher_drake.cbf.teacher import teacher_config_for
from teacher_drake.nominal.registry import load_nominal
from teacher_drake.world.scenarios import sample_trial
from teacher_drake.seeds import EVAL_LIMIT, collect_trial_seed, namespace
from teacher_drake.cbf.teacher import Teacher
from teacher_drake.world.simulation import World, WorldConfig


def test_round_trip_against_an_independent_rerun(tiny_dataset, tiny_config):
    # Rerun every episode step by step through the public world API and compare what the store holds.
    folder, report = tiny_dataset
    ds = open_dataset(folder)
    assert ds.n_episodes == 4 and report.episodes == 4 and report.transitions == ds.n_transitions
    world = World(tiny_config.scene, tiny_config.world)
    teacher = Teacher(teacher_config_for(world))
    f32 = lambda v: np.asarray(v, np.float32).astype(np.float64)  # noqa: E731
    columns = {name: ds.read(name, slice(None)) for name in step_schema(*ds.image_shape, int(ds.meta["n_rays"]))}
    histories = ds.history_frames(slice(None))
    for ep in ds.episodes:
        assert namespace(ep["trial_seed"]) == "collect" and ep["trial_seed"] == collect_trial_seed(tiny_config.seed)
        trial = sample_trial(tiny_config.scene, ep["trial_seed"], ep["trial_index"])
        policy = load_nominal(ep["nominal"], world)
        obs = world.reset(trial)
        policy.reset(trial)
        for row in range(ep["start"], ep["stop"]):
            u = f32(policy.act(obs))
            p = obs.privileged
            step = teacher.filter(replace(p, ray_ranges=f32(p.ray_ranges), human_radius=float(f32(p.human_radius))), u)
            np.testing.assert_array_equal(histories[row], obs.robot.frames)
            np.testing.assert_array_equal(columns["frames"][row], obs.robot.frames[-1])
            np.testing.assert_array_equal(columns["x"][row], p.x)
            np.testing.assert_array_equal(columns["human_track"][row, 0], p.human_track)
            assert columns["visible"][row] == p.human_visible.any()  # seen in any of the three frames (perception.human_seen)
            assert columns["feasible"][row] == step.feasible and columns["intervened"][row] == step.intervened
            assert columns["speed"][row] == np.float32(obs.robot.speed)
            np.testing.assert_array_equal(columns["u_nom"][row], u.astype(np.float32))
            label = columns["u_safe"][row]
            assert np.array_equal(label, step.u_safe.astype(np.float32)) if step.feasible else np.all(np.isnan(label))
            u_exec = step.u_safe if ep["rollout"] == "teacher" else u
            np.testing.assert_array_equal(columns["u_exec"][row], u_exec.astype(np.float32))
            obs = world.step(u_exec).observation
        assert ep["outcome"] in ("TO", "S", "D", "success")


def test_stored_state_relabels_to_the_logged_label(tiny_dataset, tiny_config):
    # The privileged part of the store is exactly what the teacher saw: relabelling reproduces every label.
    ds = open_dataset(tiny_dataset[0])
    rows = np.arange(ds.n_transitions)
    teacher = Teacher(teacher_config_for(World(tiny_config.scene, tiny_config.world)))
    res = teacher.relabel(teacher.constraints(ds.privileged(rows)), ds.read("u_nom", rows).astype(np.float64)[:, None])
    feasible = ds.read("feasible", rows)
    assert np.array_equal(res.feasible[:, 0], feasible) and np.array_equal(res.intervened[:, 0], ds.read("intervened", rows))
    np.testing.assert_array_equal(res.u_safe[feasible, 0].astype(np.float32), ds.read("u_safe", rows)[feasible])
    assert 0 < feasible.sum() and ds.n_samples == feasible.sum()


def test_every_episode_has_its_own_collection_trial():
    cfg = CollectConfig(scene="lobby", nominals=("expert", "forward"), episodes=3)
    jobs = cfg.jobs()
    assert [j[0] for j in jobs] == list(range(12))  # trial index = e * sources + s, in commit order
    assert jobs[:4] == [(0, "expert", "nominal"), (1, "expert", "teacher"), (2, "forward", "nominal"), (3, "forward", "teacher")]
    assert collect_trial_seed(0) >= EVAL_LIMIT
    with pytest.raises(ValueError, match="rollouts"):
        CollectConfig(scene="lobby", rollouts=("nominal", "dagger"))


def _committed(folder) -> int:
    try:
        return int(zarr.open_group(folder / "store.zarr", mode="r").attrs["committed"]["episodes"])
    except (FileNotFoundError, KeyError, ValueError, zarr.errors.GroupNotFoundError):
        return 0


KILL_CONFIG = CollectConfig(scene="lobby", nominals=("forward",), episodes=3, seed=5, world=WorldConfig(time_limit_s=2.0))


def test_kill_9_then_resume_equals_an_uninterrupted_run(tmp_path):
    killed = tmp_path / "killed"
    code = (
        "from teacher_drake.dataset.collect import CollectConfig, collect; from teacher_drake.world.simulation import WorldConfig; "
        "collect(CollectConfig(scene='lobby', nominals=('forward',), episodes=3, seed=5, world=WorldConfig(time_limit_s=2.0)), "
        f"{str(killed)!r}, quiet=True, commit_s=0.0)"  # every episode committed as it ends, so the kill lands between commits
    )
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    deadline = time.monotonic() + 120
    while _committed(killed) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the collection finished before it could be killed"
    done = _committed(killed)
    assert 2 <= done < 6
    assert open_dataset(killed).n_episodes == done  # readable after the kill, whole episodes only
    resumed = collect(KILL_CONFIG, killed, quiet=True)  # buffered commits (the default) from here on
    assert resumed.new_episodes == 6 - done and resumed.episodes == 6
    clean = collect(KILL_CONFIG, tmp_path / "clean", quiet=True)
    a, b = open_dataset(killed), open_dataset(tmp_path / "clean")
    assert a.n_transitions == b.n_transitions and a.episodes == b.episodes
    for name in step_schema(*a.image_shape, int(a.meta["n_rays"])):
        np.testing.assert_array_equal(a.read(name, slice(None)), b.read(name, slice(None)), err_msg=name)
    again = collect(KILL_CONFIG, killed, quiet=True)  # complete: nothing to do
    assert again.new_episodes == 0 and again.episodes == 6


def test_cli_collect_info_and_refusal(tiny_dataset, tiny_config, tmp_path, capsys):
    folder, _ = tiny_dataset
    assert main(["data", "info", str(folder), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    ds = open_dataset(folder)
    assert info["episodes"] == 4 and info["transitions"] == ds.n_transitions and info["samples"] == ds.n_samples
    assert info["infeasible"] == ds.n_transitions - int(ds.read("feasible", slice(None)).sum())
    feasible = ds.read("feasible", slice(None))
    assert info["intervention_rate"] == pytest.approx((ds.read("intervened", slice(None)) & feasible).sum() / feasible.sum())
    assert info["visible_rate"] == pytest.approx(ds.read("visible", slice(None)).mean())
    assert [(s["nominal"], s["rollout"], s["episodes"]) for s in info["per_source"]] == [
        ("expert", "nominal", 1), ("expert", "teacher", 1), ("forward", "nominal", 1), ("forward", "teacher", 1)]
    assert sum(s["transitions"] for s in info["per_source"]) == info["transitions"]
    # Another config into the same folder is refused with the difference named; exit code 2.
    assert main(["collect", "--scene", "lobby", "--nominal", "forward", "--episodes", "1", "--seed", "3", "--out", str(folder), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "different config" in err and "collect.nominals" in err
    assert main(["data", "info", str(tmp_path / "nothing")]) == 2
    assert "no such dataset folder" in capsys.readouterr().err
    assert main(["data", "show", str(folder), "--out", str(tmp_path / "sheet.png"), "--samples", "3"]) == 0
    assert (tmp_path / "sheet.png").stat().st_size > 10_000
    with pytest.raises(DatasetError):
        collect(replace(tiny_config, episodes=2), folder, quiet=True)


@pytest.mark.expensive
def test_two_ray_workers_write_the_same_dataset_as_one(tmp_path):
    cfg = CollectConfig(scene="lobby", nominals=("expert", "forward"), episodes=2, seed=11, world=WorldConfig(time_limit_s=2.0))
    one = collect(cfg, tmp_path / "one", quiet=True)
    two = collect(cfg, tmp_path / "two", workers=2, quiet=True)
    assert one.episodes == two.episodes == 8 and one.transitions == two.transitions
    a, b = open_dataset(tmp_path / "one"), open_dataset(tmp_path / "two")
    assert a.episodes == b.episodes and a.config_hash == b.config_hash
    for name in step_schema(*a.image_shape, int(a.meta["n_rays"])):
        np.testing.assert_array_equal(a.read(name, slice(None)), b.read(name, slice(None)), err_msg=name)


STUDENT_CONFIG = CollectConfig(
    scene="lobby", nominals=("forward",), rollouts=("nominal", "student"), episodes=1, seed=5, world=WorldConfig(time_limit_s=4.0), student="student"
)
"""A 'forward' nominal rollout and a rollout executing the shipped lobby student (DAgger)."""


def test_student_rollouts_execute_the_runtime_and_are_labelled_by_the_teacher(tmp_path):
    from dcbf.evaluation.filters import REGISTRY
    from dcbf.evaluation.onnx_filter import shipped_student_onnx
    from student_edge.runtime import SafetyFilter

    folder = tmp_path / "dagger"
    collect(STUDENT_CONFIG, folder, quiet=True, filters=REGISTRY)
    ds = open_dataset(folder)
    assert [(e["nominal"], e["rollout"]) for e in ds.episodes] == [("forward", "nominal"), ("forward", "student")]
    meta = json.loads((folder / "dataset.json").read_text())
    assert meta["config"]["collect"]["student"] == "student" and len(meta["config"]["student_file"]["sha256"]) == 64
    ep = ds.episodes[1]
    rows = slice(ep["start"], ep["stop"])
    u_exec, u_nom, u_safe = ds.read("u_exec", rows), ds.read("u_nom", rows), ds.read("u_safe", rows)
    # Replaying the stored frames, speeds and commands through a fresh robot runtime gives the executed commands.
    runtime = SafetyFilter(shipped_student_onnx("lobby"))
    frames, speed = ds.history_frames(rows)[:, -1], ds.read("speed", rows)
    period = meta["control_period_s"]
    replay = np.array([runtime.step(f, v, u, stamp_s=k * period) for k, (f, v, u) in enumerate(zip(frames, speed, u_nom))])
    np.testing.assert_allclose(u_exec, replay.astype(np.float32), atol=1e-5)
    # The student moves some commands (it is not the pass-through) and is not the teacher.
    feasible = ds.read("feasible", rows)
    assert np.abs(u_exec - u_nom).max() > 0.05
    assert np.abs(u_exec[feasible] - u_safe[feasible]).max() > 0.05
    # The labels are the teacher's on the states the student reached: relabelling reproduces them.
    teacher = Teacher(teacher_config_for(World("lobby", STUDENT_CONFIG.world)))
    index = np.arange(ep["start"], ep["stop"])
    res = teacher.relabel(teacher.constraints(ds.privileged(index)), u_nom.astype(np.float64)[:, None])
    assert np.array_equal(res.feasible[:, 0], feasible) and feasible.sum() > 0
    np.testing.assert_array_equal(res.u_safe[feasible, 0].astype(np.float32), u_safe[feasible])


def test_student_rollouts_need_a_student_and_only_they_take_one():
    with pytest.raises(ValueError, match="need a student filter"):
        replace(STUDENT_CONFIG, student=None)
    with pytest.raises(ValueError, match="only used by 'student' rollouts"):
        replace(STUDENT_CONFIG, rollouts=("nominal",))
    with pytest.raises(ValueError, match="'student' or 'onnx:PATH'"):
        replace(STUDENT_CONFIG, student="teacher")


def test_cli_student_rollout_refuses_a_missing_file(tmp_path, capsys):
    args = ["collect", "--scene", "lobby", "--nominal", "forward", "--rollouts", "student", "--student", f"onnx:{tmp_path / 'none.onnx'}", "--episodes", "1", "--out", str(tmp_path / "d"), "--quiet"]
    assert main(args) == 2
    assert "no such file" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
