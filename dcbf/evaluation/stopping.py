"""Where a filter stops against where its teacher stops: the stopping error, paired trial by trial (issue 36).

Two filters run on the same seeded trials (``dcbf eval``: the same start, goal and human for every filter), so
trial i of one is trial i of the other. A trial's static clearance is the smallest robot-to-static-geometry
surface distance over the episode (``min_static_m`` of ``closed_loop.trial_summary``, m; < 0: contact). With the
``forward`` nominal every trial drives at a wall and parks, so the clearance is where it stopped; the teacher
stops ``TeacherConfig.static_clearance`` beyond contact.

The stopping error of trial i is teacher clearance - student clearance (m): > 0 the student came closer to the
wall than its teacher, and an error above the teacher's clearance is a contact. Trials that either filter ended
in a human collision are left out (their ending says nothing about the wall). Pure functions of the per-trial
records, no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

PERCENTILES = (5, 25, 50, 75, 95)
"""Percentiles of the stopping error reported by ``stopping_summary``."""


def stopping_errors(teacher: Sequence[Mapping[str, Any]], student: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """(n,) teacher - student static clearance per trial (m), over the trials both ran and neither ended in 'D'.

    ``teacher`` and ``student``: per-trial records (``per_trial`` of a ``dcbf eval --json`` row) with
    ``index``, ``outcome`` and ``min_static_m``. ValueError when the two sets share no trial index, or a
    record lacks ``min_static_m`` (written before it existed: rerun the evaluation).
    """
    by_index = {int(t["index"]): t for t in teacher}
    pairs = [(by_index[int(s["index"])], s) for s in student if int(s["index"]) in by_index]
    if not pairs:
        raise ValueError("stopping_errors: the teacher's and the student's trials share no trial index (same scene, nominal and seed?)")
    for t, s in pairs:
        if "min_static_m" not in t or "min_static_m" not in s:
            raise ValueError("stopping_errors: a per-trial record has no min_static_m (written before it existed): rerun `dcbf eval --json`")
    kept = [(t, s) for t, s in pairs if t["outcome"] != "D" and s["outcome"] != "D"]
    return np.array([float(t["min_static_m"]) - float(s["min_static_m"]) for t, s in kept], dtype=np.float64)


def stopping_summary(errors: np.ndarray, clearance_m: float) -> dict[str, Any]:
    """The stopping error's distribution: count, mean, ``PERCENTILES`` (m), and the share of trials whose error
    exceeds ``clearance_m`` (the teacher's clearance: the student would touch where the teacher stops)."""
    errors = np.asarray(errors, dtype=np.float64)
    if errors.size == 0:
        return {"trials": 0, "mean_m": None, **{f"p{q}_m": None for q in PERCENTILES}, "beyond_clearance_share": None}
    return {
        "trials": int(errors.size),
        "mean_m": float(errors.mean()),
        **{f"p{q}_m": float(np.percentile(errors, q)) for q in PERCENTILES},
        "beyond_clearance_share": float(np.mean(errors > clearance_m)),
    }
