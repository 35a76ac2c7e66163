"""Stage 4a: dense depth for every registered frame, from its posed neighbours (CPU, OpenCV + numpy).

Method: a plane sweep (Collins 1996; Gallup et al. 2007) with zero-mean normalised
cross-correlation (ZNCC). For a reference frame, each of ``num_planes``
fronto-parallel planes (uniform in inverse depth over the range the frame's
sparse points span) maps every neighbour into the reference image by one
homography (``cv2.warpPerspective``); the ZNCC of a ``window_px`` patch is
computed with box filters, and per pixel the mean of the best ``best_of`` of
the neighbours' scores is the matching score (the others may be occluded).
The best plane, refined by a parabola through its neighbours' scores, gives the
depth; a pixel is kept when that score is high, the image is textured there and
the peak is clear of the next-best one. Surfaces nearer than the frame's sparse
points (the range starts at 0.7 times their 2nd percentile) get a second, near
sweep from ``min_depth_m`` to there against the nearest neighbours; per pixel the
sweep with the higher score gives the depth, kept only when it beats the other by
the peak margin (:func:`merge_sweeps`). A plane sweep was chosen over
rectification + StereoSGBM because a phone walking forward has its epipole
inside the image, where rectification breaks down; the sweep handles any motion.

Consistency: after every frame has a raw depth map, each depth is projected into
the neighbours' maps (those of both sweeps) and kept only when at least ``min_consistent`` of them agree
within ``consistency_rel`` (multi-view geometric consistency, as in COLMAP's
fusion). Frames: C OpenCV (+z forward), poses ``cam_from_world`` into W (metres,
z up, floor at z = 0, from the align stage). Depth is the z of the point in C, m.
"""

from __future__ import annotations

import json
import logging
import os
import pickle
import tempfile
import time
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from reconstruct import processes, provenance
from reconstruct.config import DenseConfig
from reconstruct.frames import IMAGES_DIR

_log = logging.getLogger(__name__)
STAGE_VERSION = 2
"""Bumped when the stage's output changes for the same inputs (an older output is recomputed, not reused)."""
DENSE_JSON = "dense.json"
DEPTH_NPZ = "depth.npz"
NEAR_SWEEP_MIN_RATIO = 1.3
"""The near sweep runs when the frame's range starts this many times farther than ``min_depth_m`` (nearer, the main
sweep already reaches down there)."""


@dataclass(frozen=True)
class DepthFrames:
    """Depth maps of the registered frames at the dense resolution, with the pinhole camera they are in."""

    names: tuple[str, ...]
    K: np.ndarray
    """(3, 3) pinhole intrinsics of the (undistorted, downscaled) depth images, OpenCV pixels (top-left centre 0, 0)."""
    cam_from_world: np.ndarray
    """(N, 3, 4) [R | t] into W, m."""
    depth: np.ndarray
    """(N, H, W) float32 depth along +z_C, m; 0 where no depth was kept."""
    score: np.ndarray
    """(N, H, W) float16 matching score (mean ZNCC of the best neighbours) of each kept depth."""

    @property
    def centers(self) -> np.ndarray:
        """(N, 3) camera centres in W, m."""
        R, t = self.cam_from_world[:, :, :3], self.cam_from_world[:, :, 3]
        return -np.einsum("nji,nj->ni", R, t)

    def points(self, i: int, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """World points (M, 3) of frame ``i``'s kept depths (every ``stride``-th pixel) and their pixels (M, 2), m / px."""
        d = self.depth[i, ::stride, ::stride]
        rows, cols = np.nonzero(d > 0)
        z = d[rows, cols]
        u, v = cols * stride, rows * stride
        p_C = np.column_stack([(u - self.K[0, 2]) / self.K[0, 0] * z, (v - self.K[1, 2]) / self.K[1, 1] * z, z])
        R, t = self.cam_from_world[i, :, :3], self.cam_from_world[i, :, 3]
        return (p_C - t) @ R, np.column_stack([u, v]).astype(float)


def pinhole_of(camera) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV intrinsics K (3, 3) at the original size and distortion coefficients of a pycolmap camera.

    COLMAP puts the centre of the top-left pixel at (0.5, 0.5), OpenCV at (0, 0); its
    SIMPLE_RADIAL / RADIAL k's are OpenCV's k1 / k2 (both act on normalised coordinates).
    """
    params = np.asarray(camera.params, float)
    name = camera.model.name
    if name in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        f, cx, cy = params[:3]
        fx = fy = f
        dist = np.zeros(5)
        if name != "SIMPLE_PINHOLE":
            dist[0] = params[3]
            if name == "RADIAL":
                dist[1] = params[4]
    elif name in ("PINHOLE",):
        fx, fy, cx, cy = params[:4]
        dist = np.zeros(5)
    else:
        raise ValueError(f"dense depth supports pinhole and radial camera models, not {name}")
    K = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1.0]])
    return K, dist


def scaled_K(K: np.ndarray, scale: float) -> np.ndarray:
    """Intrinsics of the image resized by ``scale`` (OpenCV pixel centres: x' = (x + 0.5) s - 0.5)."""
    Ks = K.copy()
    Ks[0, 0] *= scale
    Ks[1, 1] *= scale
    Ks[0, 2] = (K[0, 2] + 0.5) * scale - 0.5
    Ks[1, 2] = (K[1, 2] + 0.5) * scale - 0.5
    return Ks


def load_gray(path: Path, K: np.ndarray, dist: np.ndarray, scale: float, K_to: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The frame at ``path`` as float32 grey in [0, 1], downscaled by ``scale`` and undistorted; and its pinhole K.

    ``K_to`` (at the original size): the frame is warped from its own intrinsics ``K`` to these (a frame whose focal
    length differs from the shared camera's, SfmConfig.refine_focal_per_frame), and the K returned is ``K_to``'s."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise FileNotFoundError(path)
    if scale != 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    Ks = scaled_K(K, scale)
    Kt = Ks if K_to is None else scaled_K(K_to, scale)
    if np.any(dist != 0) or not np.array_equal(Kt, Ks):
        img = cv2.undistort(img, Ks, dist, newCameraMatrix=Kt)
    return img.astype(np.float32) / 255.0, Kt


def choose_neighbours(cam_from_world: np.ndarray, covisible: np.ndarray, conf: DenseConfig, near: bool = False) -> list[np.ndarray]:
    """Per frame, the indices of up to ``num_neighbours`` frames to match against (``near``: ``near_neighbours``).

    Candidates share sparse points with the frame (``covisible`` (N, N) counts), look
    within ``max_view_angle_deg`` of its direction and are at least ``min_baseline_m``
    away; they are ranked by shared points times min(1, baseline / ``good_baseline_m``)
    (wider baselines give finer depth until the views stop overlapping), or, for the
    near sweep, by baseline, nearest first.
    """
    R = cam_from_world[:, :, :3]
    centers = -np.einsum("nji,nj->ni", R, cam_from_world[:, :, 3])
    axes = R[:, 2, :]
    out = []
    for i in range(len(R)):
        baseline = np.linalg.norm(centers - centers[i], axis=1)
        angle = np.degrees(np.arccos(np.clip(axes @ axes[i], -1, 1)))
        ok = (baseline >= conf.min_baseline_m) & (angle <= conf.max_view_angle_deg) & (covisible[i] > 0)
        ok[i] = False
        rank = baseline if near else -covisible[i] * np.minimum(1.0, baseline / conf.good_baseline_m)
        idx = np.flatnonzero(ok)
        out.append(idx[np.argsort(rank[idx], kind="stable")][: conf.near_neighbours if near else conf.num_neighbours])
    return out


def _box(img: np.ndarray, k: int) -> np.ndarray:
    return cv2.boxFilter(img, -1, (k, k), borderType=cv2.BORDER_REFLECT)


def plane_sweep(ref: np.ndarray, K: np.ndarray, neighbours: list[tuple[np.ndarray, np.ndarray]], depth_range: tuple[float, float], conf: DenseConfig) -> tuple[np.ndarray, np.ndarray]:
    """Raw depth (H, W; 0 where rejected) and score of one reference image against posed neighbours.

    Args:
        ref: (H, W) float32 grey reference image (pinhole ``K``).
        neighbours: per neighbour, its (H, W) grey image (same K) and the 3x4 [R | t] mapping
            reference-camera points into it (p_N = R p_C + t), m.
        depth_range: nearest and farthest depth swept, m.
    """
    h, w = ref.shape
    k = conf.window_px
    mu_r = _box(ref, k)
    var_r = np.maximum(_box(ref * ref, k) - mu_r * mu_r, 0.0).astype(np.float32)
    sd_r = np.sqrt(var_r)
    inv = np.linspace(1.0 / depth_range[0], 1.0 / depth_range[1], conf.num_planes)
    K_inv = np.linalg.inv(K)
    n_rc = np.array([0.0, 0.0, 1.0])
    scores = np.empty((conf.num_planes, h, w), np.float32)
    best_of = min(conf.best_of, len(neighbours))
    for p, q in enumerate(inv):
        top = [np.full((h, w), -1.0, np.float32) for _ in range(best_of)]
        for img, Rt in neighbours:
            # Points on the plane n . p_C = 1 / q map by p_N = (R + t n^T q) p_C.
            H = K @ (Rt[:, :3] + q * np.outer(Rt[:, 3], n_rc)) @ K_inv
            # Outside the neighbour the image is -1: a window reaching there scores low, a pixel there is invalid.
            warped = cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
            mu_n = _box(warped, k)
            var_n = cv2.max(_box(cv2.multiply(warped, warped), k) - cv2.multiply(mu_n, mu_n), 0.0)
            cov = _box(cv2.multiply(ref, warped), k) - cv2.multiply(mu_r, mu_n)
            ncc = cv2.divide(cov, cv2.sqrt(cv2.multiply(var_r, var_n) + 1e-8))
            ncc[warped < 0] = -1.0
            # Keep the best_of highest scores per pixel (a sorted insertion; best_of is small).
            for slot in range(best_of):
                higher = cv2.max(top[slot], ncc)
                ncc = cv2.min(top[slot], ncc)
                top[slot] = higher
        scores[p] = sum(top) / best_of
    best = np.argmax(scores, axis=0)
    rows, cols = np.indices((h, w))
    s0 = scores[best, rows, cols]
    lo, hi = np.clip(best - 1, 0, conf.num_planes - 1), np.clip(best + 1, 0, conf.num_planes - 1)
    s_lo, s_hi = scores[lo, rows, cols], scores[hi, rows, cols]
    curvature = s_lo - 2 * s0 + s_hi
    offset = np.where((best > 0) & (best < conf.num_planes - 1) & (curvature < -1e-6), 0.5 * (s_lo - s_hi) / np.where(curvature < -1e-6, curvature, -1.0), 0.0)
    step = inv[1] - inv[0]
    q = inv[best] + np.clip(offset, -0.5, 0.5) * step
    # Clear peak: the best score off the peak's own +-2 planes must be lower by a margin.
    far = scores.copy()
    for dp in range(-2, 3):
        idx = np.clip(best + dp, 0, conf.num_planes - 1)
        far[idx, rows, cols] = -1.0
    second = far.max(axis=0)
    keep = (s0 >= conf.min_score) & (sd_r >= conf.min_texture) & (s0 - second >= conf.min_peak_margin) & (best > 0) & (best < conf.num_planes - 1)
    depth = np.where(keep, 1.0 / q, 0.0).astype(np.float32)
    return depth, s0.astype(np.float32)


def merge_sweeps(main: tuple[np.ndarray, np.ndarray], near: tuple[np.ndarray, np.ndarray], margin: float) -> tuple[np.ndarray, np.ndarray]:
    """One depth map (m; 0 where none is kept) and its score from the main and the near sweep (each its (depth, score)
    from :func:`plane_sweep`).

    Where the near sweep kept a depth, the sweep whose score is higher by at least ``margin`` gives the depth, and
    neither does when they are closer (two ranges that match about as well are the repetitive texture the clear-peak
    rule rejects within one sweep). Elsewhere the main sweep's depth stands (a near peak on its last plane is the
    surface at the main range's start, not a rival).
    """
    (d_main, s_main), (d_near, s_near) = main, near
    near_wins = (d_near > 0) & (s_near >= s_main + margin)
    tie = (d_near > 0) & (np.abs(s_near - s_main) < margin)
    depth = np.where(near_wins, d_near, np.where(tie, 0.0, d_main)).astype(np.float32)
    return depth, np.where(near_wins, s_near, s_main).astype(np.float32)


def consistency_filter(depth: np.ndarray, K: np.ndarray, cam_from_world: np.ndarray, neighbours: list[np.ndarray], conf: DenseConfig) -> np.ndarray:
    """Depth maps (N, H, W) with every depth dropped that fewer than ``min_consistent`` neighbours confirm.

    A depth is confirmed by a neighbour when its 3-D point, projected into the
    neighbour, lands on a depth within ``consistency_rel`` (relative) of its own
    depth in that camera.
    """
    n, h, w = depth.shape
    out = np.zeros_like(depth)
    rows, cols = np.indices((h, w))
    for i in range(n):
        valid = depth[i] > 0
        z = depth[i][valid]
        p_C = np.column_stack([(cols[valid] - K[0, 2]) / K[0, 0] * z, (rows[valid] - K[1, 2]) / K[1, 1] * z, z])
        R_i, t_i = cam_from_world[i, :, :3], cam_from_world[i, :, 3]
        p_W = (p_C - t_i) @ R_i
        votes = np.zeros(len(z), np.int32)
        for j in neighbours[i]:
            q = p_W @ cam_from_world[j, :, :3].T + cam_from_world[j, :, 3]
            zj = q[:, 2]
            u = np.round(K[0, 0] * q[:, 0] / np.maximum(zj, 1e-6) + K[0, 2]).astype(int)
            v = np.round(K[1, 1] * q[:, 1] / np.maximum(zj, 1e-6) + K[1, 2]).astype(int)
            inside = (zj > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
            other = np.zeros(len(z), np.float32)
            other[inside] = depth[j][v[inside], u[inside]]
            votes += (other > 0) & (np.abs(other - zj) <= conf.consistency_rel * zj)
        kept = votes >= conf.min_consistent
        out[i][valid] = np.where(kept, z, 0.0)
    return out


def depth_range_of(points_W: np.ndarray, cam_from_world: np.ndarray, conf: DenseConfig) -> tuple[float, float]:
    """Depth range to sweep for one frame from the depths of the sparse points it observes, m."""
    z = (points_W @ cam_from_world[:, :3].T + cam_from_world[:, 3])[:, 2]
    z = z[z > 0]
    if len(z) < 10:
        return conf.min_depth_m, conf.max_depth_m
    lo, hi = np.percentile(z, [2, 98])
    return max(conf.min_depth_m, 0.7 * lo), min(conf.max_depth_m, 1.4 * hi)


def depth_frame_indices(num_registered: int, max_frames: int) -> np.ndarray:
    """Indices (into the registered frames, in the video's order) of the frames that get a depth map: all of them when
    there are at most ``max_frames`` (or ``max_frames`` is 0), else ``max_frames`` evenly spread, first and last
    included."""
    if max_frames <= 0 or num_registered <= max_frames:
        return np.arange(num_registered)
    return np.unique(np.round(np.linspace(0, num_registered - 1, max_frames)).astype(int))


def compute(conf: DenseConfig, world_model, image_dir: Path) -> tuple[DepthFrames, dict]:
    """Depth maps of the registered frames of ``world_model`` (a SparseModel in W; at most ``conf.max_frames`` of them,
    :func:`depth_frame_indices`) from the images in ``image_dir``; returns them and a summary (timings, kept fraction)."""
    start = time.perf_counter()
    K_full, dist = pinhole_of(world_model.camera)
    width = int(world_model.camera.width)
    scale = min(1.0, conf.max_size_px / width)
    chosen = depth_frame_indices(len(world_model.names), conf.max_frames)
    images = []
    for i in chosen:
        name = world_model.names[i]
        if world_model.frame_cameras:  # a focal per frame: each warped from its own camera to the shared one
            K_own, dist_own = pinhole_of(world_model.frame_cameras[i])
            img, K = load_gray(Path(image_dir) / name, K_own, dist_own, scale, K_to=K_full)
        else:
            img, K = load_gray(Path(image_dir) / name, K_full, dist, scale)
        images.append(img)
    n = len(images)
    owners = np.zeros((n, len(world_model.points)), bool)
    for k, i in enumerate(chosen):
        owners[k, world_model.observations[i][1]] = True
    covisible = owners.astype(np.float32) @ owners.T.astype(np.float32)
    P = world_model.cam_from_world[chosen]
    neighbours = choose_neighbours(P, covisible, conf)
    nearest = choose_neighbours(P, covisible, conf, near=True) if conf.near_planes > 0 else [np.zeros(0, int)] * n
    raw = np.zeros((n,) + images[0].shape, np.float32)
    score = np.zeros((n,) + images[0].shape, np.float16)
    job = _SweepJob(images, K, P, neighbours, nearest, [world_model.points[owners[i]] for i in range(n)], conf)
    workers = min(n, (os.cpu_count() or 1) if conf.processes <= 0 else conf.processes)
    if workers <= 1:
        swept = map(partial(_sweep_frame, job), range(n))
        near_frames = _gather(swept, raw, score)
    else:
        # Each frame's sweeps are independent: every workers-th frame is swept in one of `workers` fresh processes
        # (OpenCV on one thread in each; reconstruct.processes); the depth maps are one process's to float rounding.
        with tempfile.TemporaryDirectory(prefix="reconstruct-dense-") as tmp:
            job_file = Path(tmp) / "job.pkl"  # written once, read by every process
            job_file.write_bytes(pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL))
            swept = processes.run_each("reconstruct.dense:_sweep_frames", [(job_file, list(range(k, n, workers))) for k in range(workers)])
        by_frame = {i: result for part in swept for i, result in part}
        near_frames = _gather((by_frame[i] for i in range(n)), raw, score)
    sweep_s = time.perf_counter() - start
    depth = consistency_filter(raw, K, P, [np.union1d(a, b) for a, b in zip(neighbours, nearest)], conf)
    frames = DepthFrames(tuple(world_model.names[i] for i in chosen), K, P.copy(), depth, score)
    summary = {
        "frames": n,
        "registered_frames": len(world_model.names),
        "image_size": [int(images[0].shape[1]), int(images[0].shape[0])],
        "raw_fraction": float((raw > 0).mean()),
        "kept_fraction": float((depth > 0).mean()),
        "neighbours_median": float(np.median([len(x) for x in neighbours])),
        "near_sweep_frames": near_frames,
        "timings_s": {"sweep": sweep_s, "consistency": time.perf_counter() - start - sweep_s},
    }
    return frames, summary


@dataclass(frozen=True)
class _SweepJob:
    """What the sweeps of every frame read: the grey images, their pinhole K, poses, the neighbours of the main and the
    near sweep, and each frame's sparse points (its depth range)."""

    images: list
    K: np.ndarray
    P: np.ndarray
    neighbours: list
    nearest: list
    points: list
    conf: DenseConfig


def _sweep_frame(job: _SweepJob, i: int) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """Frame ``i``'s raw depth and score from its main sweep, merged with its near sweep where it has one (and whether
    it had); None when it has no neighbours."""
    if len(job.neighbours[i]) == 0:
        return None
    conf, P = job.conf, job.P
    R_i, t_i = P[i, :, :3], P[i, :, 3]

    def pairs_of(js: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Neighbour images and the [R | t] mapping frame i's camera points into each."""
        out = []
        for j in js:
            R = P[j, :, :3] @ R_i.T
            out.append((job.images[j], np.column_stack([R, P[j, :, 3] - R @ t_i])))
        return out

    rng = depth_range_of(job.points[i], P[i], conf)
    main_sweep = plane_sweep(job.images[i], job.K, pairs_of(job.neighbours[i]), rng, conf)
    if len(job.nearest[i]) and rng[0] > NEAR_SWEEP_MIN_RATIO * conf.min_depth_m:  # none when near_planes is 0
        near_sweep = plane_sweep(job.images[i], job.K, pairs_of(job.nearest[i]), (conf.min_depth_m, rng[0]), replace(conf, num_planes=conf.near_planes))
        return (*merge_sweeps(main_sweep, near_sweep, conf.min_peak_margin), True)
    return (*main_sweep, False)


def _gather(swept, raw: np.ndarray, score: np.ndarray) -> int:
    """Store each frame's (raw depth, score) from ``swept`` (in frame order) into ``raw`` and ``score``; returns how
    many frames had a near sweep."""
    near_frames = 0
    for i, result in enumerate(swept):
        if result is not None:
            raw[i], score[i], near = result
            near_frames += near
    return near_frames


def _sweep_frames(job_file: Path, frames: list[int]) -> list[tuple[int, tuple | None]]:
    """:func:`_sweep_frame` of each of ``frames`` of the pickled :class:`_SweepJob` in ``job_file``, with OpenCV on one
    thread (one of several processes on the cores)."""
    cv2.setNumThreads(1)
    job = pickle.loads(Path(job_file).read_bytes())
    return [(i, _sweep_frame(job, i)) for i in frames]


def save(frames: DepthFrames, path: Path) -> None:
    np.savez_compressed(path, names=np.array(frames.names), K=frames.K, cam_from_world=frames.cam_from_world, depth=frames.depth.astype(np.float16), score=frames.score)


def load(path: Path) -> DepthFrames:
    with np.load(path) as data:
        return DepthFrames(tuple(str(s) for s in data["names"]), data["K"], data["cam_from_world"], data["depth"].astype(np.float32), data["score"])


def main(conf: DenseConfig, frames_json: Path, sfm_dir: Path, align_json: Path, out_dir: Path) -> Path:
    """Stage: depth maps of the registered frames; returns ``out_dir/dense.json`` (with ``depth.npz`` beside it).

    Skips when both exist and were made from this aligned model by this stage version and config
    (reconstruct.provenance).
    """
    from reconstruct.align import load_world_model

    out_dir = Path(out_dir)
    out_file = out_dir / DENSE_JSON
    made_by = provenance.made_by(STAGE_VERSION, conf, {"align": Path(align_json)}, exclude=("processes",))
    if out_file.is_file() and (out_dir / DEPTH_NPZ).is_file():
        if json.loads(out_file.read_text()).get("made_by") == made_by:
            _log.info("dense: %s exists, skipping", out_file)
            return out_file
        _log.info("dense: %s was made by another version or config of this stage; recomputing", out_file)
    world_model = load_world_model(sfm_dir, align_json)
    frames, summary = compute(conf, world_model, Path(frames_json).parent / IMAGES_DIR)
    out_dir.mkdir(parents=True, exist_ok=True)
    save(frames, out_dir / DEPTH_NPZ)
    summary["made_by"] = made_by
    out_file.write_text(json.dumps(summary, indent=1))
    _log.info("dense: %d frames, %.0f %% of pixels with depth, %.1f s", summary["frames"], 100 * summary["kept_fraction"], sum(summary["timings_s"].values()))
    return out_file
