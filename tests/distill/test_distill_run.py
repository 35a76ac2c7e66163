"""dcbf distill end to end at tiny scale: the files it ends with, the round selection, reuse, refusal, and kill -9 at every stage."""

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from distill_script import SCRIPTED, TINY, digest, scripted_validator

from dcbf.evaluation.distill import ConfigMismatch, main

SCRIPT = Path(__file__).with_name("distill_script.py")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The uninterrupted tiny run (2 rounds, scripted validation scores), in a folder given as '.' like the killed runs."""
    folder = tmp_path_factory.mktemp("distill")
    here = os.getcwd()
    os.chdir(folder)
    try:
        started = []
        main(TINY, Path("."), quiet=True, hook=lambda s, p: started.append(s) if p == "start" else None, validator=scripted_validator)
    finally:
        os.chdir(here)
    return folder, started


def test_run_ends_with_a_checked_filter_a_report_and_a_boundary_figure(tiny):
    from export.check import check_student_onnx

    folder, started = tiny
    assert started == ["collect", "augment", "train", "round1", "round2", "export", "evaluate"]
    report = json.loads((folder / "report.json").read_text())
    assert set(report["stages"]) == set(started) and all(s >= 0 for s in report["stages"].values())
    assert [r["round"] for r in report["rounds"]] == [1, 2] and all({"SR", "CFR", "kept"} <= set(r) for r in report["rounds"])
    rows = report["evaluation"]
    assert [(r["nominal"], r["filter"], r["trials"]) for r in rows] == [("forward", f, 1) for f in ("none", "teacher", "student")]
    assert all(len(r["per_trial"]) == 1 for r in rows)  # the rows dcbf eval --json writes
    assert report["data"]["collect"]["episodes"] == 2 and report["held_out"]["states"] > 0
    check = check_student_onnx(folder / "filter.onnx", folder / "round2" / "student" / "student.pt", dataset=folder / "collect" / "data")
    assert check.against == "pytorch"
    assert (folder / "boundary.png").stat().st_size > 5000
    md = (folder / "report.md").read_text()
    assert "| forward | student | 1 |" in md and "## DAgger rounds" in md and "## Wall time per stage" in md


def test_a_worse_round_is_dropped_and_the_next_starts_from_the_better_student(tiny):
    from teacher_drake.dataset.store import open_dataset
    from teacher_drake.provenance import file_sha256

    folder, _ = tiny
    report = json.loads((folder / "report.json").read_text())
    assert [r["kept"] for r in report["rounds"]] == [False, True]
    assert [(r["SR"], r["CFR"]) for r in report["rounds"]] == [SCRIPTED["round1"], SCRIPTED["round2"]]
    assert report["rounds"][1]["previous_from"] == "train" and report["kept"] == "round2"
    round0 = file_sha256(folder / "train" / "student" / "student.pt")
    # round 2 drove the round-0 student (round 1's was dropped) and was fine-tuned from it
    assert open_dataset(folder / "round2" / "data").meta["config"]["student_file"]["sha256"] == file_sha256(folder / "train" / "filter.onnx")
    assert json.loads((folder / "round2" / "student" / "report.json").read_text())["init_sha256"] == round0
    assert json.loads((folder / "export" / "done.json").read_text())["result"]["from"] == "round2"
    # the aggregate: round 2 fine-tuned on the initial data and both rounds' student rollouts
    assert json.loads((folder / "round2" / "student" / "report.json").read_text())["datasets"] == ["collect/data", "round1/data", "round2/data"]


def test_validation_runs_real_episodes_on_the_validation_trial_seeds(tiny):
    from teacher_drake.seeds import validation_trial_seed
    from teacher_drake.world.scenarios import sample_trial

    folder, _ = tiny
    trial = sample_trial(TINY.scene, validation_trial_seed(TINY.seed), 0)
    for stage in ("train", "round1", "round2"):
        rows = json.loads((folder / stage / "validation.json").read_text())["rows"]
        assert [(r["nominal"], r["trials"], r["trial_set"]) for r in rows] == [("forward", TINY.validation_trials, "validation")]
        assert rows[0]["per_trial"][0]["start"] == [float(v) for v in trial.start]


def test_each_rounds_rollouts_run_on_trials_of_their_own_seed(tiny):
    """Collection seed K draws trial seed 1e6 + K: the initial data on 1e6 + 0, round r's student rollouts on 1e6 + r,
    so no round drives the trials of the initial collection or of the round before it."""
    from teacher_drake.dataset.store import open_dataset

    folder, _ = tiny
    seeds = {name: sorted({int(e["trial_seed"]) for e in open_dataset(folder / name / "data").episodes}) for name in ("collect", "round1", "round2")}
    assert seeds == {"collect": [1_000_000], "round1": [1_000_001], "round2": [1_000_002]}
    assert [open_dataset(folder / name / "data").meta["config"]["collect"]["seed"] for name in ("collect", "round1", "round2")] == [0, 1, 2]


def test_rerun_reuses_every_stage_and_another_config_is_refused(tiny):
    folder, _ = tiny
    here = os.getcwd()
    os.chdir(folder)
    try:
        before = digest(Path("."))
        started = []
        main(TINY, Path("."), quiet=True, hook=lambda s, p: started.append(s), validator=scripted_validator)
        assert started == [] and digest(Path(".")) == before
        with pytest.raises(ConfigMismatch, match=r"episodes: 1 in DIR, 3 now.*round_lr: 0.0005 in DIR, 0.001 now"):
            main(replace(TINY, episodes=3, round_lr=1e-3), Path("."), quiet=True)
    finally:
        os.chdir(here)


KILLS = ["collect:episode", "augment:start", "train:checkpoint", "train:written", "round1:episode", "round1:checkpoint", "round2:written",
         "export:checking", "evaluate:start"]
"""One kill -9 inside every stage (and every part of a round), each in a fresh process on the folder the previous one left."""


@pytest.mark.expensive
def test_kill_9_in_every_stage_then_rerun_ends_with_the_same_files(tiny, tmp_path):
    folder, _ = tiny
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SCRIPT.parent), *sys.path])}
    for kill in [*KILLS, "none"]:
        proc = subprocess.run([sys.executable, str(SCRIPT), kill], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert proc.returncode == (0 if kill == "none" else -9), f"{kill}: {proc.stderr[-2000:]}"
        if kill == "export:checking":
            assert list(tmp_path.glob(".filter.onnx.*.tmp.onnx"))  # the kill left a half-done export behind
    assert digest(tmp_path) == digest(folder)


@pytest.mark.expensive
def test_a_budget_is_planned_from_a_measured_probe_and_the_rerun_keeps_the_plan(tmp_path, capsys):
    config = replace(TINY, rounds=0, budget_minutes=2.5)
    given = ("episodes", "round_episodes", "round_epochs")
    main(config, tmp_path, given=given, quiet=True)
    printed = capsys.readouterr().out
    rates = json.loads((tmp_path / "probe" / "done.json").read_text())["result"]["rates"]
    assert all(v > 0 for v in rates.values())
    planned = json.loads((tmp_path / "distill.json").read_text())
    assert planned["config"]["episodes"] == TINY.episodes and planned["config"]["epochs"] >= 1  # given sizes kept, the free one planned
    assert "estimated minutes" in printed and "of a 2.5-minute budget" in printed
    probe_s = json.loads((tmp_path / "probe" / "done.json").read_text())["wall_s"]
    assert sum(planned["plan"]["estimate_s"].values()) <= 60 * 2.5 - probe_s
    started = []
    main(config, tmp_path, given=given, quiet=True, hook=lambda s, p: started.append(s))
    assert started == []  # the probe's recorded rates give the same plan: nothing to redo, nothing refused
