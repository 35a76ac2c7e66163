"""The shipped checker's pass/fail tolerances, pinned here so that loosening one is a failing test, not a silent
change of both the CLI's verdict and the tests that use it."""

import numpy as np

from teacher_drake.cbf import verification

# What each check is specified to hold to: the measured error of the code times a safety factor.
SPEC = {
    "FD_TOL": 1e-6,  # measured 5e-9 (2000 regular states)
    "FD_TOL_SINGULAR": 1e-4,  # measured 2e-8
    "CONTINUITY_TOL": 2e-4,  # measured 5e-5 (human Lf h inside R_s, 20000 states)
    "CONTINUITY_TOL_MARGIN_GRADIENT": 1e-3,  # measured 6e-4 (dh~/dx on top of the human)
    "QP_TOL": 1e-7,  # measured 7e-11 against Clarabel
    "INVARIANCE_TOL": 1e-3,  # measured 0 (min h stays >= 0)
}


def test_tolerances_are_no_looser_than_specified():
    for name, bound in SPEC.items():
        assert getattr(verification, name) <= bound, f"verification.{name} = {getattr(verification, name)} is looser than {bound}"
    # The perturbations and steps are part of what a tolerance means.
    assert verification.CONTINUITY_STEP == 1e-10
    assert (verification.FD_STEP, verification.FD_STEP_SINGULAR) == (1e-4, 1e-5)


def test_every_check_carries_its_specified_tolerance():
    report = verification.verify(seed=1, samples=40)
    by_name = {c.name: c.tolerance for c in report.checks}
    assert by_name["dpcbf: dh/dx vs FD"] == SPEC["FD_TOL"]
    assert by_name["dpcbf: dh/dx vs FD (singular)"] == SPEC["FD_TOL_SINGULAR"]
    assert by_name["human h~: singular states finite and continuous"] == SPEC["CONTINUITY_TOL"]
    assert by_name["human h~: dh/dx finite and continuous at singular states"] == SPEC["CONTINUITY_TOL_MARGIN_GRADIENT"]
    assert by_name["qp: |u - u_Clarabel|"] == SPEC["QP_TOL"]
    assert by_name["closed loop: -min h while feasible"] == SPEC["INVARIANCE_TOL"]
    assert report.passed


def test_a_jump_is_a_failed_check():
    """Check.passed compares to the check's own tolerance; NaN and inf fail."""
    assert verification.Check("x", 1, 1e-4, 2e-4).passed
    assert not verification.Check("x", 1, 3e-4, 2e-4).passed
    assert not verification.Check("x", 1, np.nan, 1.0).passed and not verification.Check("x", 1, np.inf, 1.0).passed
