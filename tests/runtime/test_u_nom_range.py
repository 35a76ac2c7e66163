"""The nominal command's range rule in ``SafetyFilter.step``: inside the training range as it is, beyond it clamped with
a warning, beyond it by more than ``U_NOM_UNIT_FACTOR`` widths a fail-safe (a unit error), at each edge."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from runtime_probe import SPEC, probe_expected

from student_edge.runtime import U_NOM_RANGE_KEYS, U_NOM_UNIT_FACTOR, FailSafeWarning, FilterSpec, InputWarning, SafetyFilter

SAFE = np.array([SPEC.a_min, 0.0])
WIDTH_A = SPEC.a_max - SPEC.a_min
WIDTH_OMEGA = 2 * SPEC.omega_max


def _frame(value: int = 90) -> np.ndarray:
    return np.full((SPEC.image_height, SPEC.image_width, 3), value, np.uint8)


def _step(filt: SafetyFilter, u_nom, speed: float = 0.3) -> np.ndarray:
    filt.reset()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        u = filt.step(_frame(), speed, u_nom, stamp_s=0.0)
    filt.caught = [w.category for w in caught]  # type: ignore[attr-defined]
    return u


def _model(u_nom, speed: float = 0.3) -> np.ndarray:
    return probe_expected(np.stack([_frame()] * 3), speed, u_nom)


EDGES = [
    # (u_nom, what the model is given, or None for a fail-safe)
    ((SPEC.a_max, SPEC.omega_max), (SPEC.a_max, SPEC.omega_max)),  # on the range's corner: inside
    ((SPEC.a_min, -SPEC.omega_max), (SPEC.a_min, -SPEC.omega_max)),
    ((SPEC.a_max - 1e-9, 0.0), (SPEC.a_max - 1e-9, 0.0)),  # just inside
    ((SPEC.a_max + 1e-6, 0.0), (SPEC.a_max, 0.0)),  # just beyond: clamped
    ((0.0, -SPEC.omega_max - 1e-6), (0.0, -SPEC.omega_max)),
    ((5.0, 0.0), (SPEC.a_max, 0.0)),  # 0.5 m/s from rest at T = 0.1 s
    ((SPEC.a_max + U_NOM_UNIT_FACTOR * WIDTH_A - 1e-6, 0.0), (SPEC.a_max, 0.0)),  # just within the factor: still clamped
    ((SPEC.a_min - U_NOM_UNIT_FACTOR * WIDTH_A + 1e-6, 0.0), (SPEC.a_min, 0.0)),
    ((SPEC.a_max + U_NOM_UNIT_FACTOR * WIDTH_A + 1e-6, 0.0), None),  # just beyond the factor: a unit error
    ((SPEC.a_min - U_NOM_UNIT_FACTOR * WIDTH_A - 1e-6, 0.0), None),
    ((0.0, SPEC.omega_max + U_NOM_UNIT_FACTOR * WIDTH_OMEGA + 1e-6), None),
    ((0.0, -SPEC.omega_max - U_NOM_UNIT_FACTOR * WIDTH_OMEGA - 1e-6), None),
    ((1e12, -1e12), None),  # the fuzz's one finite input the model used to extrapolate on
]


@pytest.mark.parametrize("u_nom, given", EDGES)
def test_u_nom_inside_is_used_beyond_is_clamped_far_beyond_brakes(probe_file, u_nom, given):
    filt = SafetyFilter(probe_file)
    u = _step(filt, u_nom)
    if given is None:
        np.testing.assert_array_equal(u, SAFE)
        assert "outside the range the training data covered" in filt.last_fail_safe and "unit error" in filt.last_fail_safe
        assert FailSafeWarning in filt.caught
        return
    assert filt.last_fail_safe is None
    np.testing.assert_allclose(u, _model(given), atol=1e-6)
    clamped = tuple(given) != tuple(u_nom)
    assert (InputWarning in filt.caught) == clamped
    assert (filt.last_warning is not None and "clamped" in filt.last_warning) == clamped


def test_a_clamp_and_a_unit_error_keep_the_history(probe_file):
    """The rule is about the command, not the camera: the frames go on into the history."""
    filt = SafetyFilter(probe_file)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, u_nom in enumerate([(0.1, 0.0), (1e12, -1e12), (4.0, 0.0), (0.1, 0.0)]):
            filt.step(_frame(10 * k), 0.3, u_nom, stamp_s=0.1 * k)
    assert filt.last_fail_safe is None
    np.testing.assert_array_equal(filt.history(), np.stack([_frame(0), _frame(10), _frame(30)]))


def test_the_range_comes_from_the_file(write_probe):
    narrow = replace(SPEC, u_nom_a_min=-0.5, u_nom_a_max=0.5, u_nom_omega_min=-0.2, u_nom_omega_max=0.3)
    filt = SafetyFilter(write_probe("narrow.onnx", spec=narrow))
    np.testing.assert_allclose(_step(filt, (0.7, -0.4)), _model((0.5, -0.2)), atol=1e-6)
    assert InputWarning in filt.caught
    np.testing.assert_allclose(_step(filt, (0.4, 0.25)), _model((0.4, 0.25)), atol=1e-6)
    assert filt.caught == []
    # the factor is in widths of the file's range (1.0 in a): 0.5 + 10.5 is beyond it, 0.5 + 9.5 is not
    np.testing.assert_array_equal(_step(filt, (11.0, 0.0)), SAFE)
    assert filt.last_fail_safe is not None
    assert _step(filt, (10.0, 0.0))[0] == pytest.approx(_model((0.5, 0.0))[0], abs=1e-6)


def test_an_older_file_without_the_range_uses_the_action_box(write_probe):
    """A file written before the u_nom range was stored: the range is the action box (what its training data covered)."""
    props = {k: v for k, v in SPEC.to_metadata().items() if k not in U_NOM_RANGE_KEYS}
    spec = FilterSpec.from_metadata(props)
    assert spec.u_nom_a_min is None
    lo, hi = spec.u_nom_range
    np.testing.assert_array_equal(lo, [SPEC.a_min, -SPEC.omega_max])
    np.testing.assert_array_equal(hi, [SPEC.a_max, SPEC.omega_max])
    assert spec.to_metadata() == props
    filt = SafetyFilter(write_probe("old.onnx", metadata=props))
    np.testing.assert_allclose(_step(filt, (5.0, 0.0)), _model((SPEC.a_max, 0.0)), atol=1e-6)
    np.testing.assert_array_equal(_step(filt, (1e12, -1e12)), SAFE)


def test_range_metadata_is_all_or_nothing_and_ordered():
    props = SPEC.to_metadata()
    assert FilterSpec.from_metadata(props) == SPEC
    with pytest.raises(ValueError, match="all of"):
        FilterSpec.from_metadata({k: v for k, v in props.items() if k != "u_nom_a_max"})
    with pytest.raises(ValueError, match="u_nom_a_min < u_nom_a_max"):
        FilterSpec.from_metadata({**props, "u_nom_a_min": "2.0"})
    with pytest.raises(ValueError, match="u_nom_omega_max"):
        FilterSpec.from_metadata({**props, "u_nom_omega_max": "inf"})
