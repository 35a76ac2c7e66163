"""Video in, scene folder out: the stages chained, with a progress bar over them.

Output folder DIR (a scene folder ``dcbf`` commands accept):
``DIR/scene.yaml`` + meshes and textures, ``DIR/reconstruction_report.json``,
``DIR/map.png``, and the stage outputs under ``DIR/work/`` (frames, sfm,
align, dense, geometry; no dense with ``obstacles.source = 'sparse'``). Each stage skips when its output is complete
and was made by this stage version and config from the same inputs (``made_by``, reconstruct.provenance): a rerun
after a crash or a changed late-stage setting is cheap, and a changed early setting redoes its stage and everything
after it.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import cv2
import numpy as np

from reconstruct import align, dense, export, frames, obstacles, quality, sfm
from reconstruct.config import ReconstructConfig
from reconstruct.geometry import X_WC_from_cam_from_world
from reconstruct.report import draw_map
from teacher_drake.progress import progress

_log = logging.getLogger(__name__)
REPORT_JSON = "reconstruction_report.json"
MAP_PNG = "map.png"


def run(conf: ReconstructConfig, video: Path, out_dir: Path, quiet: bool = False) -> Path:
    """Reconstruct ``video`` into the scene folder ``out_dir``; returns the report path.

    Raises reconstruct.errors.ReconstructionError (cause and remedy in the message)
    when the video cannot give a twin, and its subclass LowQualityError when the
    twin fails a quality gate (reconstruct.quality) and ``conf.quality.accept_low_quality``
    is off; the stage outputs under ``work/`` stay, so a rerun that accepts it is quick.
    """
    video, out_dir = Path(video), Path(out_dir)
    work = out_dir / "work"
    paths: dict[str, Path] = {}

    def stage(name: str, make) -> tuple[str, object]:
        return name, lambda: paths.__setitem__(name, make())

    use_dense = conf.obstacles.source == "dense"
    stages = (
        stage("frames", lambda: frames.main(conf.frames, video, work / "frames")),
        stage("sfm", lambda: sfm.main(conf.sfm, paths["frames"], work / "sfm")),
        stage("align", lambda: align.main(conf.scale, paths["frames"], work / "sfm", work / "align")),
        *((stage("dense", lambda: dense.main(conf.dense, paths["frames"], work / "sfm", paths["align"], work / "dense")),) if use_dense else ()),
        stage("obstacles", lambda: obstacles.main(conf.obstacles, work / "sfm", paths["align"], work / "geometry", paths.get("dense"), conf.fusion)),
        stage("scene", lambda: export.main(conf.texture, conf.scene_name, paths["frames"], work / "sfm", paths["align"], paths["obstacles"], out_dir)),
    )
    timings: dict[str, float] = {}
    gate: dict = {}
    for name, do in progress(stages, desc="reconstruct", quiet=quiet):
        start = time.perf_counter()
        do()
        timings[name] = time.perf_counter() - start
        if name == "align":
            # The model's own checks first: a broken model is refused before the dense stage spends minutes on it.
            quality_gate(conf, paths["sfm"], paths["align"], None, log=False)
        if name == "obstacles":
            gate = quality_gate(conf, paths["sfm"], paths["align"], paths["obstacles"])
    return write_report(video, paths, align.load_world_model(work / "sfm", paths["align"]), timings, out_dir, gate)


def quality_gate(conf: ReconstructConfig, sfm_json: Path, align_json: Path, geometry_json: Path | None, log: bool = True) -> dict:
    """Run the quality checks on the SfM, align and (when ``geometry_json`` is given) obstacles outputs, before the
    textured scene is written; returns the report's ``quality`` section.

    Raises reconstruct.errors.LowQualityError (each failed check, its cause and a remedy)
    unless ``conf.quality.accept_low_quality``; then failures are logged as warnings (when ``log``).
    """
    geometry = json.loads(Path(geometry_json).read_text()) if geometry_json is not None else None
    all_checks = quality.checks(conf.quality, json.loads(Path(sfm_json).read_text()), json.loads(Path(align_json).read_text()), conf.scale.aruco_size_m > 0,
                                coverage=geometry["coverage"] if geometry else None, geometry=geometry)
    quality.enforce(all_checks, conf.quality.accept_low_quality)
    for c in all_checks:
        if log and not c.passed:
            _log.warning("quality: %s = %.3g fails (needs %s %.3g): %s; accepted (--accept-low-quality)", c.name, c.value, c.comparison, c.threshold, c.cause)
    return quality.section(all_checks, conf.quality.accept_low_quality)


def write_report(video: Path, paths: dict[str, Path], world_model, timings: dict[str, float], out_dir: Path, quality_section: dict) -> Path:
    """Write reconstruction_report.json and map.png into ``out_dir``; returns the report path.

    Everything spatial is in the scene's W (metres, z up, floor z = 0);
    ``frame_index`` counts decoded video frames from 0.
    """
    frames_info = json.loads(paths["frames"].read_text())
    sfm_info = json.loads(paths["sfm"].read_text())
    align_info = json.loads(paths["align"].read_text())
    geometry = json.loads(paths["obstacles"].read_text())
    items = export.scene_obstacles(geometry)
    report = {
        "video": str(video),
        "frame": "W: metres, z up, floor at z = 0; frame_index counts decoded video frames from 0",
        "timings_s": timings,
        "frames": {"decoded": frames_info["num_decoded"], "kept": len(frames_info["frames"]), "registered": sfm_info["frames_registered"]},
        "sfm": {"points": sfm_info["points"], "mean_reprojection_error_px": sfm_info["mean_reprojection_error_px"], "camera": sfm_info["camera"]},
        "scale": align_info["scale"],
        "floor": align_info["floor"],
        "camera_height_m": align_info["camera_height_m"],
        "marker": align_info.get("marker"),
        "quality": quality_section,
        "cameras": camera_poses(world_model),
        "obstacles": [{"name": ob["name"], "kind": ob["kind"], "shape": ob["shape"], "footprint": ob["footprint"], "height": ob["height"],
                       "one_sided": bool(ob.get("one_sided", False)), "observed_share": ob.get("observed_share"), "back_inferred": ob.get("back_inferred"),
                       "inferred_area_m2": ob.get("inferred_area_m2"), "top_seen": ob.get("top_seen")} for ob in items],
        "observed": geometry.get("observed"),
        "walls": geometry["walls"],
        "boundary": geometry["boundary"],
        "free_area_m2": geometry["free_area_m2"],
        "scene": paths["scene"].name,
        "map": MAP_PNG,
    }
    free = cv2.imread(str(paths["obstacles"].parent / obstacles.FREE_SPACE_PNG), cv2.IMREAD_GRAYSCALE) > 0
    scale = align_info["scale"]
    title = f"{video.name}: {report['frames']['registered']}/{report['frames']['kept']} frames, scale from {scale['source']} (+-{100 * scale['rel_uncertainty']:.1f}%)"
    draw_map(out_dir / MAP_PNG, world_model.points, world_model.centers, geometry, free, title=title)
    path = out_dir / REPORT_JSON
    path.write_text(json.dumps(report, indent=1, default=_plain))
    _log.info("reconstruct: wrote %s, %s and %s", paths["scene"], path, out_dir / MAP_PNG)
    return path


def camera_poses(world_model) -> list[dict]:
    """Per registered frame: frame_index, center [x, y, z] (m) and X_WC (4x4, the pose to render the twin from), all in W."""
    poses = []
    for f, cam_from_world in zip(world_model.frame_indices, world_model.cam_from_world):
        X_WC = X_WC_from_cam_from_world(cam_from_world)
        poses.append({"frame_index": int(f), "center": X_WC[:3, 3].tolist(), "X_WC": X_WC.tolist()})
    return poses


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
