"""Stage 1: frames from a video.

Reads every frame with OpenCV, scores sharpness by the variance of the
Laplacian, drops blurred frames (well below the local median sharpness), keeps an even spread over time, downscales to
``max_size_px`` and writes ``frames/NNNNNN.png`` (NNNNNN = index of the decoded
video frame, counting from 0) plus ``frames.json`` with indices, timestamps (s) and ``image_scale`` (saved px / video px).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np

from reconstruct.config import FramesConfig
from reconstruct.errors import ReconstructionError

_log = logging.getLogger(__name__)
FRAMES_JSON = "frames.json"
IMAGES_DIR = "images"


def frame_name(frame_index: int) -> str:
    """File name of decoded video frame ``frame_index`` (0-based)."""
    return f"{frame_index:06d}.png"


def frame_index(name: str) -> int:
    """Decoded video frame index from a file name written by this stage."""
    return int(Path(name).stem)


def sharpness(image_bgr: np.ndarray) -> float:
    """Variance of the Laplacian of the grey image (higher is sharper), px^-2 intensity units."""
    gray = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
    return float(cv2.Laplacian(gray, cv2.CV_64F).var())


def select_frames(scores: np.ndarray, num_frames: int, min_sharpness_ratio: float) -> list[int]:
    """Indices of an even spread of sharp frames.

    Frames whose sharpness is below ``min_sharpness_ratio`` times the median of
    their neighbourhood (five bins' worth of frames around them) are dropped
    (motion blur); the timeline is cut into ``num_frames`` equal bins and the
    sharpest remaining frame of each bin is kept, so the spread stays even where
    blur is bunched. The reference is local because sharpness also follows the
    content: a close-up of a plain wall scores low without any blur, and
    dropping it against the whole video's median would cut a gap into the
    sequence exactly where matching is hardest.
    """
    from scipy.ndimage import median_filter

    scores = np.asarray(scores, float)
    window = max(5, 5 * int(np.ceil(len(scores) / max(num_frames, 1))))
    reference = median_filter(scores, size=min(window, len(scores)) | 1, mode="nearest")
    sharp = np.flatnonzero(scores >= min_sharpness_ratio * reference)
    if len(sharp) <= num_frames:
        return sharp.tolist()
    edges = np.linspace(0, len(scores), num_frames + 1)
    chosen = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        in_bin = sharp[(sharp >= lo) & (sharp < hi)]
        if len(in_bin):
            chosen.append(int(in_bin[np.argmax(scores[in_bin])]))
    return chosen


def main(conf: FramesConfig, video: Path, out_dir: Path) -> Path:
    """Extract frames from ``video`` into ``out_dir``; returns ``out_dir/frames.json``.

    Skips when ``frames.json`` exists and all its images are there.
    Raises ReconstructionError when the video cannot be read or too few sharp frames remain.
    """
    out_dir = Path(out_dir)
    index_file = out_dir / FRAMES_JSON
    if index_file.is_file():
        listed = json.loads(index_file.read_text())["frames"]
        if all((out_dir / IMAGES_DIR / f["name"]).is_file() for f in listed):
            _log.info("frames: %d frames already in %s, skipping", len(listed), out_dir)
            return index_file
    if conf.num_frames < conf.min_frames:
        raise ReconstructionError(f"frames to keep ({conf.num_frames}) is below the {conf.min_frames} that structure from motion needs: keep at least {conf.min_frames} (--frames)")
    capture = cv2.VideoCapture(str(video))
    if not capture.isOpened():
        raise ReconstructionError(f"{video}: OpenCV cannot open this video. Check the path, or convert it to H.264 MP4 (ffmpeg -i IN -c:v libx264 OUT.mp4).")
    # Pass 1: sharpness and timestamps of every decoded frame (on a small copy, for speed).
    scores, stamps = [], []
    fps = capture.get(cv2.CAP_PROP_FPS) or 0.0
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        stamps.append(capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0)
        scale = min(1.0, conf.max_size_px / max(frame.shape[:2]))
        small = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else frame
        scores.append(sharpness(small))
    capture.release()
    if len(scores) < conf.min_frames:
        raise ReconstructionError(
            f"{video}: only {len(scores)} decodable frames (need {conf.min_frames}). Record a longer video (10-60 s, walking slowly)."
        )
    chosen = select_frames(np.array(scores), conf.num_frames, conf.min_sharpness_ratio)
    if len(chosen) < conf.min_frames:
        raise ReconstructionError(f"{video}: only {len(chosen)} sharp frames (need {conf.min_frames}). Move more slowly, add light, or lower frames.min_sharpness_ratio.")
    # Pass 2: decode again and write the chosen frames.
    wanted = set(chosen)
    images = out_dir / IMAGES_DIR
    images.mkdir(parents=True, exist_ok=True)
    capture = cv2.VideoCapture(str(video))
    records, index, image_scale = [], 0, 1.0
    while wanted:
        ok, frame = capture.read()
        if not ok:
            break
        if index in wanted:
            image_scale = min(1.0, conf.max_size_px / max(frame.shape[:2]))
            if image_scale < 1:
                frame = cv2.resize(frame, None, fx=image_scale, fy=image_scale, interpolation=cv2.INTER_AREA)
            cv2.imwrite(str(images / frame_name(index)), frame)
            records.append({"name": frame_name(index), "frame_index": index, "timestamp_s": stamps[index], "sharpness": scores[index]})
            wanted.discard(index)
        index += 1
    capture.release()
    index_file.write_text(json.dumps({"video": str(video), "fps": fps, "num_decoded": len(scores), "image_scale": image_scale, "frames": records}, indent=1))
    _log.info("frames: kept %d of %d decoded frames", len(records), len(scores))
    return index_file
