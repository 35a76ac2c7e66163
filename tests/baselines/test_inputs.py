"""The baselines' shared input check names the first unusable field, in a fixed order."""

import numpy as np

from teacher_drake.baselines.inputs import invalid_field

GOOD = (np.zeros(2), np.zeros(4), np.ones(2), 0.25)


def test_usable_inputs_pass():
    assert invalid_field(*GOOD) == ""


def test_each_bad_field_is_named_first_bad_wins():
    u, x, p, r = GOOD
    assert invalid_field(np.array([np.nan, 0.0]), x, p, r) == "u_nom"
    assert invalid_field(u, np.array([0.0, np.inf, 0.0, 0.0]), p, r) == "x"
    assert invalid_field(u, x, np.array([np.nan, 0.0]), r) == "human_track"
    for radius in (np.nan, np.inf, 0.0, -0.1):
        assert invalid_field(u, x, p, radius) == "human_radius"
    assert invalid_field(np.array([np.nan, 0.0]), np.full(4, np.nan), p, np.nan) == "u_nom"
