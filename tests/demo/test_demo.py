"""dcbf demo: the full chain at tiny scale, and the quick demo on a student exported from it."""

import json

import numpy as np
import pytest

from dcbf.cli import main
from dcbf.evaluation.demo import TINY, run_full_demo

SCENE = "lobby"


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    return run_full_demo(SCENE, out=tmp_path_factory.mktemp("full"), config=TINY, workers=1, quiet=True)


def test_full_chain_is_dcbf_distill(full):
    folder = full.folder
    assert (folder / "collect" / "data" / "dataset.json").is_file()
    assert full.filter_file == folder / "filter.onnx" and full.filter_file.stat().st_size > 10_000
    report = json.loads((folder / "report.json").read_text())
    assert (folder / report["student"]).is_file() and len(report["rounds"]) == TINY.rounds
    assert [r.filter for r in full.results] == ["none", "teacher", "student"] and all(r.trials == TINY.trials for r in full.results)
    assert report["config"]["episodes"] == TINY.episodes and report["config"]["scene"] == SCENE
    assert f"| {SCENE} | forward | student | {TINY.trials} |" in full.table


def test_quick_demo_writes_table_filter_boundary_and_video(full, tmp_path, capsys):
    out = tmp_path / "demo"
    student = str(full.folder / json.loads((full.folder / "report.json").read_text())["student"])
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
    from student_edge.overlay import draw_commands

    def orange_centroid_x(omega: float) -> float:
        view = np.zeros((400, 200, 3), np.uint8)
        drawn = draw_commands(view, np.array([0.0, 0.0]), np.array([1.0, omega]), -2.0, 1.0, 1.5)
        band = drawn[300:350]  # the safe arrow's shaft (it rises 80 px from y = 392); the labels sit below y = 355
        orange = (band[..., 0] > 200) & (band[..., 1] > 100) & (band[..., 1] < 180) & (band[..., 2] < 60)
        assert orange.any()
        return float(np.nonzero(orange)[1].mean())

    assert orange_centroid_x(1.5) < 100 - 20  # a left (counter-clockwise) turn leans left
    assert orange_centroid_x(-1.5) > 100 + 20


def test_caption_is_drawn_once_on_its_box():
    """The top-left caption changes only the pixels of its dark box (the old white outline at thickness 2 ran wider than
    the thin text over it and printed the caption twice, shifted), and the text on it is white."""
    from teacher_drake.world.video import caption_box, compose

    view = np.full((120, 240, 3), 150, np.uint8)
    top = np.full((120, 120, 3), 150, np.uint8)
    caption = "expert+student t=12.3s v=0.52  success"
    plain, drawn = compose(view, top), compose(view, top, caption)
    x0, y0, x1, y1 = caption_box(caption)
    changed = np.any(drawn != plain, axis=2)
    outside = changed.copy()
    outside[max(y0, 0) : y1 + 1, x0 : x1 + 1] = False
    assert changed.any() and not outside.any()
    box = drawn[max(y0, 0) : y1 + 1, x0 : x1 + 1]
    assert (box.max(axis=2) < 40).mean() > 0.6 and (box.min(axis=2) > 200).any()  # dark box, white text


def test_intervention_steps_count_moves_beyond_the_metrics_eps():
    """A student's residual moves every command a little (the flag counted all of them): only moves beyond
    student_edge.metrics.EPS (0.05) are interventions."""
    from types import SimpleNamespace

    from dcbf.evaluation.demo import intervention_steps

    u_nom = np.zeros((6, 2))
    u_safe = u_nom + np.array([[1e-3, 0.0], [0.0, -2e-3], [-0.3, 0.0], [0.04, 0.0], [0.03, 0.03], [0.0, 0.5]])
    assert intervention_steps(SimpleNamespace(u_nom=u_nom, u_safe=u_safe)) == 2  # -0.3 and 0.5; not 0.04 or |(0.03, 0.03)| = 0.042
    assert intervention_steps(SimpleNamespace(u_nom=np.zeros((0, 2)), u_safe=np.zeros((0, 2)))) == 0
