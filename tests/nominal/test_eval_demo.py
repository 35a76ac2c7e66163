"""dcbf demo at a tiny scale with the student shipped for the scene: the table, the JSON and the filter file."""

import json

from dcbf.cli import main

SCENE = "lobby"


def test_eval_demo_runs_the_shipped_student(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--scene", SCENE, "--trials", "2", "--seed", "0", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for name in ("none", "teacher", "student"):
        assert f"| lobby | expert | {name} | 2 |" in printed
    assert f"output folder: {out.resolve()}" in printed.splitlines()[-1]
    results = json.loads((out / "results.json").read_text())
    assert [r["filter"] for r in results] == ["none", "teacher", "student"]
    assert (out / "results.md").read_text().startswith("| Scene |")
    assert (out / "filter.onnx").stat().st_size > 10_000
    student_trials = results[2]["per_trial"]
    assert any(t["interventions"] > 0 for t in student_trials)  # a trained student acts on the expert at seed 0
    assert len(list(out.glob("trial_*_student.mp4"))) == 1
    assert (out / "boundary.png").stat().st_size > 5000
