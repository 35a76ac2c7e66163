"""Build a scene (a digital twin) from a phone video of a room.

Walk slowly through the room filming at chest height, phone tilted a little
down so the floor is in view; textured surfaces help. Output DIR is a scene
folder (scene.yaml + textured meshes) plus reconstruction_report.json and
map.png (top view: points, walls, footprints, camera path, free space).

Metric scale, best first:
  --aruco-size M      side of the black square of a printed ArUco marker (m) seen
                      in the video; dictionary --aruco-dict (default DICT_4X4_50).
                      Print one: python -c "import cv2; d = cv2.aruco.getPredefinedDictionary(
                      cv2.aruco.DICT_4X4_50); cv2.imwrite('marker.png', cv2.aruco.generateImageMarker(d, 0, 600))"
  --known-distance FRAME:X1,Y1,X2,Y2,METRES
                      two pixels (video resolution) of decoded frame FRAME (0-based)
                      that are METRES apart, e.g. 40:102,388,530,371,1.20
  --camera-height M   otherwise the phone is assumed to be M above the floor
                      (least accurate; the report says so).

Quality gates: a twin whose cameras lie below its floor (or spread in height),
whose marker is inconsistent with the model, whose focal length moved far from
the initial guess, or whose floor plane has too few points is refused (exit 1,
each cause and a remedy on stderr) unless --accept-low-quality; the report's
quality section lists every check, its value, threshold and verdict.

Stages write under DIR/work/ and are skipped on rerun when complete.
"""

from __future__ import annotations

import argparse

HELP = "build a scene from a phone video (SfM, gravity, metric scale, obstacles, textures)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("video", help="input video file (anything OpenCV reads: MP4, MOV, or an image pattern like frames/%%06d.png)")
    parser.add_argument("--out", required=True, help="output scene folder")
    parser.add_argument("--config", help="YAML with ReconstructConfig overrides (reconstruct/config.py); unknown keys are errors")
    parser.add_argument("--aruco-size", type=float, metavar="M", help="ArUco marker black-square side, m")
    parser.add_argument("--aruco-dict", metavar="NAME", help="OpenCV ArUco dictionary (default DICT_4X4_50)")
    parser.add_argument("--known-distance", metavar="FRAME:X1,Y1,X2,Y2,METRES", help="two pixels of one frame and their distance, m")
    parser.add_argument("--camera-height", type=float, metavar="M", help="phone height above the floor, m (prior, default 1.4)")
    parser.add_argument("--frames", type=int, metavar="N", help="frames kept from the video (default 120)")
    parser.add_argument("--name", help="scene name (default: the video's file name)")
    parser.add_argument("--accept-low-quality", action="store_true",
                        help="write the twin even when a quality check fails (cameras below the floor, inconsistent marker, "
                             "focal length far from the initial guess, too few floor points); the report's quality section says which")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def build_config(args: argparse.Namespace):
    """ReconstructConfig from the optional --config file with the command-line flags applied on top."""
    from dataclasses import replace
    from pathlib import Path

    from reconstruct.align import parse_known_distance
    from reconstruct.config import ReconstructConfig
    from teacher_drake.config import load_yaml

    conf = load_yaml(ReconstructConfig, args.config) if args.config else ReconstructConfig()
    scale = conf.scale
    if args.aruco_size is not None:
        scale = replace(scale, aruco_size_m=args.aruco_size)
    if args.aruco_dict is not None:
        scale = replace(scale, aruco_dict=args.aruco_dict)
    if args.known_distance is not None:
        parse_known_distance(args.known_distance)  # fail now, not after SfM
        scale = replace(scale, known_distance=args.known_distance)
    if args.camera_height is not None:
        scale = replace(scale, camera_height_m=args.camera_height)
    frames = replace(conf.frames, num_frames=args.frames) if args.frames else conf.frames
    checks = replace(conf.quality, accept_low_quality=True) if args.accept_low_quality else conf.quality
    return replace(conf, scale=scale, frames=frames, quality=checks, scene_name=args.name or Path(args.video).stem)


def run(args: argparse.Namespace) -> int:
    import json
    import logging
    from pathlib import Path

    from reconstruct.errors import ReconstructionError
    from reconstruct.pipeline import run as reconstruct

    log = logging.getLogger("dcbf.reconstruct")
    try:
        conf = build_config(args)
        report_path = reconstruct(conf, Path(args.video), Path(args.out), quiet=args.quiet)
    except (ReconstructionError, ValueError) as err:
        log.error("%s", err)
        return 1
    report = json.loads(report_path.read_text())
    scale = report["scale"]
    objects = sum(1 for ob in report["obstacles"] if ob["kind"] == "object")
    failed = [c["name"] for c in report["quality"]["checks"] if not c["passed"]]
    if failed:
        log.warning("%s: LOW QUALITY twin written (--accept-low-quality): failed %s; see the report's quality section", args.out, ", ".join(failed))
    log.info(
        "%s: %d/%d frames registered, %.2f px reprojection, scale from %s (+-%.1f%%), %d obstacles, %d walls, %.1f m^2 free",
        args.out, report["frames"]["registered"], report["frames"]["kept"], report["sfm"]["mean_reprojection_error_px"],
        scale["source"], 100 * scale["rel_uncertainty"], objects, len(report["walls"]), report["free_area_m2"],
    )
    return 0
