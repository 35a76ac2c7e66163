"""The exported filter in the world: onnx:PATH and student through dcbf.evaluation.filters, fed one frame per step."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

import student_edge.checkpoint as checkpoint_module
from dcbf.cli import main
from dcbf.evaluation.filters import check_filter, make_filter
from dcbf.evaluation.onnx_filter import OnnxWorldFilter, check_world_match
from export.check import check_student_onnx
from teacher_drake.policy import SafetyFilter as SafetyFilterProtocol
from teacher_drake.world.scenarios import sample_trial
from teacher_drake.world.simulation import World, WorldConfig

SCENE = "lobby"


@pytest.fixture(scope="module")
def world():
    return World(SCENE, WorldConfig())


def test_adapter_builds_the_world_history_from_one_frame_per_step(world, exported, random_checkpoint):
    """Fed obs.robot.frames[-1] each step, the runtime's history is exactly the world's obs.robot.frames,
    and its command is the model's command on that history (onnxruntime exactly, PyTorch within 1e-4)."""
    import onnxruntime as ort
    import torch

    from student_edge.checkpoint import load_student

    net, _ = load_student(random_checkpoint)
    path = exported[0].reports["fp32"].path
    filt = make_filter(f"onnx:{path}", world)
    assert isinstance(filt, OnnxWorldFilter) and isinstance(filt, SafetyFilterProtocol)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    trial = sample_trial(SCENE, seed=0, index=1)
    obs = world.reset(trial)
    filt.reset(trial)
    for k in range(9):
        u_nom = np.array([0.6, 0.3 * np.sin(k)])
        u, info = filt.filter(obs, u_nom)
        np.testing.assert_array_equal(filt.runtime.history(), obs.robot.frames)
        direct = session.run(None, {"frames": obs.robot.frames[None], "speed": np.float32([[obs.robot.speed]]), "u_nom": np.float32([u_nom])})[0][0]
        np.testing.assert_allclose(u, direct, atol=1e-6)
        with torch.no_grad():
            ref = net(torch.from_numpy(obs.robot.frames[None]), torch.tensor([[obs.robot.speed]], dtype=torch.float32), torch.from_numpy(np.float32([u_nom])))
        np.testing.assert_allclose(u, ref.numpy()[0], atol=1e-4)
        assert info["feasible"] and info["fail_safe"] is None
        assert info["intervened"] == bool(np.abs(u - u_nom).max() > 1e-4)
        obs = world.step(u).observation
    # a new episode starts a new history
    obs = world.reset(trial)
    filt.reset(trial)
    filt.filter(obs, np.zeros(2))
    np.testing.assert_array_equal(filt.runtime.history(), obs.robot.frames)


def test_a_file_for_another_world_is_refused(world, untrained_file):
    spec = OnnxWorldFilter(untrained_file).runtime.spec
    check_world_match(spec, world, "ok")
    changes = [
        ({"history_stride": 2}, "history_stride"),
        ({"control_period_s": 0.12}, "control_period_s: file 0.12, world 0.1"),
        ({"fov_deg": 90.0}, "fov_deg"),
        ({"a_min": -1.0}, "a_min"),
        ({"a_max": 2.0}, "a_max"),
        ({"omega_max": 1.0}, "omega_max"),
        ({"v_max": 1.5}, "v_max: file 1.5, world 1"),
        ({"image_width": 40}, "aspect"),
    ]
    for change, key in changes:
        with pytest.raises(ValueError, match=key):
            check_world_match(replace(spec, **change), world, "other")


def test_filter_specs_are_registered():
    check_filter("onnx:some/file.onnx")
    check_filter("student")
    with pytest.raises(ValueError, match="needs an argument"):
        check_filter("onnx:")


def test_dcbf_eval_runs_an_untrained_export(untrained_file, tmp_path):
    out = tmp_path / "eval.json"
    spec = f"onnx:{untrained_file}"
    rc = main(["eval", "--scene", SCENE, "--nominal", "forward", "--filter", spec, "--trials", "1", "--workers", "1", "--quiet", "--json", str(out)])
    assert rc == 0
    (row,) = json.loads(out.read_text())
    assert row["filter"] == spec and row["trials"] == 1 and row["nominal"] == "forward"
    assert 0.0 <= row["SR"] <= 1.0 and np.isfinite(row["T_s"])


def test_student_spec_exports_the_shipped_student_once(world, random_checkpoint, tmp_path, monkeypatch):
    """`student` in the lobby: the shipped lobby checkpoint (here a copy saved to tmp_path), exported, checked and cached."""
    shipped = tmp_path / "pretrained"
    shipped.mkdir()
    monkeypatch.setattr(checkpoint_module, "PRETRAINED_DIR", shipped)
    monkeypatch.setenv("DCBF_CACHE_DIR", str(tmp_path / "cache"))
    with pytest.raises(ValueError, match="no shipped student for scene 'lobby'"):
        make_filter("student", world)
    shutil.copy(random_checkpoint, shipped / f"{SCENE}.pt")
    filt = make_filter("student", world)
    assert filt.name == "student"
    (cached,) = (tmp_path / "cache" / "students").glob(f"{SCENE}-*.onnx")
    assert cached.name.endswith("-schema2.onnx")  # a cached file of an older format (schema 1) is not picked up
    assert filt.runtime.path == cached
    check_student_onnx(cached, f"student:{SCENE}")
    stamp = cached.stat().st_mtime_ns
    assert make_filter("student", world).runtime.path == cached and cached.stat().st_mtime_ns == stamp  # cached, not re-exported
