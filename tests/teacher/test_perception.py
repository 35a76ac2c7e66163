"""The privileged observation model, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_drake.perception import estimate_human, ray_discs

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
    "visible, p_hat, v_hat, tau",
    [
        # Seen at t: v^ = (p(t) - p(t-D)) / D, p^ = p(t).
        ([True, True, True], [6.0, 1.0], [6.0, 2.0], 0.0),
        # Last seen at t-D: v^ = (p(t-D) - p(t-2D)) / D = (4, 0), extrapolated D ahead: p^ = (3, 0) + 0.5 (4, 0).
        ([True, True, False], [5.0, 0.0], [4.0, 0.0], 0.5),
        ([False, True, False], [5.0, 0.0], [4.0, 0.0], 0.5),
        # Last seen at t-2D: v^ = (p(t-2D) - p(t-3D)) / D = (2, 0), p^ = (1, 0) + 1.0 (2, 0).
        ([True, False, False], [3.0, 0.0], [2.0, 0.0], 1.0),
    ],
)
def test_human_estimate_by_hand(visible, p_hat, v_hat, tau):
    est = estimate_human(TRACK, np.array(visible), D)
    assert est.seen
    np.testing.assert_allclose(est.p_WH, p_hat, atol=1e-12)
    np.testing.assert_allclose(est.v_WH, v_hat, atol=1e-12)
    assert est.tau_s == pytest.approx(tau)


def test_unseen_human_gives_no_row_and_batches():
    est = estimate_human(np.stack([TRACK, TRACK]), np.array([[False] * 3, [False, False, True]]), np.array([D, 1.0]))
    assert est.seen.tolist() == [False, True]
    assert np.array_equal(est.p_WH[0], [0.0, 0.0])
    np.testing.assert_allclose(est.v_WH[1], [3.0, 1.0])


def test_bad_input_named():
    with pytest.raises(ValueError, match="human_track"):
        estimate_human(np.zeros((3, 2)), np.ones(3, bool), D)
    with pytest.raises(ValueError, match="human_visible must be bool"):
        estimate_human(TRACK, np.ones(3), D)
    with pytest.raises(ValueError, match="stride_s"):
        estimate_human(TRACK, np.ones(3, bool), 0.0)
    with pytest.raises(ValueError, match="ray_ranges"):
        ray_discs(np.zeros(4), np.zeros(2), np.array([1.0, np.nan]), 0.1)
    with pytest.raises(ValueError, match="share their last dimension"):
        ray_discs(np.zeros(4), np.zeros(2), np.zeros(3), 0.1)
