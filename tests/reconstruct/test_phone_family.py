"""The phone-like family (reconstruct.synthetic.phone_case): a walk in real time at 30 fps with turns on the spot,
and what a phone adds to a rendered frame (blur along the motion, exposure steps). No rendering here."""

import cv2
import numpy as np
import pytest

from reconstruct.synthetic import PhoneSpec, exposure_gains, image_motion_px, phone_case, phone_frame, phone_poses


def _heading_rate_deg_s(X_WC, fps):
    heading = np.unwrap(np.arctan2(X_WC[:, 1, 2], X_WC[:, 0, 2]))
    return np.degrees(np.abs(np.diff(heading))) * fps


@pytest.mark.parametrize("seed", [2, 3])
def test_a_phone_walk_is_real_time_with_turns_on_the_spot(seed):
    """Out and back (seed 2) and turn on the spot (seed 3), 20 s at 30 fps: 600 frames, the body never faster than
    its walking speed (plus hand shake: no jump back to the start after a pass), turns as fast as turn_deg_s but
    never faster (plus sway and shake), and at least one turn on the spot (a second of turning with the body still);
    the same seed gives the same walk."""
    room, walk, phone = phone_case(seed, duration_s=20.0)
    X_WC, focal = phone_poses(walk, room, phone)
    assert X_WC.shape == (600, 4, 4) and focal.shape == (600,) and np.all(np.abs(focal - 1) < 0.05)
    rate = _heading_rate_deg_s(X_WC, phone.fps)
    assert 0.8 * phone.turn_deg_s < np.percentile(rate, 99) and rate.max() < phone.turn_deg_s + 15
    body = X_WC[:, :2, 3] - 0.3 * X_WC[:, :2, 2] / np.linalg.norm(X_WC[:, :2, 2], axis=1, keepdims=True)
    speed = np.linalg.norm(np.diff(body, axis=0), axis=1) * phone.fps
    assert speed.max() < phone.speed_mps + 0.15
    still_and_turning = (speed < 0.1) & (rate > 0.5 * phone.turn_deg_s)
    assert np.convolve(still_and_turning, np.ones(30), "valid").max() == 30
    np.testing.assert_array_equal(phone_poses(walk, room, phone)[0], X_WC)


def test_blur_follows_the_image_motion():
    """A sideways turn blurs vertical edges and leaves horizontal ones; no motion, no blur (gain 1, no noise)."""
    image = np.zeros((120, 160, 3), np.uint8)
    image[:, 80:] = 255  # a vertical edge
    image[60:, :, 1] = 128  # a horizontal edge in green
    rng = np.random.default_rng(0)
    X_a = np.eye(4)
    X_b = np.eye(4)
    X_b[:3, :3] = cv2.Rodrigues(np.array([0.0, np.radians(1.0), 0.0]))[0]
    motion = image_motion_px(X_a, X_b, focal_px=500.0)
    assert abs(motion[0]) == pytest.approx(500 * np.tan(np.radians(1.0)), rel=0.01) and abs(motion[1]) < 1e-9
    np.testing.assert_array_equal(phone_frame(image, np.zeros(2), 1.0, 0.0, rng), image)
    blurred = phone_frame(image, motion, 1.0, 0.0, rng).astype(int)
    assert np.abs(np.diff(blurred[10, :, 0])).max() < 60  # the vertical edge spread over ~9 px
    assert np.abs(np.diff(blurred[:, 20, 1])).max() == 128  # the horizontal one untouched


def test_exposure_steps_hunt_round_the_start():
    """Gain 1 at the start, constant between steps, a few steps a minute, and over ten minutes (some 120 steps) never
    far from 1: the levels are drawn about the target, they do not walk away from it."""
    phone = PhoneSpec(seed=4)
    gains = exposure_gains(phone, 18000)
    assert gains[0] == 1.0
    changing = np.abs(np.diff(np.log(gains))) > 1e-9
    starts = np.flatnonzero(changing & ~np.concatenate([[False], changing[:-1]]))
    assert 60 <= len(starts) <= 200 and np.all(np.abs(np.log(gains)) < 4 * phone.exposure_step)
