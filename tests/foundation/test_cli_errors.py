"""CLI error paths: each job fails with a message naming the problem, a non-zero exit code, and nothing half-written."""

from __future__ import annotations

import json

import pytest

from dcbf.cli import main
from teacher_drake.cbf import verification


def test_demo_on_an_unknown_scene_fails_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--scene", "nowhere", "--trials", "1", "--workers", "1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "dcbf demo: error: nowhere: not a scene folder" in err and "built-in: library, lobby, outside" in err
    assert not out.exists()
    assert main(["demo", "--trials", "0", "--workers", "1", "--out", str(out), "--quiet"]) == 2
    assert "trials must be >= 1, got 0" in capsys.readouterr().err
    assert not out.exists()


def test_scene_render_of_a_bad_scene_names_the_problem(tmp_path, caplog):
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "scene.yaml").write_text("name: bad\nboundary: [[0, 0], [4, 0], [4, 3], [0, 3]]\nwobble: 3\n")
    image = tmp_path / "bad.png"
    assert main(["scene", "render", str(folder), "--out", str(image)]) != 0
    assert "unknown key(s) ['wobble'] for Scene" in caplog.text
    assert not image.exists()
    caplog.clear()
    assert main(["scene", "render", str(tmp_path / "none"), "--out", str(image)]) != 0
    assert "not a scene folder" in caplog.text and not image.exists()


def test_reconstruct_on_a_missing_video_fails_before_writing(tmp_path, caplog):
    out = tmp_path / "twin"
    assert main(["reconstruct", str(tmp_path / "missing.mp4"), "--out", str(out), "--quiet"]) != 0
    assert "missing.mp4: OpenCV cannot open this video" in caplog.text and "ffmpeg" in caplog.text
    assert not out.exists()


def test_verify_barrier_rejects_zero_samples(capsys):
    assert main(["verify-barrier", "--samples", "0"]) == 2
    captured = capsys.readouterr()
    assert "dcbf verify-barrier: error: --samples must be >= 1, got 0" in captured.err and captured.out == ""


def test_verify_barrier_json_exits_1_when_a_check_fails(capsys, monkeypatch):
    monkeypatch.setattr(verification, "QP_TOL", 0.0)  # the QP matches Clarabel to ~1e-10, not exactly
    assert main(["verify-barrier", "--samples", "40", "--json"]) == 1
    report = json.loads(capsys.readouterr().out)  # still valid JSON, and it says which check failed
    assert report["passed"] is False
    assert [c["name"] for c in report["checks"] if not c["passed"]] == ["qp: |u - u_Clarabel|"]


@pytest.mark.parametrize("budget", ["0", "-5"])
def test_train_nominal_rl_refuses_an_empty_budget(tmp_path, capsys, budget):
    out = tmp_path / "rl.pt"
    assert main(["train-nominal", "rl", "--scene", "lobby", "--budget", budget, "--out", str(out), "--quiet"]) == 2
    assert f"dcbf train-nominal: error: --budget must be >= 1, got {budget}" in capsys.readouterr().err
    assert not out.exists()
