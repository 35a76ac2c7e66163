"""The three built-in scenes, modelled on the published evaluation scenes, and their textures.

- ``outside``: an open plaza with lamp poles, benches, planters, bollards and a kiosk,
  framed by building fronts.
- ``lobby``: a walled hall with pillars, sofas, tables, a reception desk and a corridor.
- ``library``: shelf aisles, reading tables and chairs.

Everything is generated deterministically (fixed seeds), so the shipped files in
``teacher_drake/world/scenes/<name>/`` are reproducible with ``dcbf scene build-builtins``.
Building a scene is pure; ``write_scene`` is the only function touching files.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from teacher_drake.world import textures as tx
from teacher_drake.world.scene import Floor, Light, Lighting, Obstacle, Scene, save_scene

Textures = dict[str, np.ndarray]
"""PNG file name -> uint8 (S, S, 3) RGB."""


def _rect(x0: float, y0: float, x1: float, y1: float) -> tuple[tuple[float, float], ...]:
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def _walls(x0: float, y0: float, x1: float, y1: float, height: float, texture: str, prefix: str = "wall", t: float = 0.3) -> list[Obstacle]:
    """Four walls whose inner faces are the rectangle's edges."""
    cx, cy, w, h = 0.5 * (x0 + x1), 0.5 * (y0 + y1), x1 - x0, y1 - y0
    specs = [
        ("south", (cx, y0 - 0.5 * t), (w + 2 * t, t)),
        ("north", (cx, y1 + 0.5 * t), (w + 2 * t, t)),
        ("west", (x0 - 0.5 * t, cy), (t, h)),
        ("east", (x1 + 0.5 * t, cy), (t, h)),
    ]
    return [Obstacle(f"{prefix}_{n}", "box", height, center=c, size=s, texture=texture, texture_size_m=1.0) for n, c, s in specs]


def outside() -> tuple[Scene, Textures]:
    tex = {
        "paving.png": tx.tiles(11, (0.62, 0.6, 0.55), grout=(0.4, 0.38, 0.35), n=4, checker=0.08),
        "facade_a.png": tx.bricks(12, (0.62, 0.32, 0.22)),
        "facade_b.png": tx.stripes(13, (0.75, 0.75, 0.7), (0.35, 0.42, 0.5), period=16, vertical=True),
        "wood.png": tx.planks(14, (0.55, 0.36, 0.2)),
        "foliage.png": tx.foliage(15),
        "metal.png": tx.noise(16, (0.3, 0.32, 0.35), contrast=0.2),
        "kiosk.png": tx.stripes(17, (0.85, 0.2, 0.15), (0.95, 0.95, 0.9), period=16, vertical=True),
    }
    obs: list[Obstacle] = []
    # building fronts beyond the plaza's edges
    for i, (cx, cy, sx, sy, t) in enumerate(
        [(0.0, 10.5, 26.0, 1.0, "facade_a.png"), (0.0, -10.5, 26.0, 1.0, "facade_b.png"), (-13.5, 0.0, 1.0, 20.0, "facade_b.png"), (13.5, 0.0, 1.0, 20.0, "facade_a.png")]
    ):
        obs.append(Obstacle(f"building_{i}", "box", 6.0, center=(cx, cy), size=(sx, sy), texture=t, texture_size_m=1.5))
    for i, (x, y) in enumerate([(-8, -6), (-8, 6), (0, -6), (0, 6), (8, -6), (8, 6), (-4, 0), (4, 0)]):
        obs.append(Obstacle(f"lamp_{i}", "cylinder", 3.5, center=(float(x), float(y)), radius=0.12, texture="metal.png", texture_size_m=0.5))
    for i, (x, y, yaw) in enumerate([(-6, -3, 0.0), (-6, 3, 0.0), (6, -3, 0.0), (6, 3, 0.0), (-2, -7.5, 0.0), (2, 7.5, 0.0), (10, 0, np.pi / 2)]):
        obs.append(Obstacle(f"bench_{i}", "box", 0.45, center=(float(x), float(y)), size=(1.8, 0.55), yaw=float(yaw), texture="wood.png", texture_size_m=0.6))
    for i, (x, y) in enumerate([(-10, -8), (-10, 8), (10, -8), (10, 8), (-2, 3), (2, -3)]):
        obs.append(Obstacle(f"planter_box_{i}", "box", 0.7, center=(float(x), float(y)), size=(1.2, 1.2), texture="foliage.png", texture_size_m=0.6))
    for i, (x, y) in enumerate([(-3, -3.5), (3, 3.5), (-9, 0)]):
        obs.append(Obstacle(f"planter_round_{i}", "cylinder", 0.6, center=(float(x), float(y)), radius=0.6, texture="foliage.png", texture_size_m=0.6))
    for i, x in enumerate(np.arange(-1.5, 1.6, 1.0)):
        obs.append(Obstacle(f"bollard_{i}", "cylinder", 0.9, center=(float(x), -1.5), radius=0.12, texture="metal.png", texture_size_m=0.3))
    t = np.arange(6) * np.pi / 3
    hexagon = tuple((float(5.5 + 1.1 * np.cos(a)), float(-0.2 + 1.1 * np.sin(a))) for a in t)
    obs.append(Obstacle("kiosk", "prism", 2.6, vertices=hexagon, texture="kiosk.png", texture_size_m=1.0))
    scene = Scene(
        name="outside",
        description="Open plaza with lamp poles, benches, planters, bollards and a kiosk, framed by building fronts.",
        boundary=_rect(-12.0, -9.5, 12.0, 9.5),
        obstacles=tuple(obs),
        floor=Floor(texture="paving.png", texture_size_m=2.0),
        lighting=Lighting(lights=(Light(direction=(0.4, 0.3, -1.0), intensity=0.9), Light(direction=(-0.6, -0.5, -0.4), intensity=0.35)), background=(0.62, 0.75, 0.92), headlight=0.45),
    )
    return scene, tex


def lobby() -> tuple[Scene, Textures]:
    tex = {
        "floor_tiles.png": tx.tiles(21, (0.8, 0.78, 0.72), grout=(0.45, 0.45, 0.45), n=2, checker=0.12),
        "plaster.png": tx.noise(22, (0.85, 0.82, 0.72), contrast=0.15),
        "corridor_wall.png": tx.stripes(23, (0.55, 0.65, 0.75), (0.85, 0.85, 0.8), period=32),
        "marble.png": tx.noise(24, (0.75, 0.75, 0.78), contrast=0.45),
        "sofa.png": tx.noise(25, (0.45, 0.15, 0.15), contrast=0.3),
        "desk.png": tx.planks(26, (0.4, 0.25, 0.15)),
        "foliage.png": tx.foliage(27),
    }
    # hall x in [-10, 6], y in [-7, 7]; corridor x in [6, 14], y in [-1.25, 1.25]
    obs = _walls(-10.0, -7.0, 6.0, 7.0, 3.0, "plaster.png")
    # open the east wall onto the corridor: replace it by two pieces
    obs = [o for o in obs if o.name != "wall_east"]
    obs += [
        Obstacle("wall_east_s", "box", 3.0, center=(6.15, -4.275), size=(0.3, 6.05), texture="plaster.png"),
        Obstacle("wall_east_n", "box", 3.0, center=(6.15, 4.275), size=(0.3, 6.05), texture="plaster.png"),
        Obstacle("corridor_s", "box", 3.0, center=(10.3, -1.4), size=(8.6, 0.3), texture="corridor_wall.png"),
        Obstacle("corridor_n", "box", 3.0, center=(10.3, 1.4), size=(8.6, 0.3), texture="corridor_wall.png"),
        Obstacle("corridor_end", "box", 3.0, center=(14.45, 0.0), size=(0.3, 3.1), texture="corridor_wall.png"),
    ]
    for i, (x, y) in enumerate([(-6, -3.5), (-6, 3.5), (-1, -3.5), (-1, 3.5), (3.5, -3.5), (3.5, 3.5)]):
        shape = {"shape": "cylinder", "radius": 0.35} if i % 2 == 0 else {"shape": "box", "size": (0.7, 0.7)}
        obs.append(Obstacle(f"pillar_{i}", height=3.0, center=(float(x), float(y)), texture="marble.png", texture_size_m=1.0, **shape))  # type: ignore[arg-type]
    obs += [
        Obstacle("sofa_0", "box", 0.8, center=(-8.4, 0.0), size=(0.9, 2.2), texture="sofa.png", texture_size_m=0.5),
        Obstacle("sofa_1", "box", 0.8, center=(-3.5, -6.2), size=(2.2, 0.9), texture="sofa.png", texture_size_m=0.5),
        Obstacle("table_0", "cylinder", 0.45, center=(-6.8, 0.0), radius=0.45, texture="desk.png", texture_size_m=0.5),
        Obstacle("table_1", "cylinder", 0.45, center=(-3.5, -4.9), radius=0.4, texture="desk.png", texture_size_m=0.5),
        Obstacle("reception", "box", 1.1, center=(1.5, 5.6), size=(3.2, 0.8), texture="desk.png", texture_size_m=0.6),
        Obstacle("plant_0", "cylinder", 1.2, center=(5.2, -6.2), radius=0.35, texture="foliage.png", texture_size_m=0.4),
        Obstacle("plant_1", "cylinder", 1.2, center=(-9.3, 6.3), radius=0.35, texture="foliage.png", texture_size_m=0.4),
        Obstacle("bench", "box", 0.45, center=(1.0, 0.0), size=(0.5, 1.8), texture="desk.png", texture_size_m=0.6),
    ]
    boundary = ((-10.0, -7.0), (6.0, -7.0), (6.0, -1.25), (14.3, -1.25), (14.3, 1.25), (6.0, 1.25), (6.0, 7.0), (-10.0, 7.0))
    scene = Scene(
        name="lobby",
        description="Walled lobby with pillars, sofas, tables, a reception desk and a corridor to the east.",
        boundary=boundary,
        obstacles=tuple(obs),
        floor=Floor(texture="floor_tiles.png", texture_size_m=1.2),
        lighting=Lighting(lights=(Light(direction=(0.2, -0.3, -1.0), intensity=0.8), Light(direction=(-0.5, 0.6, -0.4), intensity=0.4)), background=(0.9, 0.9, 0.88), headlight=0.55),
    )
    return scene, tex


def library() -> tuple[Scene, Textures]:
    tex = {
        "carpet.png": tx.noise(31, (0.35, 0.4, 0.55), contrast=0.3),
        "wall_panel.png": tx.planks(32, (0.7, 0.6, 0.45), boards=2),
        "books_a.png": tx.book_spines(33),
        "books_b.png": tx.book_spines(34),
        "table.png": tx.planks(35, (0.5, 0.32, 0.18)),
        "chair.png": tx.noise(36, (0.2, 0.35, 0.25), contrast=0.25),
    }
    obs = _walls(-9.0, -7.0, 9.0, 7.0, 3.0, "wall_panel.png")
    # two blocks of shelf aisles (x in [-8, -0.5] and [3.5, 8]), shelves along y, 1.7 m aisles
    for i, x in enumerate(np.arange(-7.6, -0.5, 2.2)):
        for j, (y0, y1) in enumerate([(-6.0, -1.2), (1.2, 6.0)]):
            obs.append(Obstacle(f"shelf_{i}_{j}", "box", 2.0, center=(float(x), 0.5 * (y0 + y1)), size=(0.5, y1 - y0), texture="books_a.png" if (i + j) % 2 else "books_b.png", texture_size_m=1.0))
    for i, x in enumerate([5.5, 7.7]):
        obs.append(Obstacle(f"shelf_e_{i}", "box", 2.0, center=(x, 3.8), size=(0.5, 4.0), texture="books_b.png", texture_size_m=1.0))
    for i, (x, y) in enumerate([(2.0, -3.5), (5.8, -3.5), (2.0, 3.0)]):
        obs.append(Obstacle(f"table_{i}", "box", 0.75, center=(x, y), size=(1.8, 0.9), texture="table.png", texture_size_m=0.6))
        for k, dy in enumerate([-0.75, 0.75]):
            obs.append(Obstacle(f"chair_{i}_{k}", "box", 0.9, center=(x, y + dy), size=(0.45, 0.45), texture="chair.png", texture_size_m=0.45))
    scene = Scene(
        name="library",
        description="Library with two blocks of shelf aisles, reading tables and chairs.",
        boundary=_rect(-9.0, -7.0, 9.0, 7.0),
        obstacles=tuple(obs),
        floor=Floor(texture="carpet.png", texture_size_m=1.5),
        lighting=Lighting(lights=(Light(direction=(-0.3, 0.2, -1.0), intensity=0.75), Light(direction=(0.6, -0.5, -0.4), intensity=0.4)), background=(0.85, 0.82, 0.75), headlight=0.6),
    )
    return scene, tex


BUILDERS: dict[str, Callable[[], tuple[Scene, Textures]]] = {"outside": outside, "lobby": lobby, "library": library}


def write_scene(scene: Scene, textures: Textures, folder: Path) -> Path:
    """Write ``scene.yaml`` and its texture PNGs into ``folder``; returns the scene file."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, image in textures.items():
        if not cv2.imwrite(str(folder / name), np.ascontiguousarray(image[:, :, ::-1])):
            raise OSError(f"could not write {folder / name}")
    return save_scene(scene, folder)


def write_builtin_scenes(root: Path) -> list[Path]:
    """Generate every built-in scene under ``root/<name>/``; returns the scene files."""
    return [write_scene(*build(), Path(root) / name) for name, build in BUILDERS.items()]
