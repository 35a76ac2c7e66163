"""The scene checker shipped with the package (``dcbf scene validate``), the same checks the tests use.

``scene_problems`` lists everything wrong with a loaded scene, each as one
sentence naming the offending item; ``validate_scene`` loads a scene file
(unknown keys and wrong types are errors there) and raises SceneError with all
problems at once.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from teacher_drake.world.scene import SHAPES, Scene, SceneError, load_scene
from teacher_drake.world.scene_geometry import Footprints, footprint_polygon, is_convex_ccw, polygon_area

ROBOT_CLEARANCE_M = 0.35
"""Free space must hold a disc of this radius (robot 0.25 m + margin) somewhere."""
_FREE_RESOLUTION_M = 0.1


def _check_color(what: str, color: tuple[float, ...], problems: list[str]) -> None:
    if len(color) != 3 or not all(0.0 <= c <= 1.0 for c in color):
        problems.append(f"{what}: colour {color} must be 3 numbers in [0, 1]")


def _check_file(folder: Path, rel: str, what: str, problems: list[str], suffixes: tuple[str, ...]) -> Path | None:
    path = folder / rel
    if not path.is_file():
        problems.append(f"{what}: file {rel!r} not found in {folder}")
        return None
    if path.suffix.lower() not in suffixes:
        problems.append(f"{what}: {rel!r} should be one of {', '.join(suffixes)}")
        return None
    return path


def _check_obj(path: Path, what: str, problems: list[str]) -> None:
    """An OBJ for RenderEngineVtk: faces, normals, and every MTL texture it names present."""
    text = path.read_text(errors="replace")
    if not re.search(r"^f\s", text, re.M):
        problems.append(f"{what}: {path.name} has no faces")
    if not re.search(r"^vn\s", text, re.M):
        problems.append(f"{what}: {path.name} has no normals (vn lines); RenderEngineVtk needs them")
    for mtl in re.findall(r"^mtllib\s+(.+?)\s*$", text, re.M):
        mtl_path = path.parent / mtl
        if not mtl_path.is_file():
            problems.append(f"{what}: material file {mtl!r} named by {path.name} not found")
            continue
        for tex in re.findall(r"^\s*map_Kd\s+(?:-\S+\s+\S+\s+)*(.+?)\s*$", mtl_path.read_text(errors="replace"), re.M):
            if not (mtl_path.parent / tex).is_file():
                problems.append(f"{what}: texture {tex!r} named by {mtl} not found")


def scene_problems(scene: Scene, folder: Path) -> list[str]:
    """Everything wrong with ``scene`` (assets relative to ``folder``); empty when it is valid."""
    problems: list[str] = []
    assets: list[str] = []  # appearance problems: they do not stop the free-space check
    folder = Path(folder)
    if not scene.name.strip():
        problems.append("scene name is empty")
    boundary = np.asarray(scene.boundary, float).reshape(-1, 2) if scene.boundary else np.zeros((0, 2))
    if len(boundary) < 3:
        problems.append("boundary needs at least 3 vertices")
    elif polygon_area(boundary) <= 0.0:
        problems.append("boundary must be counter-clockwise with positive area")
    names = [ob.name for ob in scene.obstacles]
    for dup in sorted({n for n in names if names.count(n) > 1}):
        problems.append(f"obstacle name {dup!r} is used more than once")
    for ob in scene.obstacles:
        what = f"obstacle {ob.name!r}"
        if ob.shape not in SHAPES:
            problems.append(f"{what}: shape {ob.shape!r} is not one of {', '.join(SHAPES)}")
            continue
        if ob.height <= 0.0:
            problems.append(f"{what}: height must be > 0 m")
        if ob.shape == "cylinder" and ob.radius <= 0.0:
            problems.append(f"{what}: cylinder radius must be > 0 m")
        if ob.shape == "box" and min(ob.size) <= 0.0:
            problems.append(f"{what}: box size must be > 0 m on both axes")
        if ob.shape == "prism" and not is_convex_ccw(footprint_polygon(ob)):
            problems.append(f"{what}: prism vertices must form a convex counter-clockwise polygon (>= 3 vertices)")
        if ob.texture_size_m <= 0.0:
            problems.append(f"{what}: texture_size_m must be > 0")
        _check_color(what, ob.color, assets)
        if ob.texture:
            _check_file(folder, ob.texture, what, assets, (".png", ".jpg", ".jpeg"))
        if ob.mesh:
            obj = _check_file(folder, ob.mesh, f"{what} mesh", assets, (".obj",))
            if obj is not None:
                _check_obj(obj, what, assets)
    geometry_ok = not problems
    problems += assets
    floor = scene.floor
    _check_color("floor", floor.color, problems)
    if floor.texture_size_m <= 0.0:
        problems.append("floor: texture_size_m must be > 0")
    if floor.texture:
        _check_file(folder, floor.texture, "floor", problems, (".png", ".jpg", ".jpeg"))
    if floor.mesh:
        obj = _check_file(folder, floor.mesh, "floor mesh", problems, (".obj",))
        if obj is not None:
            _check_obj(obj, "floor", problems)
    cam = scene.camera
    if cam.width <= 0 or cam.height <= 0:
        problems.append(f"camera: image size {cam.width}x{cam.height} must be positive")
    if not 0.0 < cam.fov_x_deg < 180.0:
        problems.append(f"camera: fov_x_deg {cam.fov_x_deg} must lie in (0, 180)")
    if not 0.0 < cam.near_m < cam.far_m:
        problems.append(f"camera: need 0 < near_m < far_m, got {cam.near_m}, {cam.far_m}")
    if cam.mount_height_m <= 0.0:
        problems.append("camera: mount_height_m must be > 0")
    for i, light in enumerate(scene.lighting.lights):
        if light.kind not in ("directional", "point"):
            problems.append(f"light {i}: kind {light.kind!r} must be 'directional' or 'point'")
        if light.intensity < 0.0:
            problems.append(f"light {i}: intensity must be >= 0")
        _check_color(f"light {i}", light.color, problems)
    _check_color("background", scene.lighting.background, problems)
    if geometry_ok:
        _, _, free = Footprints.from_scene(scene).free_grid(_FREE_RESOLUTION_M, ROBOT_CLEARANCE_M)
        if not free.any():
            problems.append(f"free space is empty: no point inside the boundary is {ROBOT_CLEARANCE_M} m clear of obstacles and walls")
    return problems


def validate_scene(path_or_name: str | Path) -> tuple[Scene, Path]:
    """Load and check a scene; returns (scene, folder) or raises SceneError listing every problem."""
    scene, folder = load_scene(path_or_name)
    problems = scene_problems(scene, folder)
    if problems:
        raise SceneError(f"{folder / 'scene.yaml'}: {len(problems)} problem(s):\n  - " + "\n  - ".join(problems))
    return scene, folder
