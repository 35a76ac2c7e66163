"""Stage 2: sparse structure from motion with pycolmap on CPU.

SIFT extraction (one shared camera), sequential matching, optionally the long-range pairs checked against the
rotations chained through consecutive pairs (reconstruct.pairs; ``SfmConfig.chain_max_deg``), incremental mapping
(pycolmap's defaults but for the SIFT settings, see SfmConfig); the largest model is kept. Poses in the model are ``cam_from_world`` in the
arbitrary model frame M of COLMAP (no scale, no gravity: the next stage fixes both).
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path

from reconstruct import pairs
from reconstruct.config import SfmConfig
from reconstruct.errors import ReconstructionError
from reconstruct.frames import IMAGES_DIR

_log = logging.getLogger(__name__)
MODEL_DIR = "sparse"
SFM_JSON = "sfm.json"
MIN_PAIR_INLIERS = 30
"""A frame pair with fewer verified matches does not count as connected."""


def main(conf: SfmConfig, frames_json: Path, out_dir: Path) -> Path:
    """Run SfM on the frames listed in ``frames_json``; returns ``out_dir/sfm.json``.

    ``sfm.json`` holds registered/total frames, points, mean reprojection
    error (px), the fitted camera and sub-stage timings (s); the model is in
    ``out_dir/sparse``. Skips when both exist.
    Raises ReconstructionError naming the cause (featureless frames, too few
    matches, too few registered frames) and what to try.
    """
    import pycolmap

    out_dir = Path(out_dir)
    summary_file = out_dir / SFM_JSON
    if summary_file.is_file() and (out_dir / MODEL_DIR / "images.bin").is_file():
        _log.info("sfm: model already in %s, skipping", out_dir)
        return summary_file
    # COLMAP logs every image at INFO through glog; pass it on only when this logger is at DEBUG.
    previous = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 0 if _log.isEnabledFor(logging.DEBUG) else 1
    try:
        return _run(conf, Path(frames_json), out_dir)
    finally:
        pycolmap.logging.minloglevel = previous


def _run(conf: SfmConfig, frames_json: Path, out_dir: Path) -> Path:
    import pycolmap

    summary_file = out_dir / SFM_JSON
    frames = json.loads(Path(frames_json).read_text())["frames"]
    image_dir = Path(frames_json).parent / IMAGES_DIR
    names = [f["name"] for f in frames]
    out_dir.mkdir(parents=True, exist_ok=True)
    database = out_dir / "database.db"
    database.unlink(missing_ok=True)
    pycolmap.set_random_seed(conf.seed)

    timings: dict[str, float] = {}
    start = time.perf_counter()
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = conf.camera_model
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = conf.num_threads
    extraction.sift.max_num_features = conf.max_num_features
    extraction.sift.first_octave = conf.first_octave
    pycolmap.extract_features(
        database, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu,
    )
    with pycolmap.Database.open(str(database)) as db:
        keypoints = {img.name: db.num_keypoints_for_image(img.image_id) for img in db.read_all_images()}
    timings["extract_s"] = time.perf_counter() - start
    featureless = [n for n, k in keypoints.items() if k < 100]
    if len(featureless) > 0.5 * len(names):
        raise ReconstructionError(
            f"{len(featureless)} of {len(names)} frames have fewer than 100 SIFT features: the video is featureless "
            "(blank walls, darkness, motion blur). Film textured surfaces, add light, or put posters/markers on plain walls."
        )

    start = time.perf_counter()
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = conf.num_threads
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = conf.overlap
    pairing.quadratic_overlap = conf.quadratic_overlap
    pairing.num_threads = conf.num_threads
    verification = pycolmap.TwoViewGeometryOptions()
    verification.compute_relative_pose = conf.chain_max_deg > 0
    pycolmap.match_sequential(database, matching_options=matching, pairing_options=pairing, verification_options=verification, device=pycolmap.Device.cpu)
    pair_check = _check_pairs_against_chain(conf, database, names) if conf.chain_max_deg > 0 else None
    with pycolmap.Database.open(str(database)) as db:
        _, inliers = db.read_two_view_geometry_num_inliers()
    verified = sum(1 for n in inliers if n >= MIN_PAIR_INLIERS)
    if verified < len(names) - 1:
        raise ReconstructionError(
            f"only {verified} frame pairs with {MIN_PAIR_INLIERS}+ geometrically verified matches for {len(names)} frames: "
            "too few matches between consecutive frames. "
            "Move more slowly (more overlap between frames), avoid pure rotation on the spot, or raise sfm.overlap."
        )

    timings["match_s"] = time.perf_counter() - start
    start = time.perf_counter()
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = conf.num_threads
    options.random_seed = conf.seed
    model_root = out_dir / "models"
    shutil.rmtree(model_root, ignore_errors=True)
    model_root.mkdir()
    models = pycolmap.incremental_mapping(database, image_dir, model_root, options=options)
    if not models:
        raise ReconstructionError(
            "incremental mapping found no initial pair: the camera barely translates or the scene is too far. "
            "Walk while filming (sideways or forward motion, not turning on the spot)."
        )
    timings["map_s"] = time.perf_counter() - start
    best = max(models.values(), key=lambda r: r.num_reg_images())
    registered = best.num_reg_images()
    if registered < conf.min_model_frames_ratio * len(names):
        raise ReconstructionError(
            f"the largest model registers {registered} of {len(names)} frames (need {conf.min_model_frames_ratio:.0%}): "
            "the video breaks into disconnected pieces. Film one continuous, slow pass with overlapping views."
        )
    model_dir = out_dir / MODEL_DIR
    shutil.rmtree(model_dir, ignore_errors=True)
    model_dir.mkdir()
    best.write(str(model_dir))
    shutil.rmtree(model_root)
    camera = next(iter(best.cameras.values()))
    summary = {
        "frames_total": len(names),
        "frames_registered": registered,
        "points": best.num_points3D(),
        "mean_reprojection_error_px": best.compute_mean_reprojection_error(),
        "models_found": len(models),
        "camera": _camera_summary(camera),
        "initial_focal_px": reader.default_focal_length_factor * max(camera.width, camera.height),
        "timings": timings,
        "pair_check": pair_check,
    }
    summary_file.write_text(json.dumps(summary, indent=1))
    _log.info("sfm: %d/%d frames, %d points, %.2f px", registered, len(names), summary["points"], summary["mean_reprojection_error_px"])
    return summary_file


def _check_pairs_against_chain(conf: SfmConfig, database: Path, names: list[str]) -> dict:
    """Delete from ``database`` the verified long-range pairs whose relative rotation contradicts the chain of
    consecutive pairs between them (reconstruct.pairs.pairs_against_chain); returns what was checked and deleted.

    Pairs and chain links are the two-view geometries with MIN_PAIR_INLIERS+ inliers and a relative pose
    (``cam2_from_cam1``, from COLMAP's ``compute_relative_pose``); frames are numbered by their place in ``names``
    (the video's order).
    """
    import numpy as np
    import pycolmap

    with pycolmap.Database.open(str(database)) as db:
        position = {img.image_id: names.index(img.name) for img in db.read_all_images()}
        pair_ids, geometries = db.read_two_view_geometries()
        rotations, image_ids = {}, {}
        for pair_id, geometry in zip(pair_ids, geometries):
            if len(geometry.inlier_matches) < MIN_PAIR_INLIERS:
                continue
            id1, id2 = pycolmap.pair_id_to_image_pair(pair_id)
            R_21 = np.asarray(geometry.cam2_from_cam1.rotation.matrix())
            a, b = position[id1], position[id2]
            rotations[(min(a, b), max(a, b))] = R_21 if a < b else R_21.T
            image_ids[(min(a, b), max(a, b))] = (id1, id2)
        disagreement = pairs.chain_disagreement(rotations)
        rejected = pairs.pairs_against_chain(rotations, conf.chain_max_deg, conf.chain_per_step_deg)
        for key in rejected:
            db.delete_two_view_geometry(*image_ids[key])
    _log.info("sfm: %d of %d long-range pairs checked against the chain, %d deleted", len(disagreement), sum(j > i + 1 for i, j in rotations), len(rejected))
    return {"max_deg": conf.chain_max_deg, "per_step_deg": conf.chain_per_step_deg, "long_range_pairs": sum(j > i + 1 for i, j in rotations),
            "checked": len(disagreement), "rejected": [[names[i], names[j], round(disagreement[(i, j)], 2)] for i, j in rejected]}


def _camera_summary(camera) -> dict:
    return {"model": str(camera.model.name), "width": camera.width, "height": camera.height, "params": [float(p) for p in camera.params]}
