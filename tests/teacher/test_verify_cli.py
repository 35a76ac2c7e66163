"""`dcbf verify-barrier`: table, JSON, C code, and a non-zero exit when a check fails."""

from __future__ import annotations

import json

import numpy as np

from dcbf.cli import main
from teacher_drake.cbf import verification


def test_json_report_passes(capsys, tmp_path):
    assert main(["verify-barrier", "--samples", "300", "--seed", "3", "--json", "--codegen", str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["passed"] and report["seed"] == 3
    names = [c["name"] for c in report["checks"]]
    assert any("Clarabel" in n for n in names) and any("closed loop" in n for n in names)
    assert any("singular" in n for n in names) and any("sigma_h" in n for n in names)
    for name in ("dcbf_dpcbf.c", "dcbf_human.c"):
        text = (tmp_path / name).read_text()
        assert "_batch(" in text and "casadi_real" in text


def test_table_and_symbolic_printout(capsys):
    assert main(["verify-barrier", "--samples", "200"]) == 0
    out = capsys.readouterr().out
    assert "Lf h =" in out and "Lg h =" in out and "k_lambda" in out and "eps_v" in out
    assert "all checks passed" in out


def test_failure_exits_non_zero(capsys, monkeypatch):
    monkeypatch.setattr(verification, "FD_TOL", 1e-15)
    assert main(["verify-barrier", "--samples", "200", "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and "SOME CHECKS FAILED" in out and "Lf h =" not in out


def test_closed_loop_reaches_the_boundary():
    # The invariance check must exercise active constraints: some episode drives h close to zero.
    run = verification.closed_loop(np.random.default_rng(0), 20)
    assert run.checked.sum() >= 15
    assert np.min(run.min_h[run.checked]) >= -1e-6  # this test's own bound; measured +4e-4
    assert np.min(run.min_h[run.checked]) < 0.02
