"""Stage 2: sparse structure from motion with pycolmap on CPU.

SIFT extraction (one shared camera), sequential matching, optionally the focal length calibrated from the view graph
(``SfmConfig.calibrate_focal``), the long-range pairs checked against the rotations chained through consecutive pairs
(reconstruct.pairs; ``SfmConfig.chain_max_deg``) and against a first model of the window pairs alone
(``SfmConfig.loop_check_px``), then incremental (or global) mapping (pycolmap's defaults but for the SIFT settings, see
SfmConfig); the largest model is kept. Poses in the model are ``cam_from_world`` in the
arbitrary model frame M of COLMAP (no scale, no gravity: the next stage fixes both).
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path

import numpy as np

from reconstruct import features, pairs, provenance
from reconstruct.config import SfmConfig
from reconstruct.errors import ReconstructionError
from reconstruct.frames import IMAGES_DIR
from reconstruct.model import median_focal_camera

_log = logging.getLogger(__name__)
MODEL_DIR = "sparse"
SFM_JSON = "sfm.json"
STAGE_VERSION = 1
"""Bumped when the stage's output changes for the same frames and config (an older output is recomputed, not reused)."""
MIN_PAIR_INLIERS = 30
"""A frame pair with fewer verified matches does not count as connected."""


def main(conf: SfmConfig, frames_json: Path, out_dir: Path) -> Path:
    """Run SfM on the frames listed in ``frames_json``; returns ``out_dir/sfm.json``.

    ``sfm.json`` holds registered/total frames, points, mean reprojection
    error (px), the fitted camera and sub-stage timings (s); the model is in
    ``out_dir/sparse``. Skips when both exist and were made from these frames by this stage version and config
    (``num_threads`` aside; reconstruct.provenance).
    Raises ReconstructionError naming the cause (featureless frames, too few
    matches, too few registered frames) and what to try.
    """
    import pycolmap

    out_dir = Path(out_dir)
    summary_file = out_dir / SFM_JSON
    made_by = provenance.made_by(STAGE_VERSION, conf, {"frames": Path(frames_json)}, exclude=("num_threads",))
    if summary_file.is_file() and (out_dir / MODEL_DIR / "images.bin").is_file():
        if provenance.of(summary_file) == made_by:
            _log.info("sfm: model already in %s, skipping", out_dir)
            return summary_file
        _log.info("sfm: %s was made from other frames or by another version or config of this stage; recomputing", summary_file)
    # COLMAP logs every image at INFO through glog; pass it on only when this logger is at DEBUG.
    previous = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 0 if _log.isEnabledFor(logging.DEBUG) else 1
    try:
        return _run(conf, Path(frames_json), out_dir, made_by)
    finally:
        pycolmap.logging.minloglevel = previous


def _run(conf: SfmConfig, frames_json: Path, out_dir: Path, made_by: dict) -> Path:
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
    # Repeatable: one thread per process on contiguous parts of the video, appended in order, so ids follow the video.
    features.extract(database, image_dir, names, conf.camera_model, conf.max_num_features, conf.first_octave, conf.num_threads, conf.repeatable)
    with pycolmap.Database.open(str(database)) as db:
        keypoints = {img.name: db.num_keypoints_for_image(img.image_id) for img in db.read_all_images()}
    timings["extract_s"] = time.perf_counter() - start
    unread = [n for n in names if n not in keypoints]
    if unread:
        raise ReconstructionError(
            f"COLMAP could not read {len(unread)} of {len(names)} frames ({', '.join(unread[:3])}{', ...' if len(unread) > 3 else ''} in {image_dir}): "
            "the frames stage's images are missing or damaged. Delete the work/frames folder and run again."
        )
    featureless = [n for n, k in keypoints.items() if k < 100]
    if len(featureless) > 0.5 * len(names):
        raise ReconstructionError(
            f"{len(featureless)} of {len(names)} frames have fewer than 100 SIFT features: the video is featureless "
            "(blank walls, darkness, motion blur). Film textured surfaces, add light, or put posters/markers on plain walls."
        )

    start = time.perf_counter()
    matching = matching_options(conf)
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = conf.overlap
    pairing.quadratic_overlap = conf.quadratic_overlap
    pairing.num_threads = conf.num_threads
    verification = pycolmap.TwoViewGeometryOptions()
    verification.compute_relative_pose = conf.chain_max_deg > 0
    seed_options(verification, conf.seed)
    pycolmap.match_sequential(database, matching_options=matching, pairing_options=pairing, verification_options=verification, device=pycolmap.Device.cpu)
    calibration = _calibrate_focal(conf, database, names, out_dir) if conf.calibrate_focal else None
    rotation_focal = _focal_from_rotation(conf, database, names, calibration) if conf.focal_from_rotation else None
    pair_check = _check_pairs_against_chain(conf, database, names) if conf.chain_max_deg > 0 else None
    with pycolmap.Database.open(str(database)) as db:
        _, inliers = db.read_two_view_geometry_num_inliers()
    verified = sum(1 for n in inliers if n >= MIN_PAIR_INLIERS)
    if verified < len(names) - 1:
        raise ReconstructionError(
            f"only {verified} frame pairs with {MIN_PAIR_INLIERS}+ geometrically verified matches for {len(names)} frames: "
            "too few matches between consecutive frames. "
            "Move more slowly (more overlap between frames), keep more frames (--frames), or raise sfm.overlap."
        )

    timings["match_s"] = time.perf_counter() - start
    start = time.perf_counter()
    loop_check = _check_loops_against_chain_model(conf, database, image_dir, names, out_dir) if conf.loop_check_px > 0 else None
    if loop_check is not None:
        timings["loop_check_s"] = time.perf_counter() - start
        start = time.perf_counter()
    model_root = out_dir / "models"
    models = _map(conf, database, image_dir, model_root)
    if not models:
        raise ReconstructionError(
            f"{conf.mapper} mapping found no initial pair: the camera barely translates or the scene is too far. "
            "Walk while filming (sideways or forward motion; turning on the spot is fine between stretches of walking, not instead of them)."
        )
    timings["map_s"] = time.perf_counter() - start
    best = max(models.values(), key=lambda r: r.num_reg_images())
    registered = best.num_reg_images()
    if registered < conf.min_model_frames_ratio * len(names):
        raise ReconstructionError(
            f"the largest model registers {registered} of {len(names)} frames (need {conf.min_model_frames_ratio:.0%}): "
            "the video breaks into disconnected pieces. Film one continuous, slow pass with overlapping views."
        )
    focal_per_frame = None
    if conf.refine_focal_per_frame:
        start = time.perf_counter()
        best, focal_per_frame = _refine_focal_per_frame(conf, best, out_dir)
        timings["focal_per_frame_s"] = time.perf_counter() - start
    model_dir = out_dir / MODEL_DIR
    shutil.rmtree(model_dir, ignore_errors=True)
    model_dir.mkdir()
    best.write(str(model_dir))
    shutil.rmtree(model_root)
    camera = median_focal_camera(best)
    summary = {
        "frames_total": len(names),
        "frames_registered": registered,
        "points": best.num_points3D(),
        "mean_reprojection_error_px": best.compute_mean_reprojection_error(),
        "models_found": len(models),
        "camera": _camera_summary(camera),
        "initial_focal_px": pycolmap.ImageReaderOptions().default_focal_length_factor * max(camera.width, camera.height),
        "timings": timings,
        "pair_check": pair_check,
        "focal_calibration": calibration,
        "rotation_focal": rotation_focal,
        "loop_check": loop_check,
        "focal_per_frame": focal_per_frame,
        "mapper": conf.mapper,
        "made_by": made_by,
    }
    summary_file.write_text(json.dumps(summary, indent=1))
    _log.info("sfm: %d/%d frames, %d points, %.2f px", registered, len(names), summary["points"], summary["mean_reprojection_error_px"])
    return summary_file


def _map(conf: SfmConfig, database: Path, image_dir: Path, model_root: Path) -> dict:
    """The models ``conf.mapper`` makes of ``database`` (written under ``model_root``, emptied first), by id."""
    import pycolmap

    if conf.mapper not in ("incremental", "global"):
        raise ReconstructionError(f"sfm.mapper {conf.mapper!r}: use 'incremental' or 'global'")
    shutil.rmtree(model_root, ignore_errors=True)
    model_root.mkdir(parents=True)
    global_ = conf.mapper == "global"
    options = pycolmap.GlobalPipelineOptions() if global_ else pycolmap.IncrementalPipelineOptions()
    options.num_threads = conf.num_threads
    if not global_:
        options.ba_global_frames_ratio = options.ba_global_points_ratio = conf.ba_global_ratio
    seed_options(options, conf.seed)
    mapping = pycolmap.global_mapping if global_ else pycolmap.incremental_mapping
    return mapping(database, image_dir, model_root, options=options)


def _refine_focal_per_frame(conf: SfmConfig, model, out_dir: Path) -> tuple[object, dict]:
    """``model`` with its one shared camera split into one camera per registered image (each starting at the shared
    focal length, its principal point and distortion held), bundle-adjusted with every camera's focal length free;
    returns the model kept and what was done. The shared model is kept when a frame's focal moves more than
    ``conf.focal_per_frame_max_change`` from the shared one (a focal the frame's points do not hold).

    A phone's focal length breathes (autofocus, stabilisation; the phone-like family's 1 % rms over ~3 s): with one
    focal for all, each frame trades its focal error against its distance to what it sees (zoom against dolly), and
    its centre lands off along its optical axis by about depth x focal error (2-3 cm at 2.5 m and 1 %). COLMAP's
    bundle adjustment takes no prior on the focal, so nothing holds a frame's focal near its neighbours' but its own
    points. The split goes through COLMAP's text format without rigs.txt and frames.txt, which COLMAP reads as one
    rig and one frame per camera and image."""
    import numpy as np
    import pycolmap

    shared = [model.images[i].camera_id for i in model.reg_image_ids()]
    if len(set(shared)) != 1:
        return model, {"refined": False, "reason": "more than one camera"}
    f_shared = float(model.cameras[shared[0]].mean_focal_length())
    text = out_dir / "focal_per_frame"
    shutil.rmtree(text, ignore_errors=True)
    text.mkdir(parents=True)
    model.write_text(str(text))
    camera_line = next(line for line in (text / "cameras.txt").read_text().splitlines() if not line.startswith("#")).split()
    lines = [line for line in (text / "images.txt").read_text().splitlines() if not line.startswith("#")]
    cameras, images = [], []
    for header, points in zip(lines[0::2], lines[1::2]):
        fields = header.split()  # IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME
        fields[8] = fields[0]
        cameras.append(" ".join([fields[0]] + camera_line[1:]))
        images += [" ".join(fields), points]
    (text / "cameras.txt").write_text("\n".join(cameras) + "\n")
    (text / "images.txt").write_text("\n".join(images) + "\n")
    for name in ("rigs.txt", "frames.txt"):
        (text / name).unlink(missing_ok=True)
    split = pycolmap.Reconstruction(str(text))
    shutil.rmtree(text)
    options = pycolmap.BundleAdjustmentOptions()
    options.refine_focal_length = True
    options.refine_principal_point = False
    options.refine_extra_params = False
    options.ceres.solver_options.num_threads = conf.num_threads
    error_before = split.compute_mean_reprojection_error()
    pycolmap.bundle_adjustment(split, options)
    focal = np.array([split.cameras[split.images[i].camera_id].mean_focal_length() for i in split.reg_image_ids()])
    change = float(np.abs(focal / f_shared - 1.0).max())
    kept = change <= conf.focal_per_frame_max_change
    result = {"refined": kept, "shared_focal_px": f_shared, "median_px": float(np.median(focal)), "min_px": float(focal.min()), "max_px": float(focal.max()),
              "max_change": change, "max_change_allowed": conf.focal_per_frame_max_change,
              "reprojection_error_px": [error_before, split.compute_mean_reprojection_error()]}
    _log.info("sfm: a focal length per frame %.1f-%.1f px (shared %.1f px)%s", focal.min(), focal.max(), f_shared,
              "" if kept else f", {100 * change:.1f} % off the shared one: shared kept")
    return (split if kept else model), result


def matching_options(conf: SfmConfig):
    """pycolmap's feature matching options for ``conf``: one matching and verification thread when ``conf.repeatable``
    (a pair's RANSAC draws from the generator of the thread that verifies it, so more threads verify differently from
    one run to the next), else ``conf.num_threads``."""
    import pycolmap

    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = 1 if conf.repeatable else conf.num_threads
    return matching


def seed_options(options, seed: int) -> list[str]:
    """Set every ``random_seed`` in a pycolmap options object, nested ones included, to ``seed``; returns their paths.

    pycolmap's options default every seed to -1 (a seed from the clock), and setting the top-level one leaves the
    nested ones at -1 in the options object: with ``pycolmap.set_random_seed`` and the pipeline's ``random_seed``
    alone, the two-view verification's RANSAC (``TwoViewGeometryOptions.ransac``) still drew its own seed, so the
    verified pairs, and the model, differed from run to run on the same frames (phone room 7: 359 against 358
    verified pairs, 2.742 against 2.733 cm)."""
    found = []

    def walk(obj, fields: dict, prefix: str) -> None:
        for key, value in fields.items():
            if isinstance(value, dict):
                walk(getattr(obj, key), value, f"{prefix}{key}.")
            elif key == "random_seed":
                setattr(obj, key, seed)
                found.append(prefix + key)

    walk(options, options.todict(), "")
    return found


def _positions(db, names: list[str]) -> dict[int, int]:
    """Image id -> the image's place in ``names`` (the video's order of the kept frames)."""
    place = {name: k for k, name in enumerate(names)}
    return {img.image_id: place[img.name] for img in db.read_all_images()}


def _calibrate_focal(conf: SfmConfig, database: Path, names: list[str], out_dir: Path) -> dict:
    """The shared camera's focal length from the view graph of the window pairs (``pycolmap.calibrate_view_graph``: from
    the fundamental matrices of the verified pairs at most ``conf.overlap`` frames apart), written to ``database`` as
    the camera's prior focal length, which the mapper then starts from (its initial pair's geometry is estimated with it).

    Only the window pairs: on family room 6 (repeating textures) the quadratic-overlap pairs, a third of them wrong,
    held the view graph's focal at 772 px (true 515 px) and the model folded."""
    import pycolmap

    copy = out_dir / "calibration.db"
    shutil.copyfile(database, copy)
    with pycolmap.Database.open(str(copy)) as db:
        position = _positions(db, names)
        pair_ids, _ = db.read_two_view_geometries()
        long_range = [pycolmap.pair_id_to_image_pair(pid) for pid in pair_ids]
        long_range = [(a, b) for a, b in long_range if abs(position[a] - position[b]) > conf.overlap]
        for a, b in long_range:
            db.delete_two_view_geometry(a, b)
        before = float(next(iter(db.read_all_cameras())).params[0])
    options = pycolmap.ViewGraphCalibrationOptions()
    seed_options(options, conf.seed)
    ok = bool(pycolmap.calibrate_view_graph(copy, options))
    with pycolmap.Database.open(str(copy)) as db:
        after = float(next(iter(db.read_all_cameras())).params[0])
    copy.unlink()
    if ok:
        _set_prior_focal(database, after)
    _log.info("sfm: focal from the view graph of the window pairs %.1f px (guess %.1f px)%s", after, before, "" if ok else ", calibration failed")
    return {"succeeded": ok, "initial_focal_px": before, "calibrated_focal_px": after, "window": conf.overlap}


def _set_prior_focal(database: Path, focal_px: float) -> None:
    """Write ``focal_px`` into the database's shared camera as its prior focal length (the mapper starts from it)."""
    import pycolmap

    with pycolmap.Database.open(str(database)) as db:
        camera = next(iter(db.read_all_cameras()))
        params = camera.params.copy()
        params[camera.focal_length_idxs()] = focal_px
        camera.params = params
        camera.has_prior_focal_length = True
        db.update_camera(camera)


def _focal_from_rotation(conf: SfmConfig, database: Path, names: list[str], calibration: dict | None) -> dict:
    """The focal length from the turning window pairs' homographies (reconstruct.focal), written to ``database`` as the
    camera's prior where the view graph gave none (``calibration`` None, failed, or within ``conf.rotation_focal_keep``
    of the guess) and at least ``conf.rotation_focal_min_pairs`` pairs constrain it."""
    import pycolmap

    from reconstruct.focal import focal_from_rotations

    with pycolmap.Database.open(str(database)) as db:
        position = _positions(db, names)
        camera = next(iter(db.read_all_cameras()))
        guess = float(camera.params[camera.focal_length_idxs()[0]])
        principal = [float(camera.params[k]) for k in camera.principal_point_idxs()]
        pair_ids, geometries = db.read_two_view_geometries()
        homographies = []
        for pair_id, geometry in zip(pair_ids, geometries):
            a, b = pycolmap.pair_id_to_image_pair(pair_id)
            if abs(position[a] - position[b]) <= conf.overlap and len(geometry.inlier_matches) >= MIN_PAIR_INLIERS and geometry.H is not None:
                homographies.append(np.asarray(geometry.H, float))
    side = max(camera.width, camera.height)
    found = focal_from_rotations(homographies, principal, (0.3 * side, 3.0 * side))
    calibrated = calibration is not None and calibration["succeeded"] and abs(calibration["calibrated_focal_px"] / calibration["initial_focal_px"] - 1.0) > conf.rotation_focal_keep
    used = not calibrated and found["focal_px"] is not None and found["kept"] >= conf.rotation_focal_min_pairs
    if used:
        _set_prior_focal(database, found["focal_px"])
    reason = "the view graph's focal kept" if calibrated else ("used" if used else f"only {found['kept']} window pairs constrain it (need {conf.rotation_focal_min_pairs})")
    _log.info("sfm: focal from %d of %d turning window pairs %s px (prior before %.1f px): %s", found["kept"], found["pairs"],
              "none" if found["focal_px"] is None else f"{found['focal_px']:.1f}", guess, reason)
    return {"focal_px": found["focal_px"], "pairs": found["pairs"], "kept": found["kept"], "spread": found["spread"], "prior_before_px": guess, "used": used, "reason": reason}


def _check_loops_against_chain_model(conf: SfmConfig, database: Path, image_dir: Path, names: list[str], out_dir: Path) -> dict:
    """Delete from ``database`` the verified long-range pairs (more than ``conf.overlap`` frames apart in ``names``,
    the video's order) whose inlier matches disagree with a first model mapped from the window pairs alone; returns
    what was checked and deleted.

    The first model is the chain of nearby pairs made consistent (each frame's pose from its neighbours, by PnP), with
    its refined camera: the poses the chained relative poses give, with one scale. A long-range pair keeps its place
    when at least ``conf.loop_check_min_share`` of its inliers lie within ``conf.loop_check_px`` of the epipolar
    geometry of those two poses (reconstruct.pairs.agreeing_share); where the two centres nearly coincide (a turn on
    the spot: baseline under 1 % of the scene's size) the rotation's homography must carry the matches instead. Where
    the window pairs map into several models (a turn on the spot wider than the view can break their chain), the
    largest is the check; a pair with a frame it did not register is kept (nothing to check it against).
    ``chain_models`` lists the models' sizes.
    """
    import numpy as np
    import pycolmap

    chain_db = out_dir / "chain.db"
    shutil.copyfile(database, chain_db)
    with pycolmap.Database.open(str(database)) as db:
        position = _positions(db, names)
        image_name = {img.image_id: img.name for img in db.read_all_images()}
        pair_ids, geometries = db.read_two_view_geometries()
    long_range = []
    for pid, g in zip(pair_ids, geometries):
        a, b = pycolmap.pair_id_to_image_pair(pid)
        if len(g.inlier_matches) >= MIN_PAIR_INLIERS and abs(position[a] - position[b]) > conf.overlap:
            long_range.append((pid, g))
    with pycolmap.Database.open(str(chain_db)) as db:
        for pid, _ in long_range:
            db.delete_two_view_geometry(*pycolmap.pair_id_to_image_pair(pid))
    models = _map(conf, chain_db, image_dir, out_dir / "chain_models")
    chain_db.unlink()
    shutil.rmtree(out_dir / "chain_models", ignore_errors=True)
    result = {"window": conf.overlap, "max_px": conf.loop_check_px, "min_share": conf.loop_check_min_share, "long_range_pairs": len(long_range),
              "chain_models": sorted((m.num_reg_images() for m in models.values()), reverse=True), "chain_model_registered": 0, "unchecked": 0, "rejected": []}
    if not models:
        result["unchecked"] = len(long_range)
        return result
    result["chain_model_registered"] = result["chain_models"][0]
    # Only the largest: checking in the smaller ones too was tried (with a 1.3 global-adjustment ratio) and not shown to help.
    check = _ChainModel(max(models.values(), key=lambda r: r.num_reg_images()))
    rejected = []
    with pycolmap.Database.open(str(database)) as db:
        for pid, g in long_range:
            id1, id2 = pycolmap.pair_id_to_image_pair(pid)
            if image_name[id1] not in check.by_name or image_name[id2] not in check.by_name:
                result["unchecked"] += 1
                continue
            matches = np.asarray(g.inlier_matches)
            share = check.agreeing_share(image_name[id1], image_name[id2], np.asarray(db.read_keypoints(id1))[matches[:, 0], :2].astype(float),
                                         np.asarray(db.read_keypoints(id2))[matches[:, 1], :2].astype(float), conf.loop_check_px)
            if share < conf.loop_check_min_share:
                db.delete_two_view_geometry(id1, id2)
                rejected.append([image_name[id1], image_name[id2], round(share, 3)])
    result["rejected"] = sorted(rejected)
    _log.info("sfm: %d long-range pairs checked against the largest model of the window pairs (%s frames), %d deleted",
              len(long_range) - result["unchecked"], "+".join(map(str, result["chain_models"])), len(rejected))
    return result


class _ChainModel:
    """One model of the window pairs, as the loop check asks it: the poses it gives two frames, with its camera."""

    def __init__(self, model) -> None:
        self.by_name = {im.name: im for im in model.images.values()}
        self.camera = next(iter(model.cameras.values()))
        self.focal = float(self.camera.mean_focal_length())
        centres = np.array([im.projection_center() for im in self.by_name.values()])
        xyz = np.array([p.xyz for p in model.points3D.values()]).reshape(-1, 3)
        self.scene_size = float(np.median(np.linalg.norm(xyz - np.median(centres, axis=0), axis=1))) if len(xyz) else 1.0

    def agreeing_share(self, name1: str, name2: str, pixels1: np.ndarray, pixels2: np.ndarray, max_px: float) -> float:
        """Share of the matches (pixels (M, 2) in each image) within ``max_px`` of the epipolar geometry this model gives
        the two frames; where their centres nearly coincide (a turn on the spot: a baseline under 1 % of the scene's
        size), of the rotation's homography (reconstruct.pairs)."""
        X_21 = self.by_name[name2].cam_from_world() * self.by_name[name1].cam_from_world().inverse()
        R_21, t_21 = np.asarray(X_21.rotation.matrix()), np.asarray(X_21.translation)
        x1, x2 = self.camera.cam_from_img(pixels1), self.camera.cam_from_img(pixels2)
        if np.linalg.norm(t_21) < 0.01 * self.scene_size:
            return pairs.rotation_agreeing_share(x1, x2, R_21, self.focal, max_px)
        return pairs.agreeing_share(x1, x2, R_21, t_21, self.focal, max_px)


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
        position = _positions(db, names)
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
