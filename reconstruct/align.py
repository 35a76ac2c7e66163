"""Stage 3: gravity and metric scale, i.e. the similarity ``world_from_model`` from COLMAP's frame M to W.

Gravity: the floor is the largest plane (RANSAC on the sparse points) whose
normal is within 40 deg of the cameras' "up" (perpendicular to the cameras'
level image rows; phones are held upright) and that lies below the cameras; its
normal is +z_W and the plane is z = 0.

Metric scale, in order of preference:

1. ``aruco``: an ArUco marker of known side length seen in the video. Default
   dictionary DICT_4X4_50 (any id). Print one with
   ``python -c "import cv2; d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50);
   cv2.imwrite('marker.png', cv2.aruco.generateImageMarker(d, 0, 600))"``,
   keep a white margin round it, measure the black square's side with a ruler
   and pass it as ``--aruco-size`` (m). Its corners are triangulated from every
   registered frame that detects it; scale = size / mean triangulated side.
   Each such frame also gives its own scale (solvePnP with the known size against
   that frame's SfM pose, :func:`marker_pnp_scales`); their spread is reported and
   gated (reconstruct.quality), and their median is the scale when the corners do
   not triangulate to a square.
2. ``known_distance``: two pixels of one registered frame and their real
   distance: ``FRAME:X1,Y1,X2,Y2,METRES`` where FRAME is the decoded video frame
   index (0-based) and pixels are in the video's own resolution. Each pixel's
   3-D point is its camera ray at the median depth of the 8 nearest triangulated
   features, so pick points on textured surfaces.
3. ``camera_height``: the phone's median height above the floor is assumed to be
   ``camera_height_m``; least accurate (people hold phones 1.2-1.6 m high), and
   the report says so.

W's origin is the foot of the first registered camera on the floor and +x_W the
horizontal part of that camera's viewing direction.
"""

from __future__ import annotations

import functools
import json
import logging
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from reconstruct import model as model_io
from reconstruct import provenance
from reconstruct.config import ScaleConfig
from reconstruct.errors import ReconstructionError
from reconstruct.frames import IMAGES_DIR
from reconstruct.geometry import ransac_plane, triangulate
from reconstruct.sfm import MODEL_DIR, SFM_JSON

_log = logging.getLogger(__name__)
ALIGN_JSON = "align.json"
STAGE_VERSION = 1
"""Bumped when the stage's output changes for the same model and config (an older output is recomputed, not reused)."""
MAX_MARKER_DISTORTION = 0.05
"""A triangulated marker whose sides or diagonals differ by more than this fraction is not a marker."""
MARKER_CORNER_PX = 0.3
"""Systematic corner localisation error assumed for the scale uncertainty (edge fit on real images), px."""
MARKER_AGREEMENT = 0.03
"""Markers whose scales differ by more than this fraction from the most-seen marker's are ignored."""
CAMERA_HEIGHT_REL_UNCERTAINTY = 0.15
"""Relative scale uncertainty of the camera-height prior (0.2 m spread of phone height at ~1.4 m)."""


@dataclass(frozen=True)
class ScaleEstimate:
    """Metres per model unit and where it came from."""

    source: str
    """'aruco', 'known_distance' or 'camera_height'."""
    metres_per_unit: float
    rel_uncertainty: float
    """One-sigma relative uncertainty of ``metres_per_unit``."""
    detail: str


@dataclass(frozen=True)
class KnownDistance:
    """Two pixels (video resolution, px) of decoded frame ``frame_index`` that are ``metres`` apart."""

    frame_index: int
    pixel1: tuple[float, float]
    pixel2: tuple[float, float]
    metres: float


def parse_known_distance(text: str) -> KnownDistance:
    """Parse ``FRAME:X1,Y1,X2,Y2,METRES`` (e.g. ``40:102,388,530,371,1.20``)."""
    m = re.fullmatch(r"\s*(\d+)\s*:\s*([^,]+),([^,]+),([^,]+),([^,]+),([^,]+)\s*", text)
    if not m:
        raise ValueError(f"known distance {text!r}: expected FRAME:X1,Y1,X2,Y2,METRES, e.g. 40:102,388,530,371,1.20")
    x1, y1, x2, y2, metres = (float(v) for v in m.groups()[1:])
    if metres <= 0:
        raise ValueError(f"known distance {text!r}: METRES must be positive")
    return KnownDistance(int(m.group(1)), (x1, y1), (x2, y2), metres)


def camera_up(cam_from_world: np.ndarray) -> np.ndarray:
    """Rough 'up' in the world frame of ``cam_from_world`` (N, 3, 4); unit.

    A phone held upright keeps its image rows level, so every camera's +x axis
    is horizontal whatever its tilt: up is the direction most perpendicular to
    all of them (their smallest singular vector), signed like the cameras' mean
    -y. When the walk never turns (the x axes span no plane), the mean -y axis
    itself, which leans by the phone's tilt.
    """
    mean_up = -cam_from_world[:, 1, :3].mean(axis=0)
    mean_up /= np.linalg.norm(mean_up)
    _, sigma, vt = np.linalg.svd(cam_from_world[:, 0, :3])
    if sigma[1] < 0.2 * sigma[0]:
        return mean_up
    up = vt[2] if vt[2] @ mean_up > 0 else -vt[2]
    return up / np.linalg.norm(up)


def fit_floor(points: np.ndarray, centers: np.ndarray, up_hint: np.ndarray, rel_threshold: float, iterations: int, seed: int) -> tuple[np.ndarray, float, np.ndarray]:
    """Floor plane n . p + d = 0 with n pointing towards the cameras (any consistent units).

    Args:
        points: (P, 3) sparse points. centers: (N, 3) camera centres.
        up_hint: rough up direction; the floor normal must be within 40 deg of it.
        rel_threshold: inlier distance as a fraction of the median camera-to-point distance.
    Returns:
        unit normal n, offset d, inlier mask. Raises ReconstructionError when no
        horizontal plane below the cameras exists.
    """
    rng = np.random.default_rng(seed)
    spread = float(np.median(np.linalg.norm(points - centers.mean(axis=0), axis=1)))
    threshold = rel_threshold * spread
    available = np.ones(len(points), bool)
    for _ in range(3):
        if available.sum() < 3:
            break
        try:
            normal, offset, inl = ransac_plane(points[available], threshold, iterations, rng, axis=up_hint, max_angle_deg=40.0)
        except ValueError:  # no near-horizontal plane hypothesis at all
            break
        inliers = np.zeros(len(points), bool)
        inliers[np.flatnonzero(available)[inl]] = True
        if np.median(centers @ normal + offset) < 0:
            normal, offset = -normal, -offset
        if normal @ up_hint > 0 and inliers.sum() >= 30:
            return normal, offset, inliers
        available &= ~inliers  # a ceiling or a table top seen from below: drop it and look again
    raise ReconstructionError(
        "no floor plane found below the cameras: film the floor too (tilt the phone down ~20 deg), "
        "and make sure the floor has texture (a plain glossy floor has no features; lay down a rug or tape)."
    )


def world_from_model_transform(normal: np.ndarray, offset: float, metres_per_unit: float, first_cam_from_world: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity p_W = s * R @ p_M + t putting the floor at z = 0 with +z along ``normal``.

    Origin: the first camera's foot on the floor; +x_W: that camera's horizontal viewing direction.
    """
    z = normal / np.linalg.norm(normal)
    R_cw, t_cw = first_cam_from_world[:, :3], first_cam_from_world[:, 3]
    center = -R_cw.T @ t_cw
    view = R_cw[2]  # camera +z in the model frame
    x = view - (view @ z) * z
    if np.linalg.norm(x) < 1e-6:  # looking straight down: use the camera's x axis instead
        x = R_cw[0] - (R_cw[0] @ z) * z
    x /= np.linalg.norm(x)
    R = np.vstack([x, np.cross(z, x), z])
    origin = center - (center @ z + offset) * z
    return metres_per_unit, R, -metres_per_unit * R @ origin


def detect_marker_corners(image_bgr: np.ndarray, dictionary_name: str) -> dict[int, np.ndarray]:
    """ArUco markers in one image: id -> (4, 2) corner pixels (clockwise from the marker's top-left), sub-pixel refined.

    Corners are refined with the AprilTag edge fit: the default contour and
    corner-sub-pixel refinements shrink the square by about one pixel (the
    contour runs through the centres of the boundary pixels), a ~2 % scale bias
    on a marker 60 px wide.
    """
    if not hasattr(cv2.aruco, dictionary_name):
        raise ValueError(f"unknown ArUco dictionary {dictionary_name!r}; use an OpenCV name such as DICT_4X4_50, DICT_6X6_250, DICT_APRILTAG_36h11")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary_name)), params)
    corners, ids, _ = detector.detectMarkers(image_bgr)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2).astype(float) for i, c in zip(ids.ravel(), corners)}


def triangulate_robust(cam_from_world: list[np.ndarray], rays: list[np.ndarray], max_error: float) -> np.ndarray | None:
    """DLT point from normalized rays (x, y) of several views, dropping views whose error exceeds ``max_error`` (normalized units)."""
    keep = list(range(len(rays)))
    while len(keep) >= 2:
        X = triangulate([cam_from_world[k] for k in keep], [rays[k] for k in keep])
        errors = []
        for k in keep:
            p = cam_from_world[k][:, :3] @ X + cam_from_world[k][:, 3]
            errors.append(np.inf if p[2] <= 0 else float(np.linalg.norm(p[:2] / p[2] - rays[k])))
        worst = int(np.argmax(errors))
        if errors[worst] <= max_error:
            return X
        keep.pop(worst)
    return None


@dataclass(frozen=True)
class MarkerEvidence:
    """What the marker frames say about the model: the scale and how consistent it is.

    ``distortion`` is how far the triangulated corners of the most-seen marker are
    from a square (max relative spread of sides and diagonals; None when they
    could not be triangulated). ``pnp_metres_per_unit`` holds one scale per frame
    that detects that marker: the camera-to-marker distance from solvePnP with the
    marker's known size (m) over the same distance in the model, from that
    frame's SfM pose to the marker centre fitted to all frames' PnP directions.
    """

    marker_id: int | None
    frames_seen: int
    distortion: float | None
    pnp_metres_per_unit: tuple[float, ...]
    estimate: ScaleEstimate | None

    @property
    def pnp_median(self) -> float | None:
        return float(np.median(self.pnp_metres_per_unit)) if self.pnp_metres_per_unit else None

    @property
    def pnp_spread(self) -> float | None:
        """Robust relative spread of the per-frame scales (1.4826 MAD / median); None with fewer than 3 frames."""
        if len(self.pnp_metres_per_unit) < 3:
            return None
        values = np.asarray(self.pnp_metres_per_unit)
        return float(1.4826 * np.median(np.abs(values - np.median(values))) / np.median(values))

    def summary(self) -> dict:
        return {"marker_id": self.marker_id, "frames_seen": self.frames_seen, "distortion": self.distortion,
                "pnp_metres_per_unit_median": self.pnp_median, "pnp_spread": self.pnp_spread,
                "pnp_frames": len(self.pnp_metres_per_unit)}


def marker_pnp_scales(model: model_io.SparseModel, views: list[tuple[int, np.ndarray]], size_m: float) -> tuple[float, ...]:
    """Per-frame metres per model unit from solvePnP of one marker of side ``size_m`` (m) in each view (frame row, OpenCV corners).

    PnP gives the marker centre in each camera, t_i (m); rotated into the model
    frame, d_i = R_i^T t_i. The centre M and units-per-metre k solve
    M - k d_i = C_i (C_i: SfM camera centres) in least squares; each frame's
    scale is |t_i| / |M - C_i|. Empty when the fit is degenerate (k <= 0).
    """
    h = size_m / 2
    square = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    t_C, d_M, centers = [], [], []
    for i, corners in views:
        rays = model.rays(i, corners + model_io.OPENCV_TO_COLMAP_PX)
        ok, _, tvec = cv2.solvePnP(square, rays, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok:
            continue
        t = tvec.ravel()
        t_C.append(t)
        d_M.append(model.cam_from_world[i, :, :3].T @ t)
        centers.append(model.centers[i])
    if len(t_C) < 2:
        return ()
    A = np.vstack([np.column_stack([np.eye(3), -d[:, None]]) for d in d_M])
    solution, *_ = np.linalg.lstsq(A, np.concatenate(centers), rcond=None)
    M, k = solution[:3], solution[3]
    if k <= 0:
        return ()
    return tuple(float(np.linalg.norm(t) / max(np.linalg.norm(M - c), 1e-12)) for t, c in zip(t_C, centers))


def marker_scale(model: model_io.SparseModel, image_dir: Path, dictionary_name: str, size_m: float) -> ScaleEstimate | None:
    """Scale from the markers seen in at least 3 registered frames; None when none is (see :func:`marker_evidence`)."""
    return marker_evidence(model, image_dir, dictionary_name, size_m).estimate


def marker_evidence(model: model_io.SparseModel, image_dir: Path, dictionary_name: str, size_m: float) -> MarkerEvidence:
    """Scale from the triangulated corners of the markers seen in at least 3 registered frames, with per-frame PnP scales.

    Markers that do not triangulate to a square are ignored. Of the rest, the
    one seen in the most frames sets the scale, averaged with any other whose
    scale agrees within MARKER_AGREEMENT; the others are logged and ignored
    (a square patch of texture can decode as a marker of a small dictionary).
    When no marker triangulates, the median per-frame PnP scale of the most-seen
    marker is the estimate. The evidence also carries the most-seen marker's
    distortion and per-frame PnP scales, for the quality gate.
    """
    seen: dict[int, list[tuple[int, np.ndarray]]] = {}
    for i, name in enumerate(model.names):
        image = cv2.imread(str(image_dir / name))
        for marker_id, corners in detect_marker_corners(image, dictionary_name).items():
            seen.setdefault(marker_id, []).append((i, corners))
    max_error = 1.5 / float(model.camera.mean_focal_length())
    markers: list[tuple[int, int, np.ndarray, float]] = []  # (views, id, sides in model units, mean side in px)
    distortions: dict[int, float | None] = {}
    for marker_id, views in seen.items():
        if len(views) < 3:
            continue
        poses = [model.cam_from_world[i] for i, _ in views]
        corners_M = [triangulate_robust(poses, [model.rays(i, c[k : k + 1] + model_io.OPENCV_TO_COLMAP_PX)[0] for i, c in views], max_error) for k in range(4)]
        if any(c is None for c in corners_M):
            distortions[marker_id] = None
            continue
        sides = np.array([np.linalg.norm(corners_M[k] - corners_M[(k + 1) % 4]) for k in range(4)])
        diagonals = np.array([np.linalg.norm(corners_M[0] - corners_M[2]), np.linalg.norm(corners_M[1] - corners_M[3])])
        distortion = max(np.ptp(sides) / sides.mean(), np.ptp(diagonals) / diagonals.mean(), abs(diagonals.mean() / sides.mean() / np.sqrt(2) - 1))
        distortions[marker_id] = float(distortion)
        if distortion > MAX_MARKER_DISTORTION:
            _log.warning("align: marker %d (%d frames) triangulates to a %.0f%% distorted square: a false detection, ignored", marker_id, len(views), 100 * distortion)
            continue
        side_px = float(np.mean([np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1).mean() for _, c in views]))
        markers.append((len(views), marker_id, sides, side_px))
    if not seen:
        return MarkerEvidence(None, 0, None, (), None)
    # The marker the gate judges: the most-seen square one, else the most-seen one.
    chosen = max(markers, key=lambda m: m[0])[1] if markers else max(seen, key=lambda m: len(seen[m]))
    pnp = marker_pnp_scales(model, seen[chosen], size_m) if len(seen[chosen]) >= 3 else ()
    evidence = dict(marker_id=chosen, frames_seen=len(seen[chosen]), distortion=distortions.get(chosen), pnp_metres_per_unit=pnp)
    if not markers:
        if len(pnp) < 3:
            return MarkerEvidence(**evidence, estimate=None)
        median = float(np.median(pnp))
        spread = float(1.4826 * np.median(np.abs(np.asarray(pnp) - median)) / median)
        estimate = ScaleEstimate("aruco", median, float(np.hypot(spread / np.sqrt(len(pnp)), 0.01)),
                                 f"per-frame PnP of {dictionary_name} marker id {chosen} in {len(pnp)} frames (its corners do not triangulate to a square); spread {spread:.2%}")
        return MarkerEvidence(**evidence, estimate=estimate)
    markers.sort(key=lambda m: -m[0])
    reference = markers[0][2].mean()
    used = [m for m in markers if abs(m[2].mean() / reference - 1) <= MARKER_AGREEMENT]
    for views, marker_id, sides, _ in markers:
        if abs(sides.mean() / reference - 1) > MARKER_AGREEMENT:
            _log.warning("align: marker %d (%d frames) disagrees with marker %d by %.0f%%: ignored", marker_id, views, markers[0][1], 100 * abs(sides.mean() / reference - 1))
    all_sides = np.concatenate([m[2] for m in used])
    mean = float(all_sides.mean())
    # Statistical spread of the sides plus a systematic corner error of MARKER_CORNER_PX on the marker's size in the images.
    systematic = MARKER_CORNER_PX / float(np.mean([m[3] for m in used]))
    rel = float(np.hypot(all_sides.std(ddof=1) / mean / np.sqrt(len(all_sides)), systematic))
    ids = ", ".join(f"id {m[1]} in {m[0]} frames" for m in used)
    pnp_text = f"; per-frame PnP median {np.median(pnp) * mean / size_m - 1:+.2%} off, spread {MarkerEvidence(**evidence, estimate=None).pnp_spread or 0:.2%}" if pnp else ""
    estimate = ScaleEstimate("aruco", size_m / mean, rel, f"triangulated {dictionary_name} marker(s) {ids}; side spread {all_sides.std() / mean:.2%}{pnp_text}")
    return MarkerEvidence(**evidence, estimate=estimate)


def known_distance_scale(model: model_io.SparseModel, known: KnownDistance, image_scale: float) -> ScaleEstimate:
    """Scale from two picked pixels of one registered frame (pixels in video resolution; ``image_scale`` = frame px / video px)."""
    where = np.flatnonzero(model.frame_indices == known.frame_index)
    if len(where) == 0:
        near = model.frame_indices[np.argsort(np.abs(model.frame_indices - known.frame_index))[:5]]
        raise ReconstructionError(f"known distance: frame {known.frame_index} is not a registered frame; pick one of the nearest registered frames {sorted(near.tolist())}")
    i = int(where[0])
    xy, rows = model.observations[i]
    if len(rows) < 8:
        raise ReconstructionError(f"known distance: frame {known.frame_index} has only {len(rows)} triangulated features; pick another frame")
    depths = model.project(i, model.points[rows])[1]
    ends, spreads = [], []
    for pixel in (known.pixel1, known.pixel2):
        p = (np.asarray(pixel, float) + model_io.OPENCV_TO_COLMAP_PX) * image_scale
        near = np.argsort(np.linalg.norm(xy - p, axis=1))[:8]
        depth = float(np.median(depths[near]))
        spreads.append(float(np.median(np.abs(depths[near] - depth)) / depth))
        ray = np.append(model.rays(i, p[None])[0], 1.0)
        R, t = model.cam_from_world[i, :, :3], model.cam_from_world[i, :, 3]
        ends.append(R.T @ (depth * ray - t))
    distance = float(np.linalg.norm(ends[0] - ends[1]))
    rel = float(np.hypot(*spreads)) + 0.01
    return ScaleEstimate("known_distance", known.metres / distance, rel, f"frame {known.frame_index}, {known.metres} m between two picked pixels")


def camera_height_scale(heights: np.ndarray, camera_height_m: float) -> ScaleEstimate:
    """Scale from the prior that the median camera height above the floor (model units in ``heights``) is ``camera_height_m``."""
    median = float(np.median(heights))
    return ScaleEstimate(
        "camera_height", camera_height_m / median, CAMERA_HEIGHT_REL_UNCERTAINTY,
        f"LEAST ACCURATE: assumed the phone was held {camera_height_m} m above the floor; give --aruco-size or --known-distance for a metric twin",
    )


def load_world_model(sfm_dir: Path, align_json: Path) -> model_io.SparseModel:
    """The SfM model moved into W (metres, z up, floor z = 0) with the align stage's similarity.

    Cached on the files' paths and modification times: later stages each load it.
    """
    files = (Path(sfm_dir) / MODEL_DIR / "points3D.bin", Path(align_json))
    return _load_world_model(*(str(f.resolve()) for f in files), *(f.stat().st_mtime_ns for f in files))


@functools.lru_cache(maxsize=2)
def _load_world_model(points_file: str, align_json: str, *_mtimes: int) -> model_io.SparseModel:
    data = json.loads(Path(align_json).read_text())["world_from_model"]
    return model_io.load(Path(points_file).parent).transformed(data["scale"], np.array(data["R"]), np.array(data["t"]))


def main(conf: ScaleConfig, frames_json: Path, sfm_dir: Path, out_dir: Path) -> Path:
    """Estimate floor, scale and ``world_from_model``; returns ``out_dir/align.json`` (skips if it exists and was made
    from this SfM model by this stage version and config; reconstruct.provenance).

    align.json: world_from_model {scale, R, t}; scale {source, metres_per_unit,
    rel_uncertainty, detail}; floor {inliers, points, rms_m}; camera_height_m {median, min, max};
    marker (when a marker size is given): MarkerEvidence.summary().
    """
    out_file = Path(out_dir) / ALIGN_JSON
    made_by = provenance.made_by(STAGE_VERSION, conf, {"sfm": Path(sfm_dir) / SFM_JSON})
    if out_file.is_file():
        if provenance.of(out_file) == made_by:
            _log.info("align: %s exists, skipping", out_file)
            return out_file
        _log.info("align: %s was made from another SfM model or by another version or config of this stage; recomputing", out_file)
    frames_info = json.loads(Path(frames_json).read_text())
    model = model_io.load(Path(sfm_dir) / MODEL_DIR)
    centers = model.centers
    normal, offset, inliers = fit_floor(model.points, centers, camera_up(model.cam_from_world), conf.floor_inlier_rel, conf.ransac_iterations, conf.seed)
    heights = centers @ normal + offset
    estimate, marker = None, None
    if conf.aruco_size_m > 0:
        marker = marker_evidence(model, Path(frames_json).parent / IMAGES_DIR, conf.aruco_dict, conf.aruco_size_m)
        estimate = marker.estimate
        if estimate is None:
            _log.warning("align: no %s marker usable in 3 or more registered frames; falling back", conf.aruco_dict)
    if estimate is None and conf.known_distance:
        estimate = known_distance_scale(model, parse_known_distance(conf.known_distance), frames_info["image_scale"])
    if estimate is None:
        estimate = camera_height_scale(heights, conf.camera_height_m)
    s, R, t = world_from_model_transform(normal, offset, estimate.metres_per_unit, model.cam_from_world[0])
    residual_m = estimate.metres_per_unit * np.abs(model.points[inliers] @ normal + offset)
    result = {
        "world_from_model": {"scale": s, "R": R.tolist(), "t": t.tolist()},
        "scale": asdict(estimate),
        "floor": {"inliers": int(inliers.sum()), "points": len(model.points), "rms_m": float(np.sqrt(np.mean(residual_m**2)))},
        "camera_height_m": {"median": float(np.median(heights) * s), "min": float(heights.min() * s), "max": float(heights.max() * s)},
    }
    if marker is not None:
        result["marker"] = marker.summary()
    result["made_by"] = made_by
    out_file.parent.mkdir(parents=True, exist_ok=True)
    out_file.write_text(json.dumps(result, indent=1))
    _log.info("align: scale from %s (%.4f m/unit, +-%.1f%%), floor %d inliers", estimate.source, s, 100 * estimate.rel_uncertainty, inliers.sum())
    return out_file
