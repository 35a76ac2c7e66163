"""Check, render and (re)build scene files.

  dcbf scene validate PATH            list every problem in a scene (exit 1 if any)
  dcbf scene render PATH --out IMG    camera view beside a top-down map
  dcbf scene build-builtins [--out D] regenerate the built-in scenes and their textures

PATH is a built-in scene name (outside, lobby, library), a scene folder or a scene.yaml.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

HELP = "validate, render or rebuild scene files"
_log = logging.getLogger("dcbf.scene")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    p = sub.add_parser("validate", help="check a scene file and its assets")
    p.add_argument("path", help="built-in name, scene folder or scene.yaml")
    p = sub.add_parser("render", help="render a camera view beside a top-down map")
    p.add_argument("path", help="built-in name, scene folder or scene.yaml")
    p.add_argument("--out", type=Path, required=True, help="output image (.png)")
    p.add_argument("--pose", type=float, nargs=3, metavar=("X", "Y", "PSI"), help="robot pose in W (m, m, rad); default: the start of trial 0 of seed 0")
    p.add_argument("--width", type=int, default=480, help="camera view width, px (default 480)")
    p.add_argument("--height", type=int, default=240, help="camera view height, px (default 240)")
    p = sub.add_parser("build-builtins", help="regenerate the built-in scenes (deterministic)")
    p.add_argument("--out", type=Path, default=None, help="root folder (default: the package's scenes folder)")


def render_scene_image(path: str | Path, out: Path, pose: tuple[float, float, float] | None = None, size: tuple[int, int] = (480, 240)) -> Path:
    """Write the robot camera's view at ``pose`` beside a top-down map of the scene to ``out``; returns ``out``."""
    import cv2
    import numpy as np

    from teacher_drake.world.render import SceneRenderer, fov_y_from_x, robot_camera_pose
    from teacher_drake.world.scenarios import sample_trial
    from teacher_drake.world.scene_check import validate_scene
    from teacher_drake.world.topdown import TopDownMap
    from teacher_drake.world.video import compose

    scene, folder = validate_scene(path)
    goal = None
    if pose is None:
        trial = sample_trial(scene, 0, 0)
        pose, goal = trial.start, np.asarray(trial.goal)
    cam = scene.camera
    view = SceneRenderer(scene, folder).render(
        robot_camera_pose(*pose, cam.mount_forward_m, cam.mount_height_m, np.deg2rad(cam.pitch_deg)),
        size[0],
        size[1],
        fov_y_from_x(np.deg2rad(cam.fov_x_deg), *size),
    )
    top = TopDownMap(scene, px_per_m=max(8.0, 400.0 / max(np.ptp(np.asarray(scene.boundary), axis=0))))
    image = compose(view, top.draw(np.array([[*pose, 0.0]]), goal=goal), scene.name)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), image[:, :, ::-1]):
        raise OSError(f"could not write {out}")
    return out


def run(args: argparse.Namespace) -> int:
    from teacher_drake.world.scene import SceneError

    try:
        if args.action == "validate":
            from teacher_drake.world.scene_check import validate_scene

            scene, folder = validate_scene(args.path)
            print(f"{folder}: scene {scene.name!r} is valid ({len(scene.obstacles)} obstacles)")
        elif args.action == "render":
            out = render_scene_image(args.path, args.out, tuple(args.pose) if args.pose else None, (args.width, args.height))
            print(f"wrote {out}")
        else:
            from teacher_drake.world.builtin_scenes import write_builtin_scenes
            from teacher_drake.world.scene import BUILTIN_DIR

            for file in write_builtin_scenes(args.out or BUILTIN_DIR):
                print(f"wrote {file}")
    except SceneError as err:
        _log.error("%s", err)
        return 1
    return 0
