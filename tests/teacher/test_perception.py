"""The privileged observation model, by hand."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teacher_drake.cbf.perception import estimate_human, ray_discs

TRACK = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [6.0, 1.0]])  # t-3D, t-2D, t-D, t
D = 0.5


def test_ray_disc_surface_at_hit():
    # Robot at (1, 2) facing +y; the ray straight ahead hits at 1 m, the one to the left finds nothing.
    discs = ray_discs([1.0, 2.0, np.pi / 2, 0.3], [0.0, np.pi / 2], [1.0, np.inf], 0.1)
    np.testing.assert_allclose(discs.p_WO[0], [1.0, 3.1], atol=1e-15)
    assert discs.valid.tolist() == [True, False]
    assert np.array_equal(discs.p_WO[1], [0.0, 0.0])
    # The disc's surface touches the hit point: distance centre-to-robot minus radius is the range.
    assert np.linalg.norm(discs.p_WO[0] - [1.0, 2.0]) - 0.1 == pytest.approx(1.0)


def test_ray_discs_batched():
    x = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, np.pi, 0.0]])
    discs = ray_discs(x, np.array([[0.1, -0.1], [0.1, -0.1]]), np.array([[2.0, np.inf], [np.inf, 1.0]]), 0.05)
    assert discs.p_WO.shape == (2, 2, 2)
    assert discs.valid.tolist() == [[True, False], [False, True]]
    np.testing.assert_allclose(discs.p_WO[1, 1], 1.05 * np.array([np.cos(np.pi - 0.1), np.sin(np.pi - 0.1)]))


@pytest.mark.parametrize(
    "visible, p_hat, v_hat, tau, known",
    [
        # Seen at t and t-D: v^ = (p(t) - p(t-D)) / D, p^ = p(t).
        ([True, True, True], [6.0, 1.0], [6.0, 2.0], 0.0, True),
        # Last seen at t-D: v^ = (p(t-D) - p(t-2D)) / D = (4, 0), extrapolated D ahead: p^ = (3, 0) + 0.5 (4, 0).
        ([True, True, False], [5.0, 0.0], [4.0, 0.0], 0.5, True),
        # Seen at t-2D and t: the gap is 2D, v^ = ((6, 1) - (1, 0)) / 1.0.
        ([True, False, True], [6.0, 1.0], [5.0, 1.0], 0.0, True),
        # Seen once: fallback v^ = 0 at the sighting (t-3D, outside the history, is never used).
        ([False, True, False], [3.0, 0.0], [0.0, 0.0], 0.5, False),
        ([True, False, False], [1.0, 0.0], [0.0, 0.0], 1.0, False),
        ([False, False, True], [6.0, 1.0], [0.0, 0.0], 0.0, False),
    ],
)
def test_human_estimate_by_hand(visible, p_hat, v_hat, tau, known):
    est = estimate_human(TRACK, np.array(visible), D)
    assert est.seen and est.velocity_known == known
    np.testing.assert_allclose(est.p_WH, p_hat, atol=1e-12)
    np.testing.assert_allclose(est.v_WH, v_hat, atol=1e-12)
    assert est.tau_s == pytest.approx(tau)


def test_unseen_human_gives_no_row_and_batches():
    est = estimate_human(np.stack([TRACK, TRACK]), np.array([[False] * 3, [False, True, True]]), np.array([D, 1.0]))
    assert est.seen.tolist() == [False, True] and est.velocity_known.tolist() == [False, True]
    assert np.array_equal(est.p_WH[0], [0.0, 0.0])
    np.testing.assert_allclose(est.v_WH[1], [3.0, 1.0])


@pytest.mark.parametrize(
    "ages, v_hat, known",
    [
        # Step 0 after reset: all three frames are step 0, one time stamp only -> fallback.
        ([0.0, 0.0, 0.0], [0.0, 0.0], False),
        # Step 1 with D = 3 periods of 0.1 s: frames (0, 0, 1), the gap is 0.1 s, not D.
        ([0.1, 0.1, 0.0], [30.0, 10.0], True),
        # Step 4: frames (0, 1, 4): gap 0.3 s between the two latest.
        ([0.4, 0.3, 0.0], [10.0, 10.0 / 3.0], True),
    ],
)
def test_velocity_divides_by_the_actual_gap(ages, v_hat, known):
    est = estimate_human(TRACK, np.ones(3, bool), 0.3, np.array(ages))
    assert est.velocity_known == known
    np.testing.assert_allclose(est.v_WH, v_hat, rtol=1e-12)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(-5, 5), min_size=8, max_size=8),
    st.lists(st.booleans(), min_size=3, max_size=3),
    st.floats(-50, 50),
    st.integers(0, 6),
)
def test_estimate_never_reads_outside_the_history(coords, visible, far, k):
    # Property: the entry at t-3D never changes the estimate, at any step k after reset (D = 3 periods).
    track = np.array(coords).reshape(4, 2)
    ages = np.array([min(k, 6), min(k, 3), 0]) * 0.1
    a = estimate_human(track, np.array(visible), 0.3, ages)
    track[0] = far
    b = estimate_human(track, np.array(visible), 0.3, ages)
    assert np.array_equal(a.p_WH, b.p_WH) and np.array_equal(a.v_WH, b.v_WH)
    assert np.all(np.isfinite(a.v_WH))


def test_bad_input_named():
    with pytest.raises(ValueError, match="human_track"):
        estimate_human(np.zeros((3, 2)), np.ones(3, bool), D)
    with pytest.raises(ValueError, match="human_visible must be bool"):
        estimate_human(TRACK, np.ones(3), D)
    with pytest.raises(ValueError, match="stride_s"):
        estimate_human(TRACK, np.ones(3, bool), 0.0)
    with pytest.raises(ValueError, match="history_age_s"):
        estimate_human(TRACK, np.ones(3, bool), D, np.array([0.0, 0.3, 0.6]))
    with pytest.raises(ValueError, match="ray_ranges"):
        ray_discs(np.zeros(4), np.zeros(2), np.array([1.0, np.nan]), 0.1)
    with pytest.raises(ValueError, match="share their last dimension"):
        ray_discs(np.zeros(4), np.zeros(2), np.zeros(3), 0.1)
