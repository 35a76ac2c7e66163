"""student_edge.runtime on real cameras: the crop to the model's view, time-based history, stale frames, speeds out of range."""

from __future__ import annotations

import logging
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from runtime_probe import SPEC, probe_expected

from student_edge.runtime import FailSafeWarning, InputWarning, SafetyFilter, camera_crop

H, Wd, D, T = SPEC.image_height, SPEC.image_width, SPEC.history_stride, SPEC.control_period_s
SAFE = np.array([SPEC.a_min, 0.0])


def frame(value: int, h: int = H, w: int = Wd) -> np.ndarray:
    f = np.full((h, w, 3), value, np.uint8)
    f[0, 0] = (value * 7) % 256
    return f


def camera_frame(small: np.ndarray, scale: int, cols: int, rows: int, seed: int = 0) -> np.ndarray:
    """A cols x rows camera frame of random junk whose centre holds ``small`` blown up ``scale`` x (so INTER_AREA gives ``small`` back exactly)."""
    big = np.repeat(np.repeat(small, scale, axis=0), scale, axis=1)
    out = np.random.default_rng(seed).integers(0, 256, (rows, cols, 3), dtype=np.uint8)
    y0, x0 = (rows - big.shape[0]) // 2, (cols - big.shape[1]) // 2
    out[y0 : y0 + big.shape[0], x0 : x0 + big.shape[1]] = big
    return out


# ------------------------------------------------------------------------------------------ camera geometry


@pytest.mark.parametrize(
    "cols, rows, expected",
    [(640, 480, (0, 80, 640, 320)), (1280, 720, (0, 40, 1280, 640)), (160, 80, (0, 0, 160, 80)), (16, 8, (0, 0, 16, 8)), (100, 51, (0, 0, 100, 50))],
)
def test_default_crop_cuts_rows_to_the_model_aspect(cols, rows, expected):
    """Assuming the camera's field of view is the model's: full width, the centre rows at the model's 2:1 aspect."""
    crop = camera_crop(cols, rows, SPEC)
    assert (crop.x0, crop.y0, crop.width, crop.height) == expected
    assert crop.hfov_assumed and crop.camera_hfov_deg == SPEC.fov_deg


def test_wider_camera_is_cropped_by_pinhole_geometry():
    """Crop width = W tan(fov_model / 2) / tan(fov_camera / 2): at 2 tan(55 deg) = tan(fov_camera / 2) exactly half the width."""
    hfov = math.degrees(2 * math.atan(2 * math.tan(math.radians(SPEC.fov_deg / 2))))
    crop = camera_crop(1280, 720, SPEC, hfov)
    assert (crop.x0, crop.y0, crop.width, crop.height) == (320, 200, 640, 320)
    zed = camera_crop(1280, 720, SPEC, 120.0)  # ZED 2 at 16:9
    assert zed.width == round(1280 * math.tan(math.radians(55)) / math.tan(math.radians(60)))
    assert zed.height == round(zed.width / 2) and zed.x0 == (1280 - zed.width) // 2


@settings(max_examples=60, deadline=None)
@given(st.floats(SPEC.fov_deg, 170.0), st.integers(200, 2000), st.floats(0.5, 0.9), st.floats(-0.99, 0.99))
def test_crop_maps_every_bearing_to_the_model_pixel(hfov, cols, aspect, s):
    """Property (pinhole oracle): a point at bearing theta inside the model's field of view lands at the same
    normalised column in the crop as in the model's own camera (within the crop's rounding to whole pixels)."""
    rows = int(cols * aspect)
    crop = camera_crop(cols, rows, SPEC, hfov)
    theta = math.atan(s * math.tan(math.radians(SPEC.fov_deg / 2)))
    f_cam = (cols / 2) / math.tan(math.radians(hfov / 2))
    x_cam = cols / 2 + f_cam * math.tan(theta)
    x_model = 0.5 + 0.5 * math.tan(theta) / math.tan(math.radians(SPEC.fov_deg / 2))
    assert abs((x_cam - crop.x0) / crop.width - x_model) <= 1.5 / crop.width
    assert abs(crop.width / crop.height - Wd / H) <= 2.5 / crop.height


def test_narrower_camera_is_refused_at_start_up(probe_file):
    with pytest.raises(ValueError, match=r"narrower than the model's \(110 deg\)"):
        SafetyFilter(probe_file, camera_hfov_deg=90.0)
    with pytest.raises(ValueError, match="narrower"):
        camera_crop(640, 480, SPEC, 100.0)
    with pytest.raises(ValueError, match=r"\(0, 180\)"):
        SafetyFilter(probe_file, camera_hfov_deg=200.0)
    SafetyFilter(probe_file, camera_hfov_deg=SPEC.fov_deg - 0.5)  # within the 2 % tolerance: used whole


def test_too_flat_camera_brakes_with_the_reason(probe_file):
    """A 4:1 camera at the model's field of view cannot show the model's 2:1 view: every step brakes, saying why."""
    filt = SafetyFilter(probe_file)
    for k in range(3):
        with pytest.warns(FailSafeWarning, match="too flat"):
            np.testing.assert_array_equal(filt.step(frame(50, 16, 64), 0.3, (0.1, 0.0), stamp_s=k * T), SAFE)


@pytest.mark.parametrize("cols, rows", [(64, 48), (64, 36), (96, 72)])
def test_4_3_and_16_9_frames_give_the_model_view(probe_file, cols, rows):
    """A 4:3 or 16:9 camera frame whose centre rows are the model's view: the history is exactly that view, and the
    command the closed form on it; the rows outside (random junk) play no part."""
    rng = np.random.default_rng(1)
    small = [rng.integers(0, 256, (H, Wd, 3), dtype=np.uint8) for _ in range(6)]
    filt = SafetyFilter(probe_file)
    scale = cols // Wd
    for k, s in enumerate(small):
        u = filt.step(camera_frame(s, scale, cols, rows, seed=k), 0.4, (0.2, -0.1), stamp_s=k * T)
        hist = np.stack([small[max(0, k - 2 * D)], small[max(0, k - D)], s])
        np.testing.assert_array_equal(filt.history(), hist)
        np.testing.assert_allclose(u, probe_expected(hist, 0.4, (0.2, -0.1)), atol=1e-5)
        assert filt.last_fail_safe is None
    assert (filt.crop.width, filt.crop.height) == (cols, cols // 2)


def test_wider_camera_frames_give_the_model_view(probe_file):
    """A camera twice as wide in tan(hfov / 2): the model's view is the centre half of the columns."""
    hfov = math.degrees(2 * math.atan(2 * math.tan(math.radians(SPEC.fov_deg / 2))))
    rng = np.random.default_rng(2)
    small = rng.integers(0, 256, (H, Wd, 3), dtype=np.uint8)
    cam = camera_frame(small, 4, 8 * Wd, 8 * H)  # 128x64: the centre 64x32 is the model's view
    filt = SafetyFilter(probe_file, camera_hfov_deg=hfov)
    u = filt.step(cam, 0.4, (0.2, -0.1), stamp_s=0.0)
    np.testing.assert_array_equal(filt.history()[-1], small)
    np.testing.assert_allclose(u, probe_expected(np.stack([small] * 3), 0.4, (0.2, -0.1)), atol=1e-5)
    # assuming the model's field of view instead would show the whole width: another view
    plain = SafetyFilter(probe_file)
    plain.step(cam, 0.4, (0.2, -0.1), stamp_s=0.0)
    assert not np.array_equal(plain.history()[-1], small)


def test_the_crop_is_logged_once_per_camera_size(probe_file, caplog):
    filt = SafetyFilter(probe_file)
    with caplog.at_level(logging.INFO, logger="student_edge.runtime"):
        for k in range(4):
            filt.step(frame(10 + k, 48, 64), 0.3, (0.1, 0.0), stamp_s=k * T)
    lines = [r.getMessage() for r in caplog.records if r.name == "student_edge.runtime"]
    assert len(lines) == 1 and "64x48" in lines[0] and "centre crop 64x32 at column 0, row 8" in lines[0] and "assumed" in lines[0]


# ------------------------------------------------------------------------------------------ time, not calls


def nearest_history(stamps: list[float], frames: list[np.ndarray], k: int) -> np.ndarray:
    """Oracle: for the frame k, the frames nearest to t-2D and t-D by stamp among all frames so far (frame 0 before the window)."""
    t = stamps[k]
    out = []
    for j in (2, 1, 0):
        target = t - j * D * T
        if target < stamps[0]:
            out.append(frames[0])
        else:
            out.append(frames[int(np.argmin([abs(s - target) for s in stamps[: k + 1]]))])
    return np.stack(out)


def test_history_is_picked_by_stamp_under_jitter(probe_file):
    """Stamps jittered by up to 0.02 s around k T: the history is the frames nearest t-D and t-2D by stamp."""
    rng = np.random.default_rng(3)
    stamps = list(np.arange(14) * T + rng.uniform(-0.02, 0.02, 14))
    frames = [frame(10 + 15 * k) for k in range(14)]
    filt = SafetyFilter(probe_file)
    for k in range(14):
        u = filt.step(frames[k], 0.3, (0.1, 0.0), stamp_s=stamps[k])
        assert filt.last_fail_safe is None
        hist = nearest_history(stamps, frames, k)
        np.testing.assert_array_equal(filt.history(), hist)
        np.testing.assert_allclose(u, probe_expected(hist, 0.3, (0.1, 0.0)), atol=1e-5)


def test_a_faster_camera_is_sampled_by_time(probe_file):
    """A 30 Hz stream into a 10 Hz filter (step called per frame): frames closer than T - tolerance are skipped, and the
    history still holds frames D T and 2D T back, not D and 2D calls back."""
    filt = SafetyFilter(probe_file)
    stamps = [k / 30 for k in range(30)]
    frames = [frame(5 + 8 * k) for k in range(30)]
    for k in range(30):
        filt.step(frames[k], 0.3, (0.1, 0.0), stamp_s=stamps[k])
        assert filt.last_fail_safe is None
    kept = [0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28]  # spacing 1/15 s >= T - tolerance = 0.05 s
    t = stamps[kept[-1]]
    expected = [frames[min(kept, key=lambda i: abs(stamps[i] - (t - j * D * T)))] for j in (2, 1, 0)]
    np.testing.assert_array_equal(filt.history(), np.stack(expected))
    assert abs(stamps[28] - stamps[16]) == pytest.approx(0.4)  # t-2D is 0.4 s back, not 6 calls


def test_a_burst_of_close_frames_is_skipped_not_stacked(probe_file):
    """After a stall the driver hands over buffered frames in a burst: those closer than T - tolerance to the newest kept
    frame are skipped (the model runs on the history it has), so the t-2D window keeps its length."""
    filt = SafetyFilter(probe_file)
    frames = {round(k * T, 3): frame(10 + 20 * k) for k in range(6)}
    for t, f in frames.items():
        filt.step(f, 0.3, (0.1, 0.0), stamp_s=t)
    before = filt.history()
    for j, t in enumerate((0.51, 0.52, 0.53, 0.54)):
        u = filt.step(frame(200 + j), 0.3, (0.1, 0.0), stamp_s=t)
        assert filt.last_fail_safe is None
        np.testing.assert_array_equal(filt.history(), before)  # newest is still the frame at 0.5
        np.testing.assert_allclose(u, probe_expected(before, 0.3, (0.1, 0.0)), atol=1e-5)
    filt.step(frame(250), 0.3, (0.1, 0.0), stamp_s=0.6)
    np.testing.assert_array_equal(filt.history(), np.stack([frames[0.2], frames[0.4], frame(250)]))


def test_no_frame_near_t_minus_d_brakes(probe_file):
    """Stamps 0, 0.1, 0.25, 0.375 (every gap allowed): at t = 0.375, t-D = 0.175 is 0.075 s from the nearest frame,
    more than stamp_tolerance_s (0.05 s), so the history cannot be built: fail-safe, naming it."""
    filt = SafetyFilter(probe_file)
    for k, t in enumerate((0.0, 0.1, 0.25)):
        filt.step(frame(10 + 30 * k), 0.3, (0.1, 0.0), stamp_s=t)
        assert filt.last_fail_safe is None
    with pytest.warns(FailSafeWarning, match="no frame within 0.05 s of t-1D"):
        np.testing.assert_array_equal(filt.step(frame(120), 0.3, (0.1, 0.0), stamp_s=0.375), SAFE)
    # within the tolerance it decides: t = 0.45 -> t-D = 0.25 (a frame), t-2D = 0.05 -> 0.0 or 0.1, both 0.05 off
    u = filt.step(frame(150), 0.3, (0.1, 0.0), stamp_s=0.45)
    assert filt.last_fail_safe is None and np.isfinite(u).all()


# ------------------------------------------------------------------------------------------ stale frames


def test_a_repeated_stamp_is_allowed_once_then_stale(probe_file):
    """max_stale_s = 1.5 T: one step repeating the stamp is skipped (the model runs on its history); two in a row are a
    frozen camera: fail-safe, and the history restarts from the next fresh frame."""
    filt = SafetyFilter(probe_file)
    run_frames = [frame(10 + 20 * k) for k in range(4)]
    for k, f in enumerate(run_frames):
        filt.step(f, 0.3, (0.1, 0.0), stamp_s=k * T)
    before = filt.history()
    u = filt.step(frame(99), 0.3, (0.1, 0.0), stamp_s=3 * T)
    assert filt.last_fail_safe is None
    np.testing.assert_allclose(u, probe_expected(before, 0.3, (0.1, 0.0)), atol=1e-5)
    with pytest.warns(FailSafeWarning, match="stale camera: 2 steps .*same stamp"):
        np.testing.assert_array_equal(filt.step(frame(99), 0.3, (0.1, 0.0), stamp_s=3 * T), SAFE)
    with pytest.warns(FailSafeWarning, match="stale"):
        filt.step(frame(99), 0.3, (0.1, 0.0), stamp_s=3 * T)  # still frozen: still braking
    u = filt.step(frame(140), 0.3, (0.1, 0.0), stamp_s=3.1 * T)
    assert filt.last_fail_safe is None
    np.testing.assert_array_equal(filt.history(), np.stack([frame(140)] * 3))


def test_repeated_pixels_while_moving_are_stale(probe_file):
    """A driver that re-sends its last buffer with fresh stamps: identical pixels while the robot moves are stale."""
    filt = SafetyFilter(probe_file)
    filt.step(frame(10), 0.4, (0.1, 0.0), stamp_s=0.0)
    filt.step(frame(20), 0.4, (0.1, 0.0), stamp_s=0.1)
    filt.step(frame(20), 0.4, (0.1, 0.0), stamp_s=0.2)
    assert filt.last_fail_safe is None
    with pytest.warns(FailSafeWarning, match="same pixels"):
        np.testing.assert_array_equal(filt.step(frame(20), 0.4, (0.1, 0.0), stamp_s=0.3), SAFE)


def test_repeated_pixels_at_rest_are_a_static_scene(probe_file):
    """At rest a static scene gives identical frames: no fail-safe (else a stopped robot could never start again)."""
    filt = SafetyFilter(probe_file)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FailSafeWarning)
        for k in range(12):
            u = filt.step(frame(60), 0.0, (0.5, 0.0), stamp_s=k * T)
    np.testing.assert_allclose(u, probe_expected(np.stack([frame(60)] * 3), 0.0, (0.5, 0.0)), atol=1e-5)


# ------------------------------------------------------------------------------------------ speed range


@pytest.mark.parametrize("speed, used", [(-0.05, 0.0), (-1e-4, 0.0), (1.08, 1.0), (1.0, 1.0), (0.0, 0.0)])
def test_speed_just_outside_the_range_is_clamped_with_a_warning(probe_file, speed, used):
    filt = SafetyFilter(probe_file)
    outside = not 0.0 <= speed <= SPEC.v_max
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        u = filt.step(frame(80), speed, (0.1, 0.2), stamp_s=0.0)
    assert [w.category for w in caught] == ([InputWarning] if outside else [])
    assert filt.last_fail_safe is None
    assert (filt.last_warning is not None and "clamped" in filt.last_warning) == outside
    np.testing.assert_allclose(u, probe_expected(np.stack([frame(80)] * 3), used, (0.1, 0.2)), atol=1e-5)


@pytest.mark.parametrize("speed", [-0.2, -1.0, 1.2, 3.6, 1e9])
def test_speed_far_outside_the_range_brakes(probe_file, speed):
    """More than 10 % of v_max outside [0, v_max] (km/h for m/s, reversing): a state the model never saw."""
    filt = SafetyFilter(probe_file)
    with pytest.warns(FailSafeWarning, match="outside"):
        np.testing.assert_array_equal(filt.step(frame(80), speed, (0.1, 0.2), stamp_s=0.0), SAFE)


def test_downscale_is_the_area_average():
    """The halving pyramid equals one INTER_AREA step up to uint8 rounding on power-of-two factors, and stays close
    (a few grey levels: an odd row dropped while halving shifts the view by under half a model pixel) on a 720p crop
    at a non-integer factor, on a smooth image."""
    import cv2

    from student_edge.runtime import downscale

    rng = np.random.default_rng(4)
    noise = rng.integers(0, 256, (640, 1280, 3), dtype=np.uint8)
    np.testing.assert_allclose(downscale(noise, 80, 40), cv2.resize(noise, (80, 40), interpolation=cv2.INTER_AREA), atol=1)
    y, x = np.mgrid[0:426, 0:852]
    smooth = np.stack([128 + 100 * np.sin(x / 37.0), 128 + 100 * np.cos(y / 23.0), (x + y) % 256 * 0 + 90], axis=-1).astype(np.uint8)
    diff = np.abs(downscale(smooth, 80, 40).astype(int) - cv2.resize(smooth, (80, 40), interpolation=cv2.INTER_AREA))
    assert diff.mean() < 1.5 and diff.max() <= 8
    assert downscale(smooth, 80, 40).shape == (40, 80, 3)
