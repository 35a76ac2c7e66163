"""Frame extraction: blur rejection, even spread, timestamps, skip on rerun, clear errors."""

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from reconstruct.config import FramesConfig
from reconstruct.errors import ReconstructionError
from reconstruct.frames import frame_index, frame_name, main, motion_keyframes, select_frames, sharpness


def write_video(path, n, blurred=(), size=(320, 240), fps=10.0):
    rng = np.random.default_rng(0)
    base = (rng.random((size[1] * 2, size[0] * 2, 3)) * 255).astype(np.uint8)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    for k in range(n):
        frame = base[k : k + size[1], 2 * k : 2 * k + size[0]].copy()
        if k in blurred:
            frame = cv2.GaussianBlur(frame, (0, 0), 6)
        writer.write(frame)
    writer.release()
    return path


def test_select_frames_spreads_evenly_and_drops_blur():
    scores = np.ones(100)
    scores[::7] = 0.01  # every 7th frame blurred
    chosen = select_frames(scores, 10, min_sharpness_ratio=0.4)
    assert len(chosen) == 10
    assert all(k % 7 != 0 for k in chosen)
    assert np.diff(chosen).max() <= 14  # an even spread: one per bin of 10
    assert select_frames(np.ones(5), 10, 0.4) == [0, 1, 2, 3, 4]


def test_a_stretch_of_low_texture_is_not_blur():
    """Sharpness dips for 20 frames because of the content (a close-up of a plain wall): no gap is cut there, but a
    blurred frame inside the dip is still dropped."""
    scores = np.ones(200)
    scores[80:100] = 0.2
    scores[90] = 0.01
    chosen = select_frames(scores, 100, min_sharpness_ratio=0.4)
    assert len(chosen) == 100 and 90 not in chosen
    assert np.diff(chosen).max() <= 3


def test_sharpness_ranks_blurred_lower():
    img = (np.random.default_rng(1).random((120, 160, 3)) * 255).astype(np.uint8)
    assert sharpness(cv2.GaussianBlur(img, (0, 0), 3)) < 0.1 * sharpness(img)


def test_frame_names_round_trip():
    assert frame_index(frame_name(1234)) == 1234


def test_extracts_sharp_frames_with_timestamps_and_skips_rerun(tmp_path):
    video = write_video(tmp_path / "v.mp4", 40, blurred={5, 6, 20, 33})
    conf = FramesConfig(num_frames=12, max_size_px=160, min_frames=5)
    index_file = main(conf, video, tmp_path / "frames")
    info = json.loads(index_file.read_text())
    indices = [f["frame_index"] for f in info["frames"]]
    assert len(indices) == 12 and not {5, 6, 20, 33} & set(indices)
    stamps = [f["timestamp_s"] for f in info["frames"]]
    np.testing.assert_allclose(stamps, np.array(indices) / 10.0, atol=1e-3)
    assert info["num_decoded"] == 40 and info["image_scale"] == pytest.approx(0.5)
    img = cv2.imread(str(tmp_path / "frames" / "images" / info["frames"][0]["name"]))
    assert img.shape == (120, 160, 3)
    stamp = index_file.stat().st_mtime_ns
    main(conf, video, tmp_path / "frames")  # complete output from this video and config: not made again
    assert index_file.stat().st_mtime_ns == stamp


def test_clear_errors_for_unreadable_and_short_videos(tmp_path):
    with pytest.raises(ReconstructionError, match="cannot open"):
        main(FramesConfig(), tmp_path / "nope.mp4", tmp_path / "a")
    short = write_video(tmp_path / "short.mp4", 4)
    with pytest.raises(ReconstructionError, match="only 4 decodable frames"):
        main(FramesConfig(), short, tmp_path / "b")


def _panorama_view(panorama, f_px, yaw_rad, size=(320, 240)):
    """The view of a camera (focal ``f_px``, px; principal point at the centre) turned by ``yaw_rad`` about its y axis
    from the camera that took ``panorama`` (same focal, principal point at its centre): the homography K R K^-1."""
    w, h = size
    K = np.array([[f_px, 0, (w - 1) / 2], [0, f_px, (h - 1) / 2], [0, 0, 1]])
    K_pano = np.array([[f_px, 0, (panorama.shape[1] - 1) / 2], [0, f_px, (panorama.shape[0] - 1) / 2], [0, 0, 1]])
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    R_pano_cam = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    H_pano_cam = K_pano @ R_pano_cam @ np.linalg.inv(K)
    return cv2.warpPerspective(panorama, H_pano_cam, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def _textured(shape, seed=0):
    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.random((shape[0] // 8, shape[1] // 8)).astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    for _ in range(shape[0] * shape[1] // 400):
        x, y, r = int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0])), int(rng.integers(2, 8))
        cv2.circle(img, (x, y), r, float(rng.random()), -1)
    return np.clip(img * 255, 0, 255).astype(np.uint8)


def test_a_pure_rotation_keeps_frames_at_the_stated_angular_spacing():
    """A camera turning 0.5 deg per frame in front of a textured panorama: a frame is kept each time the tracked points
    have moved min_flow of the longest side, about atan(0.05 * 320 px / f) = 3.05 deg at f = 300 px."""
    f_px, step = 300.0, np.radians(0.5)
    panorama = _textured((400, 1400))
    frames = [_panorama_view(panorama, f_px, k * step - np.radians(25)) for k in range(100)]
    kept = motion_keyframes(iter(frames), np.ones(len(frames), bool), min_flow=0.05, min_tracked_share=0.0)
    spacing_deg = np.degrees(np.diff(kept) * step)
    expected = np.degrees(np.arctan(0.05 * 320 / f_px))
    assert kept[0] == 0 and 14 <= len(kept) <= 18
    assert np.all(np.abs(spacing_deg - expected) <= 0.5), spacing_deg


@pytest.mark.parametrize("marks", [None, 30])
def test_a_standstill_keeps_no_frame_beyond_the_first(marks):
    """The same view 150 times with sensor noise (grey-level sigma 4), a textured one and a plain wall with 30 marks
    (fewer corners than the tracker asks for): nothing moves, nothing is kept but the first; a blurred first frame
    is skipped for the next sharp one."""
    rng = np.random.default_rng(3)
    if marks is None:
        view = _textured((240, 320)).astype(float)
    else:
        view = np.full((240, 320), 128.0)
        for x, y in rng.integers([10, 10], [310, 230], (marks, 2)):
            cv2.rectangle(view, (int(x) - 3, int(y) - 3), (int(x) + 3, int(y) + 3), 40.0, -1)
    frames = [np.clip(view + rng.normal(0, 4, view.shape), 0, 255).astype(np.uint8) for _ in range(150)]
    sharp = np.ones(len(frames), bool)
    sharp[0] = False
    assert motion_keyframes(iter(frames), sharp, min_flow=0.05, min_tracked_share=0.6) == [1]


def test_motion_mode_records_its_thresholds_and_caps_the_count(tmp_path):
    """write_video's view slides 2.2 px a frame (1.1 px at 160 px): a frame each ~8 px of flow; capped at 4, an even
    subset of those candidates is kept, and frames.json says how they were chosen."""
    video = write_video(tmp_path / "v.mp4", 40)
    conf = FramesConfig(mode="motion", num_frames=30, max_size_px=160, min_frames=3, min_flow=0.05)
    info = json.loads(main(conf, video, tmp_path / "a").read_text())
    indices = [f["frame_index"] for f in info["frames"]]
    assert info["selection"]["candidates"] == len(indices) and 4 <= len(indices) <= 7
    assert np.all(np.abs(np.diff(indices) - 7) <= 1), indices
    capped = json.loads(main(replace(conf, num_frames=3), video, tmp_path / "b").read_text())
    assert capped["selection"] == {**info["selection"], "cap": 3, "kept": 3}
    capped_indices = [f["frame_index"] for f in capped["frames"]]
    assert len(capped_indices) == 3 and set(capped_indices) <= set(indices) and capped_indices[0] == indices[0] and capped_indices[-1] == indices[-1]
