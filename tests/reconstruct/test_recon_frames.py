"""Frame extraction: blur rejection, even spread, timestamps, skip on rerun, clear errors."""

import json

import cv2
import numpy as np
import pytest

from reconstruct.config import FramesConfig
from reconstruct.errors import ReconstructionError
from reconstruct.frames import frame_index, frame_name, main, select_frames, sharpness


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
    main(conf, tmp_path / "missing.mp4", tmp_path / "frames")  # complete output: the video is not even opened
    assert index_file.stat().st_mtime_ns == stamp


def test_clear_errors_for_unreadable_and_short_videos(tmp_path):
    with pytest.raises(ReconstructionError, match="cannot open"):
        main(FramesConfig(), tmp_path / "nope.mp4", tmp_path / "a")
    short = write_video(tmp_path / "short.mp4", 4)
    with pytest.raises(ReconstructionError, match="only 4 decodable frames"):
        main(FramesConfig(), short, tmp_path / "b")
