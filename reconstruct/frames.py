"""Stage 1: frames from a video.

Reads every frame with OpenCV, scores sharpness by the variance of the
Laplacian, drops blurred frames (well below the local median sharpness), and keeps either an even spread over time
(``FramesConfig.mode = 'stride'``) or the frames where the view has moved enough since the last kept one
(``'motion'``: features tracked by pyramidal Lucas-Kanade optical flow, :func:`motion_keyframes`), downscales to
``max_size_px`` and writes ``frames/NNNNNN.png`` (NNNNNN = index of the decoded
video frame, counting from 0) plus ``frames.json`` with indices, timestamps (s), ``image_scale`` (saved px / video px)
and how the frames were chosen (``selection``: the mode, its thresholds, the candidate and kept counts).
"""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

from reconstruct import provenance
from reconstruct.config import FramesConfig
from reconstruct.errors import ReconstructionError

_log = logging.getLogger(__name__)
STAGE_VERSION = 1
"""Bumped when the stage's output changes for the same video and config (an older output is recomputed, not reused)."""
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


def sharp_mask(scores: np.ndarray, num_frames: int, min_sharpness_ratio: float) -> np.ndarray:
    """(N,) bool: the frames not blurred, by their sharpness ``scores`` (N,).

    A frame whose sharpness is below ``min_sharpness_ratio`` times the median of its neighbourhood (five bins'
    worth of frames around it, a bin being ``N / num_frames`` frames) is blurred. The reference is local because
    sharpness also follows the content: a close-up of a plain wall scores low without any blur, and dropping it
    against the whole video's median would cut a gap into the sequence exactly where matching is hardest.
    """
    from scipy.ndimage import median_filter

    scores = np.asarray(scores, float)
    window = max(5, 5 * int(np.ceil(len(scores) / max(num_frames, 1))))
    reference = median_filter(scores, size=min(window, len(scores)) | 1, mode="nearest")
    return scores >= min_sharpness_ratio * reference


def select_frames(scores: np.ndarray, num_frames: int, min_sharpness_ratio: float) -> list[int]:
    """Indices of an even spread of sharp frames.

    Blurred frames (:func:`sharp_mask`) are dropped; the timeline is cut into ``num_frames`` equal bins and the
    sharpest remaining frame of each bin is kept, so the spread stays even where blur is bunched.
    """
    scores = np.asarray(scores, float)
    sharp = np.flatnonzero(sharp_mask(scores, num_frames, min_sharpness_ratio))
    if len(sharp) <= num_frames:
        return sharp.tolist()
    edges = np.linspace(0, len(scores), num_frames + 1)
    chosen = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        in_bin = sharp[(sharp >= lo) & (sharp < hi)]
        if len(in_bin):
            chosen.append(int(in_bin[np.argmax(scores[in_bin])]))
    return chosen


def _track_image(image_bgr: np.ndarray, track_size_px: int) -> np.ndarray:
    """Grey copy of a frame with its longest side at most ``track_size_px`` (px), for optical flow."""
    gray = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY) if image_bgr.ndim == 3 else image_bgr
    scale = min(1.0, track_size_px / max(gray.shape[:2]))
    return cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else gray


def motion_keyframes(grays: Iterable[np.ndarray], sharp: np.ndarray, min_flow: float, min_tracked_share: float,
                     max_corners: int = 200) -> list[int]:
    """Indices of the frames where the view has moved enough since the last kept frame.

    ``grays`` are the decoded frames in order (grey, uint8, all the same size; consumed one at a time, so a long
    video need not fit in memory), ``sharp`` (N,) bool says which may be kept (the blurred ones are tracked through
    but never kept). The first sharp frame is kept; features found on each kept frame (Shi-Tomasi corners) are
    tracked from frame to frame by pyramidal Lucas-Kanade flow (a track is dropped when tracking it back misses its
    start by more than 1 px), and the next sharp frame is kept once the median displacement of the surviving tracks
    since the kept frame reaches ``min_flow`` times the image's longest side (rotation and sideways parallax move
    every track), or once fewer than ``min_tracked_share`` of its tracks survive (walking forward moves the centre
    little but pushes the tracks out of the view). A standstill moves nothing and keeps nothing. A pan (a pure
    rotation about an axis perpendicular to the optical axis) by theta moves the tracks near the centre by
    ``f tan(theta)`` px (f: focal length, px), so it keeps frames about ``atan(min_flow * longest side / f)`` apart.
    """
    lk = dict(winSize=(15, 15), maxLevel=2, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    kept: list[int] = []
    previous = start = points = None
    for k, gray in enumerate(grays):
        if points is not None and len(points):
            moved, status, _ = cv2.calcOpticalFlowPyrLK(previous, gray, points, None, **lk)
            back, status_back, _ = cv2.calcOpticalFlowPyrLK(gray, previous, moved, None, **lk)
            good = (status[:, 0] == 1) & (status_back[:, 0] == 1) & (np.linalg.norm(back - points, axis=2)[:, 0] < 1.0)
            points, start = moved[good], start[good]
        previous = gray
        if not sharp[k]:
            continue
        if kept:
            tracked = len(points) if points is not None else 0
            flow = float(np.median(np.linalg.norm(points - start, axis=2))) if tracked else np.inf
            if flow < min_flow * max(gray.shape[:2]) and tracked >= min_tracked_share * initial:
                continue
        kept.append(k)
        # Corners down to 5 % of the strongest one's response: at 1 %, sensor noise on a plain wall makes corners that
        # no track follows for a frame, and their loss would read as the view moving away.
        points = cv2.goodFeaturesToTrack(gray, max_corners, 0.05, 8)
        points = np.zeros((0, 1, 2), np.float32) if points is None else points.astype(np.float32)
        start, initial = points.copy(), max(len(points), 1)
    return kept


def _decoded(video: Path, conf: FramesConfig) -> Iterator[np.ndarray]:
    """The video's frames in order, as the grey tracking copies (:func:`_track_image` of the ``max_size_px`` copy)."""
    capture = cv2.VideoCapture(str(video))
    try:
        while True:
            ok, frame = capture.read()
            if not ok:
                return
            scale = min(1.0, conf.max_size_px / max(frame.shape[:2]))
            small = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else frame
            yield _track_image(small, conf.track_size_px)
    finally:
        capture.release()


def choose(conf: FramesConfig, video: Path, scores: np.ndarray) -> tuple[list[int], dict]:
    """The frames to keep (decoded indices) and how they were chosen (for frames.json's ``selection``).

    'stride': :func:`select_frames`. 'motion': :func:`motion_keyframes` on a second decode of the video; when more
    than ``num_frames`` pass, every n-th of them is kept (evenly over the kept list, so the spacing stays even in
    motion, not in time: a turn keeps more frames than a straight leg of the same length).
    """
    if conf.mode not in ("stride", "motion"):
        raise ReconstructionError(f"frames.mode {conf.mode!r}: use 'stride' or 'motion'")
    if conf.mode == "stride":
        return select_frames(scores, conf.num_frames, conf.min_sharpness_ratio), {"mode": "stride", "num_frames": conf.num_frames}
    sharp = sharp_mask(scores, conf.num_frames, conf.min_sharpness_ratio)
    candidates = motion_keyframes(_decoded(video, conf), sharp, conf.min_flow, conf.min_tracked_share)
    chosen = candidates
    if len(candidates) > conf.num_frames:
        chosen = [candidates[i] for i in np.unique(np.round(np.linspace(0, len(candidates) - 1, conf.num_frames)).astype(int))]
    selection = {"mode": "motion", "min_flow": conf.min_flow, "min_tracked_share": conf.min_tracked_share, "track_size_px": conf.track_size_px,
                 "cap": conf.num_frames, "candidates": len(candidates), "kept": len(chosen)}
    return chosen, selection


def main(conf: FramesConfig, video: Path, out_dir: Path) -> Path:
    """Extract frames from ``video`` into ``out_dir``; returns ``out_dir/frames.json``.

    Skips when ``frames.json`` exists, was made from this video (its name and size) by this stage version and config
    (reconstruct.provenance), and all its images are there.
    Raises ReconstructionError when the video cannot be read or too few sharp frames remain.
    """
    out_dir = Path(out_dir)
    index_file = out_dir / FRAMES_JSON
    made_by = provenance.made_by(STAGE_VERSION, conf, {"video": provenance.video_identity(video)})
    if index_file.is_file():
        listed = json.loads(index_file.read_text())["frames"]
        if provenance.of(index_file) == made_by and all((out_dir / IMAGES_DIR / f["name"]).is_file() for f in listed):
            _log.info("frames: %d frames already in %s, skipping", len(listed), out_dir)
            return index_file
        _log.info("frames: %s was made from another video or config, or is incomplete; recomputing", index_file)
        shutil.rmtree(out_dir / IMAGES_DIR, ignore_errors=True)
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
    chosen, selection = choose(conf, video, np.array(scores))
    if len(chosen) < conf.min_frames:
        if conf.mode == "motion":
            raise ReconstructionError(
                f"{video}: only {len(chosen)} sharp frames where the view moved (need {conf.min_frames}; a frame is kept once tracked points "
                f"moved {conf.min_flow:.0%} of the image since the last kept one). Walk through the room while filming, or lower frames.min_flow."
            )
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
    index_file.write_text(json.dumps({"video": str(video), "fps": fps, "num_decoded": len(scores), "image_scale": image_scale, "selection": selection, "frames": records,
                                      "made_by": made_by}, indent=1))
    _log.info("frames: kept %d of %d decoded frames (%s)", len(records), len(scores), selection)
    return index_file
