"""Scene files: the typed description of a world, shared by built-in and reconstructed scenes.

A scene is a folder holding ``scene.yaml`` plus the textures and meshes it names
(paths relative to the folder). ``reconstruct/`` writes this format,
``teacher_drake/`` reads it; nothing else passes between the two.

Frames: world frame W, z up, floor at z = 0, metres and radians. Every obstacle
is a vertical prism standing on the floor: its footprint (disc, oriented box or
convex polygon in the W x-y plane) extruded to ``height``. The footprint is the
collision geometry; the visual geometry is generated from it (textured with
``texture``) unless ``mesh`` names a textured OBJ (vertices in W) to show instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from teacher_drake.config import ConfigError, load_yaml, save_yaml

SCENE_FILE = "scene.yaml"
BUILTIN_DIR = Path(__file__).parent / "scenes"
SHAPES = ("cylinder", "box", "prism")


class SceneError(ValueError):
    """A scene file is malformed or names something that is not there."""


@dataclass(frozen=True)
class Obstacle:
    """One static obstacle: a footprint in the W x-y plane extruded from z = 0 to ``height``."""

    name: str
    shape: str
    """'cylinder' (uses radius), 'box' (uses size and yaw) or 'prism' (uses vertices)."""
    height: float
    """Top of the obstacle above the floor, m."""
    center: tuple[float, float] = (0.0, 0.0)
    """Footprint centre in W, m (cylinder, box)."""
    yaw: float = 0.0
    """Rotation of the box about +z_W, rad."""
    radius: float = 0.0
    """Cylinder radius, m."""
    size: tuple[float, float] = (0.0, 0.0)
    """Box extents along its own x and y axes, m."""
    vertices: tuple[tuple[float, float], ...] = ()
    """Prism footprint: convex polygon in W, counter-clockwise, m."""
    color: tuple[float, float, float] = (0.6, 0.6, 0.6)
    """Diffuse colour, RGB in [0, 1]; multiplies the texture when one is given."""
    texture: str = ""
    """PNG tiled over the generated visual, relative to the scene folder."""
    texture_size_m: float = 1.0
    """Edge length of one texture tile on the surface, m."""
    mesh: str = ""
    """Optional textured OBJ (vertices in W, m) shown instead of the generated visual."""


@dataclass(frozen=True)
class Floor:
    """The ground plane z = 0."""

    color: tuple[float, float, float] = (0.5, 0.5, 0.5)
    texture: str = ""
    texture_size_m: float = 2.0
    mesh: str = ""
    """Optional textured OBJ replacing the generated floor (reconstructed scenes)."""


@dataclass(frozen=True)
class CameraConfig:
    """The robot's forward-facing RGB camera (defaults like a ZED2 on a small ground robot).

    The camera frame C follows Drake/OpenCV: +z forward, +x right, +y down. It sits
    ``mount_forward_m`` ahead of the robot centre at ``mount_height_m`` above the
    floor, pitched down by ``pitch_deg``.
    """

    width: int = 80
    """Image width, px. 80x40 keeps a 3-frame, 10-layer ResNet student under ~2 ms on one CPU thread."""
    height: int = 40
    """Image height, px."""
    fov_x_deg: float = 110.0
    """Horizontal field of view, degrees (ZED2: 110)."""
    mount_height_m: float = 0.40
    mount_forward_m: float = 0.10
    pitch_deg: float = 0.0
    near_m: float = 0.05
    far_m: float = 30.0


@dataclass(frozen=True)
class Light:
    """A light for RenderEngineVtk, in W."""

    kind: str = "directional"
    """'directional' or 'point'."""
    direction: tuple[float, float, float] = (0.3, 0.2, -1.0)
    """Direction the light travels (directional), W."""
    position: tuple[float, float, float] = (0.0, 0.0, 3.0)
    """Position of a point light, W, m."""
    intensity: float = 1.0
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Lighting:
    lights: tuple[Light, ...] = (Light(),)
    background: tuple[float, float, float] = (0.8, 0.85, 0.9)
    """Colour where no geometry is hit (sky / far walls), RGB in [0, 1]."""
    headlight: float = 0.5
    """Intensity of an extra directional light travelling along the camera's +z, so surfaces facing
    away from the scene lights are not black (0 for none)."""


@dataclass(frozen=True)
class Scene:
    """A whole scene. ``boundary`` is the navigable region; free space is it minus the obstacles."""

    name: str
    boundary: tuple[tuple[float, float], ...]
    """Navigable region: simple polygon in W, counter-clockwise, m."""
    obstacles: tuple[Obstacle, ...] = ()
    floor: Floor = field(default_factory=Floor)
    camera: CameraConfig = field(default_factory=CameraConfig)
    lighting: Lighting = field(default_factory=Lighting)
    description: str = ""


def builtin_scenes() -> list[str]:
    """Names of the scenes shipped with the package."""
    return sorted(p.parent.name for p in BUILTIN_DIR.glob(f"*/{SCENE_FILE}"))


def scene_dir(path_or_name: str | Path) -> Path:
    """Resolve a built-in scene name, a scene folder or a scene.yaml path to its folder."""
    path = Path(path_or_name)
    if path.is_file():
        return path.parent
    if path.is_dir():
        if not (path / SCENE_FILE).is_file():
            raise SceneError(f"{path}: folder has no {SCENE_FILE}")
        return path
    builtin = BUILTIN_DIR / str(path_or_name)
    if (builtin / SCENE_FILE).is_file():
        return builtin
    raise SceneError(f"{path_or_name}: not a scene folder, scene file or built-in scene (built-in: {', '.join(builtin_scenes())})")


def load_scene(path_or_name: str | Path) -> tuple[Scene, Path]:
    """Load a scene; returns it with its folder (asset paths are relative to that folder).

    Raises SceneError for a missing file, an unknown key or a wrong type.
    """
    folder = scene_dir(path_or_name)
    file = folder / SCENE_FILE if not Path(path_or_name).is_file() else Path(path_or_name)
    try:
        return load_yaml(Scene, file), folder
    except ConfigError as err:
        raise SceneError(str(err)) from None


def save_scene(scene: Scene, folder: str | Path) -> Path:
    """Write ``scene`` as ``folder/scene.yaml`` (assets must already be in ``folder``); returns the file."""
    return save_yaml(scene, Path(folder) / SCENE_FILE)
