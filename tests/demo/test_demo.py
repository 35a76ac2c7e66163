"""dcbf demo: the full chain at tiny scale, and the quick demo on a student exported from it."""

import json

import numpy as np
import pytest

from teacher_drake.cli import main
from teacher_drake.evaluation.demo import TINY, run_full_demo

SCENE = "lobby"


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    return run_full_demo(SCENE, out=tmp_path_factory.mktemp("full"), scale=TINY, quiet=True)


def test_full_chain_runs_collect_to_eval(full):
    folder = full.folder
    assert (folder / "data" / "dataset.json").is_file()
    assert (folder / "student" / "student.pt").is_file()
    assert full.filter_file.is_file() and full.filter_file.stat().st_size > 10_000
    results = json.loads((folder / "results.json").read_text())
    assert [r["filter"] for r in results] == ["none", "teacher", "student"]
    assert all(r["trials"] == TINY.eval_trials for r in results)
    info = json.loads((folder / "scale.json").read_text())
    assert info["episodes"] == TINY.episodes and info["scene"] == SCENE


def test_quick_demo_writes_table_filter_boundary_and_video(full, tmp_path, capsys):
    out = tmp_path / "demo"
    student = str(full.folder / "student" / "student.pt")
    code = main(["demo", "--scene", SCENE, "--student", student, "--trials", "2", "--workers", "1", "--quiet", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    for name in ("none", "teacher", "student"):
        assert f"| {SCENE} | expert | {name} | 2 |" in printed
    assert f"output folder: {out.resolve()}" in printed.splitlines()[-1]
    results = json.loads((out / "results.json").read_text())
    assert [r["filter"] for r in results] == ["none", "teacher", "student"]
    assert (out / "filter.onnx").is_file()
    student_trials = results[2]["per_trial"]
    if any(t["interventions"] > 0 for t in student_trials):
        videos = sorted(out.glob("trial_*_student.mp4"))
        assert len(videos) == 1 and videos[0].stat().st_size > 1000
        assert (out / "boundary.png").stat().st_size > 5000
    else:  # an (almost) untrained student may pass everything through: then nothing is filmed, and it says so
        assert "intervened in no trial" in printed


def test_commands_are_drawn_on_the_view():
    from teacher_drake.world.video import draw_commands

    def orange_centroid_x(omega: float) -> float:
        view = np.zeros((400, 200, 3), np.uint8)
        drawn = draw_commands(view, np.array([0.0, 0.0]), np.array([1.0, omega]))
        band = drawn[300:350]  # the safe arrow's shaft (it rises 80 px from y = 392); the labels sit below y = 355
        orange = (band[..., 0] > 200) & (band[..., 1] > 100) & (band[..., 1] < 180) & (band[..., 2] < 60)
        assert orange.any()
        return float(np.nonzero(orange)[1].mean())

    assert orange_centroid_x(1.5) < 100 - 20  # a left (counter-clockwise) turn leans left
    assert orange_centroid_x(-1.5) > 100 + 20
