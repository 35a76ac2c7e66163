"""The fast collection and evaluation paths give what the golden commit gave on fixed seeds.

The golden files (``tests/golden``) were written by ``tests/golden/make_throughput_golden.py`` at the
commit its docstring names: dd8e449, before the single-state teacher, the compiled distances, the IL
forward without torch overhead and the buffered writer; then f630f11, c269750 and d269dc9, where the
teacher's visibility rule or clearance changed on purpose (the script lists every array that moved). The
at-rest ending is off.

What is compared, and how closely, depends on whether a network is in the loop:

- **No network** (the expert and ``forward`` nominals, alone or under the teacher): numpy, CasADi,
  numba and VTK only, with no kernel chosen by CPU in the loop (unchanged under torch's other
  kernels here, and on the machine where the IL episodes failed). Every per-step array to 1e-9, the
  frames bit for bit (a SHA-256 per episode), the outcome and the length; the evaluation's per-trial
  outcomes, steps, interventions, times and distances, and its metrics.
- **A network in the loop** (the IL nominal): torch's convolution and matrix product take a kernel
  by CPU (oneDNN's ISA, MKL's code path), and their last bit differs between machines. Measured
  here (``MKL_CBWR=COMPATIBLE`` or ``ONEDNN_MAX_CPU_ISA=SSE41``, each standing for another CPU): the
  pose differs by 2e-8 m after one step, a frame pixel then rounds the other way and the IL command
  at the second step moves by up to 1.5e-3; after 2 s the poses are 0.2 m apart. No horizon past the
  first step has a bound worth stating, so these episodes are compared on what the seed fixes (the
  trial, the rollout) and on their first step, whose inputs are the same on every machine: the
  command to ``NETWORK_ATOL``. Their outcome is a property of the chaos, not of the code, and is not
  compared; the expert and ``forward`` episodes hold the collection and evaluation code to its
  answers, and ``tests/nominal`` holds the IL forward to the torch module it replaces.

``tests/foundation/test_portable.py`` runs these tests again under torch's other kernel families,
so a comparison that holds only on the developer's CPU fails on the developer's CPU.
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

NETWORK_NOMINALS = frozenset({"il"})
"""Nominal policies with a network in the loop: compared on their seed and first step only."""
NETWORK_ATOL = 1e-5
"""The first step's commands of a network episode (float32 network, same inputs on every CPU; measured <= 2e-7)."""
_SEED_FIXED = ("episode_nominal", "episode_rollout", "episode_trial_seed", "episode_trial_index")

pytestmark = pytest.mark.portable


def _episodes(arrays: dict[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
    """The dataset cut into episodes: each step array's rows (``history`` made episode-local), each episode array's entry."""
    ends = arrays["episode_ends"]
    starts = np.concatenate([[0], ends[:-1]])
    n_rows = int(ends[-1])
    out = []
    for e, (s, t) in enumerate(zip(starts, ends)):
        ep = {name: a[s:t] for name, a in arrays.items() if a.shape[:1] == (n_rows,)}
        ep["history"] = ep["history"] - s
        ep.update({name: a[e] for name, a in arrays.items() if a.shape[:1] == ends.shape and name != "history"})
        ep["length"] = np.int64(t - s)
        out.append(ep)
    return out


def _assert_equal(a, b, name: str, atol: float) -> None:
    assert a.shape == b.shape, name
    if np.issubdtype(b.dtype, np.floating):
        np.testing.assert_allclose(a, b, rtol=0.0, atol=atol, equal_nan=True, err_msg=name)
    else:
        np.testing.assert_array_equal(a, b, err_msg=name)


def test_collection_equals_the_baseline_commit(tmp_path):
    from teacher_drake.dataset.collect import collect

    collect(golden.collect_config(rest_stop_s=None), tmp_path / "d", quiet=True)
    new = golden.dataset_arrays(tmp_path / "d")
    old = {name: a for name, a in np.load(GOLDEN / "throughput_collect.npz").items()}
    assert set(new) == set(old)
    nominals = golden.COLLECT["nominals"]
    new_eps, old_eps = _episodes(new), _episodes(old)
    assert len(new_eps) == len(old_eps)
    n_network = 0
    for e, (a, b) in enumerate(zip(new_eps, old_eps)):
        for name in _SEED_FIXED:
            assert a[name] == b[name], f"episode {e}: {name}"
        if nominals[int(b["episode_nominal"])] in NETWORK_NOMINALS:
            n_network += 1
            for name in b:
                if b[name].ndim >= 1 and name not in ("frames_sha256",):
                    _assert_equal(a[name][:1], b[name][:1], f"episode {e} step 0: {name}", NETWORK_ATOL)
            continue
        for name in b:
            _assert_equal(np.asarray(a[name]), np.asarray(b[name]), f"episode {e}: {name}", 1e-9)
    assert 0 < n_network < len(old_eps)  # both kinds are compared


def test_evaluation_equals_the_baseline_commit():
    old = json.loads((GOLDEN / "throughput_eval.json").read_text())
    new = golden.eval_json()
    assert [(r["nominal"], r["filter"]) for r in new] == [(r["nominal"], r["filter"]) for r in old]
    assert {r["nominal"] for r in old} - NETWORK_NOMINALS  # a deterministic cell is compared in full
    for a, b in zip(new, old):
        assert len(a["per_trial"]) == len(b["per_trial"])
        for ta, tb in zip(a["per_trial"], b["per_trial"]):
            assert (ta["index"], ta["behaviour"]) == (tb["index"], tb["behaviour"])
            np.testing.assert_allclose(ta["start"] + ta["goal"], tb["start"] + tb["goal"], rtol=0.0, atol=1e-9)
        if b["nominal"] in NETWORK_NOMINALS:
            continue
        assert a["metrics"] == pytest.approx(b["metrics"], abs=1e-9)
        for ta, tb in zip(a["per_trial"], b["per_trial"]):
            exact = {k: v for k, v in tb.items() if not isinstance(v, float)}
            assert {k: ta[k] for k in exact} == exact
            assert {k: ta[k] for k in tb if k not in exact} == pytest.approx({k: v for k, v in tb.items() if k not in exact}, abs=1e-9)
