"""The stopping error: teacher clearance - student clearance, paired by trial, human collisions left out."""

import numpy as np
import pytest

from dcbf.evaluation.stopping import stopping_errors, stopping_summary


def trial(index, outcome, static):
    return {"index": index, "outcome": outcome, "min_static_m": static}


def test_errors_pair_by_index_and_drop_human_collisions():
    teacher = [trial(0, "TO", 0.10), trial(1, "TO", 0.10), trial(2, "D", 0.30), trial(3, "success", 0.40)]
    student = [trial(3, "S", -0.02), trial(1, "TO", 0.04), trial(2, "TO", 0.05), trial(0, "D", 0.2), trial(9, "TO", 0.0)]
    errors = stopping_errors(teacher, student)
    np.testing.assert_allclose(errors, [0.42, 0.06], atol=1e-12)  # trial 3 (contact), trial 1; 0 and 2 had a D, 9 has no teacher trial


def test_summary_counts_errors_beyond_the_clearance():
    s = stopping_summary(np.array([0.0, 0.05, 0.12, 0.2]), clearance_m=0.10)
    assert s["trials"] == 4 and s["beyond_clearance_share"] == 0.5
    assert s["p50_m"] == pytest.approx(0.085) and s["mean_m"] == pytest.approx(0.0925)
    assert stopping_summary(np.array([]), 0.1)["trials"] == 0


def test_records_without_static_clearance_are_refused():
    with pytest.raises(ValueError, match="rerun `dcbf eval --json`"):
        stopping_errors([{"index": 0, "outcome": "TO", "min_distance_m": 0.1}], [trial(0, "TO", 0.1)])
    with pytest.raises(ValueError, match="share no trial index"):
        stopping_errors([trial(0, "TO", 0.1)], [trial(1, "TO", 0.1)])
