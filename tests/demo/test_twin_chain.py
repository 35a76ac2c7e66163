"""benchmarks/twin_chain.py at the tiniest scale: video -> twin -> dcbf distill (dataset -> student -> DAgger round -> ONNX -> table), as real dcbf commands."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.expensive

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "twin_chain.py"
TINY = ["--episodes", "1", "--epochs", "1", "--rounds", "1", "--round-episodes", "1", "--round-epochs", "1", "--validation-trials", "1", "--trials", "1",
        "--per-state", "2", "--workers", "1", "--no-truth"]
STAGES = ["render", "reconstruct", "validate", "distill"]
NOMINALS = ("expert", "forward")


def _run(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), "--out", str(out), *TINY, *extra], cwd=ROOT, capture_output=True, text=True, timeout=900)


def _stage_lines(stdout: str) -> list[str]:
    return [ln for ln in stdout.splitlines() if ln.startswith("[")]


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    # The chain's mechanics, whatever the reconstruction's obstacle gates say of this room (their own tests pin them).
    out = tmp_path_factory.mktemp("twin")
    proc = _run(out, "--accept-low-quality")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc


def test_every_documented_command_is_printed_and_run_in_order(chain):
    out, proc = chain
    lines = _stage_lines(proc.stdout)
    assert [ln[1:ln.index("]")] for ln in lines] == STAGES
    assert all("] $ " in ln for ln in lines)  # printed as run, none skipped on a fresh folder
    assert "dcbf distill " + str(out / "twin") + " --out " + str(out / "distill") in proc.stdout
    assert (out / "twin" / "scene.yaml").is_file() and (out / "distill" / "collect" / "data" / "dataset.json").is_file()
    assert (out / "distill" / "round1" / "data" / "dataset.json").is_file()  # the DAgger round ran on the twin


def test_table_has_none_teacher_and_the_student_for_both_nominals(chain):
    out, proc = chain
    results = json.loads((out / "results.json").read_text())
    rows = [(r["nominal"], r["filter"], r["trials"]) for r in results["eval_twin"]]
    assert rows == [(n, f, 1) for n in NOMINALS for f in ("none", "teacher", "student")]
    table = (out / "results.md").read_text()
    for n in NOMINALS:
        for f in ("none", "teacher", "student"):
            assert f"| {out / 'twin'} | {n} | {f} | 1 |" in table
    assert [r["round"] for r in results["rounds"]] == [1]
    assert set(results["stages"]) == set(STAGES) and all(s["wall_s"] > 0 for s in results["stages"].values())
    assert proc.stdout.splitlines()[-1].startswith("twin chain, room 228:")


def test_reconstruction_quality_is_measured_against_the_true_room(chain):
    out, _ = chain
    q = json.loads((out / "results.json").read_text())["reconstruction"]
    assert q["registered_fraction"] >= 0.95 and q["scale_source"] == "aruco"
    assert q["gates_passed"] == (q["failed_checks"] == [])
    assert q["scale_error"] < 0.03 and q["center_error_median_m"] < 0.05
    assert sorted(q["footprint_iou"]) == ["ob0", "ob1", "ob2"] == [f"ob{k}" for k in range(q["room"]["obstacles"])]
    assert all(0.0 <= v <= 1.0 for v in q["footprint_iou"].values())
    assert q["found"] == sum(v >= 0.5 for v in q["footprint_iou"].values())


def test_exported_student_passes_the_checker(chain):
    from export.check import check_student_onnx

    out, _ = chain
    student = json.loads((out / "distill" / "report.json").read_text())["student"]
    report = check_student_onnx(out / "distill" / "filter.onnx", out / "distill" / student, dataset=out / "distill" / "collect" / "data")
    # a round's student is trained on several datasets (its recorded hash combines theirs), round 0's on the first alone
    assert report.against == "pytorch" and report.dataset_hash_matches == (student == "train/student/student.pt")
    assert max(report.max_abs_err.values()) <= report.atol


def test_rerun_skips_every_finished_stage(chain):
    out, _ = chain
    proc = _run(out, "--accept-low-quality")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(_stage_lines(proc.stdout)) == len(STAGES)
    assert [ln for ln in _stage_lines(proc.stdout) if "done, skipping" not in ln] == []


def test_refused_twin_stops_the_chain_with_causes_and_remedy(chain, tmp_path):
    out, _ = chain
    (tmp_path / "video").mkdir()
    shutil.copy(out / "video" / "room.mp4", tmp_path / "video" / "room.mp4")  # the same film, too few frames kept
    proc = _run(tmp_path, "--frames", "10")
    assert proc.returncode == 2
    assert "the twin was refused" in proc.stderr and "registered_fraction" in proc.stderr and "Remedy:" in proc.stderr
    assert "--accept-low-quality" in proc.stderr
    assert not (tmp_path / "distill").exists()  # nothing collected in a refused twin
