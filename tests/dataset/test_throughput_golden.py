"""The fast collection and evaluation paths give what the baseline commit dd8e449 gave on fixed seeds.

The golden files (``tests/golden``) were written once by ``tests/golden/make_throughput_golden.py``
run against dd8e449, before the single-state teacher, the compiled distances, the IL forward
without torch overhead and the buffered writer: the same episodes, outcomes and labels to 1e-9,
the frames bit for bit (a SHA-256 per episode), the evaluation's per-trial outcomes, steps,
interventions, times and distances. The at-rest ending (which the baseline lacks) is off here.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
_spec = importlib.util.spec_from_file_location("make_throughput_golden", GOLDEN / "make_throughput_golden.py")
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)


def test_collection_equals_the_baseline_commit(tmp_path):
    from teacher_drake.dataset.collect import collect

    collect(golden.collect_config(rest_stop_s=None), tmp_path / "d", quiet=True)
    new = golden.dataset_arrays(tmp_path / "d")
    old = np.load(GOLDEN / "throughput_collect.npz")
    assert set(new) == set(old.files)
    for name in old.files:
        a, b = new[name], old[name]
        assert a.shape == b.shape, name
        if np.issubdtype(b.dtype, np.floating):
            np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-9, equal_nan=True, err_msg=name)
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)


def test_evaluation_equals_the_baseline_commit():
    old = json.loads((GOLDEN / "throughput_eval.json").read_text())
    new = golden.eval_json()
    assert [(r["nominal"], r["filter"]) for r in new] == [(r["nominal"], r["filter"]) for r in old]
    for a, b in zip(new, old):
        assert a["metrics"] == pytest.approx(b["metrics"], abs=1e-9)
        for ta, tb in zip(a["per_trial"], b["per_trial"], strict=True):
            exact = {k: v for k, v in tb.items() if not isinstance(v, float)}
            assert {k: ta[k] for k in exact} == exact
            assert {k: ta[k] for k in tb if k not in exact} == pytest.approx({k: v for k, v in tb.items() if k not in exact}, abs=1e-9)
