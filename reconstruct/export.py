"""Stage 5: the scene folder (scene.yaml + textured OBJ meshes) in the teacher_drake.world.scene format.

Free-standing obstacles keep the shape the obstacles stage fitted (box,
cylinder or convex prism); each wall becomes a 0.1 m thick box behind its
plane. Every obstacle and the floor carry a mesh textured from the frames
(reconstruct.texture), shown instead of the generated visual. World frame W:
metres, z up, floor at z = 0.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np

from reconstruct.config import TextureConfig
from reconstruct.frames import IMAGES_DIR
from reconstruct.obstacles.walls import WALL_THICKNESS_M
from reconstruct.texture import Prism, write_textured_floor, write_textured_prism

_log = logging.getLogger(__name__)


def wall_box(wall: dict) -> dict:
    """Box parameters (center, size, yaw, footprint) of a wall segment, thickness WALL_THICKNESS_M behind its plane."""
    p1, p2, n = (np.asarray(wall[k], float) for k in ("p1", "p2", "normal"))
    length = float(np.linalg.norm(p2 - p1))
    yaw = float(np.arctan2(*(p2 - p1)[::-1]))
    center = 0.5 * (p1 + p2) - 0.5 * WALL_THICKNESS_M * n
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[-length, -WALL_THICKNESS_M], [length, -WALL_THICKNESS_M], [length, WALL_THICKNESS_M], [-length, WALL_THICKNESS_M]]) / 2
    footprint = local @ np.array([[c, s], [-s, c]]) + center
    return {"center": center, "size": (length, WALL_THICKNESS_M), "yaw": yaw, "footprint": footprint}


def flat_lighting():
    """Lights that show baked textures at about their own brightness from any side.

    The textures already hold the room's light. Eight horizontal directional
    lights 45 deg apart give every vertical face a summed Lambert factor of
    2.41-2.61 (so intensity 0.4 each: 0.97-1.04), and one light straight down
    gives the floor and tops 1.0; no headlight, so shading never follows the camera.
    """
    from teacher_drake.world.scene import Light, Lighting

    horizontal = tuple(Light(direction=(float(np.cos(a)), float(np.sin(a)), 0.0), intensity=0.4) for a in np.arange(8) * np.pi / 4)
    return Lighting(lights=horizontal + (Light(direction=(0.0, 0.0, -1.0), intensity=1.0),), headlight=0.0)


def scene_obstacles(geometry: dict) -> list[dict]:
    """Every obstacle of the scene as a dict: name, kind ('object' or 'wall'), shape, footprint, height and shape parameters."""
    out = []
    for k, ob in enumerate(geometry["obstacles"]):
        out.append({"name": f"obstacle_{k}", "kind": "object", **ob})
    for k, wall in enumerate(geometry["walls"]):
        box = wall_box(wall)
        out.append({"name": f"wall_{k}", "kind": "wall", "shape": "box", "footprint": box["footprint"].tolist(), "height": wall["height"],
                    "center": box["center"].tolist(), "size": list(box["size"]), "yaw": box["yaw"], "radius": 0.0})
    return out


def main(conf: TextureConfig, name: str, frames_json: Path, sfm_dir: Path, align_json: Path, geometry_json: Path, out_dir: Path) -> Path:
    """Write ``out_dir/scene.yaml`` and its meshes; returns the scene.yaml path (skips if it exists and is
    newer than ``geometry_json``, i.e. made from this geometry)."""
    from reconstruct.align import load_world_model
    from teacher_drake.world.scene import SCENE_FILE, Floor, Obstacle, Scene, save_scene

    out_dir = Path(out_dir)
    scene_file = out_dir / SCENE_FILE
    if scene_file.is_file() and scene_file.stat().st_mtime >= Path(geometry_json).stat().st_mtime:
        _log.info("scene: %s exists, skipping", scene_file)
        return scene_file
    out_dir.mkdir(parents=True, exist_ok=True)
    world_model = load_world_model(sfm_dir, align_json)
    geometry = json.loads(Path(geometry_json).read_text())
    image_dir = Path(frames_json).parent / IMAGES_DIR
    images = [cv2.imread(str(image_dir / n)) for n in world_model.names]
    items = scene_obstacles(geometry)
    prisms = [Prism(np.asarray(ob["footprint"], float), float(ob["height"])) for ob in items]
    obstacles = []
    for k, ob in enumerate(items):
        mesh = write_textured_prism(out_dir, ob["name"], prisms[k].footprint, prisms[k].height, world_model, images, prisms, k, conf)
        shape_args = {"center": tuple(ob["center"]), "yaw": ob["yaw"], "size": tuple(ob["size"]), "radius": ob["radius"]}
        if ob["shape"] == "prism":
            shape_args = {"vertices": tuple(tuple(v) for v in ob["footprint"])}
        obstacles.append(Obstacle(name=ob["name"], shape=ob["shape"], height=float(ob["height"]), mesh=mesh, color=(1.0, 1.0, 1.0), **shape_args))
    boundary = np.asarray(geometry["boundary"], float)
    floor_mesh = write_textured_floor(out_dir, "floor", boundary, world_model, images, prisms, conf)
    scene = Scene(
        name=name,
        boundary=tuple(tuple(p) for p in boundary.tolist()),
        obstacles=tuple(obstacles),
        floor=Floor(color=(1.0, 1.0, 1.0), mesh=floor_mesh),
        lighting=flat_lighting(),
        description="Reconstructed from a video by dcbf reconstruct (see reconstruction_report.json).",
    )
    return save_scene(scene, out_dir)
