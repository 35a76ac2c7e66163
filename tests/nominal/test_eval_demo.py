"""dcbf demo at a tiny scale: the table, the JSON and the two videos of a trial where the teacher intervened."""

import json

from teacher_drake.cli import main

SCENE = "lobby"  # the built-in scene of the conftest fixtures


def test_eval_demo_writes_table_json_and_videos(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--scene", SCENE, "--trials", "2", "--seed", "0", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| lobby | expert | none | 2 |" in printed and "| lobby | expert | teacher | 2 |" in printed
    assert f"output folder: {out.resolve()}" in printed.splitlines()[-1]
    results = json.loads((out / "results.json").read_text())
    assert [r["filter"] for r in results] == ["none", "teacher"]
    assert (out / "results.md").read_text().startswith("| Scene |")
    teacher_trials = results[1]["per_trial"]
    assert any(t["interventions"] > 0 for t in teacher_trials)  # seed 0: the teacher acts in trial 0 or 1
    videos = sorted(out.glob("trial_*_*.mp4"))
    assert [v.name.rsplit("_", 1)[1] for v in videos] == ["none.mp4", "teacher.mp4"]
    assert all(v.stat().st_size > 1000 for v in videos)
