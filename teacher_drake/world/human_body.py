"""The human's appearance: a human-shaped textured body (pure numpy, no Drake).

Frame H: origin on the floor below the human's centre, +x facing forward, +z up.
The body is legs, torso and arms (extruded, textured prisms), a neck and a
low-poly head. Its footprint for collisions is the disc of ``radius_m`` about H.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teacher_drake.world import textures
from teacher_drake.world.scene_geometry import disc_polygon
from teacher_drake.world.visual_mesh import TexturedMesh, merge, prism, uv_sphere

RGB = tuple[float, float, float]

_SKIN_TONES: tuple[RGB, ...] = ((0.96, 0.80, 0.69), (0.88, 0.67, 0.52), (0.72, 0.52, 0.38), (0.55, 0.38, 0.26), (0.36, 0.24, 0.16))


@dataclass(frozen=True)
class HumanBody:
    """Appearance and size of the walking human."""

    height_m: float = 1.75
    """Standing height, m."""
    radius_m: float = 0.25
    """Footprint disc radius used for collisions and distances, m."""
    shirt: RGB = (0.2, 0.35, 0.7)
    trousers: RGB = (0.15, 0.15, 0.2)
    skin: RGB = (0.88, 0.67, 0.52)
    shirt_pattern: str = "stripes"
    """'stripes' or 'noise'."""
    texture_seed: int = 0

    @classmethod
    def sample(cls, rng: np.random.Generator, radius_m: float = 0.25) -> HumanBody:
        """A random body: height 1.55-1.95 m, random clothing colours, pattern and skin tone."""
        return cls(
            height_m=float(rng.uniform(1.55, 1.95)),
            radius_m=radius_m,
            shirt=tuple(float(c) for c in rng.uniform(0.05, 0.95, 3)),  # type: ignore[arg-type]
            trousers=tuple(float(c) for c in rng.uniform(0.05, 0.6, 3)),  # type: ignore[arg-type]
            skin=_SKIN_TONES[int(rng.integers(len(_SKIN_TONES)))],
            shirt_pattern=("stripes", "noise")[int(rng.integers(2))],
            texture_seed=int(rng.integers(2**31)),
        )


@dataclass(frozen=True)
class BodyPart:
    """One textured part of the body, in frame H."""

    name: str
    mesh: TexturedMesh
    texture: np.ndarray
    """uint8 (S, S, 3) RGB tile."""


def body_parts(body: HumanBody) -> tuple[BodyPart, ...]:
    """The textured parts of ``body`` in frame H, one mesh per material (legs, upper body, head)."""
    h = body.height_m
    hip = 0.47 * h
    shoulder = 0.81 * h
    head_r = 0.065 * h
    seed = body.texture_seed
    trousers = textures.noise(seed, body.trousers, size=32, contrast=0.3)
    if body.shirt_pattern == "stripes":
        dark = tuple(0.45 * c for c in body.shirt)
        shirt = textures.stripes(seed + 1, body.shirt, dark, size=32, period=8)  # type: ignore[arg-type]
    else:
        shirt = textures.noise(seed + 1, body.shirt, size=32, contrast=0.5)
    legs, upper = [], []
    for y in (0.09, -0.09):
        legs.append(prism(disc_polygon((0.0, y), 0.075, 12), 0.0, hip, 0.25, smooth_center=np.array([0.0, y])))
        arm_y = 0.19 if y > 0 else -0.19
        arm = disc_polygon((0.0, arm_y), 0.045, 10)
        upper.append(prism(arm, hip - 0.02 * h, shoulder - 0.01 * h, 0.25, smooth_center=np.array([0.0, arm_y])))
    t = np.arange(16) * 2 * np.pi / 16
    torso = np.column_stack([0.11 * np.cos(t), 0.15 * np.sin(t)])
    upper.append(prism(torso, hip, shoulder, 0.25, smooth_center=np.zeros(2)))
    neck = disc_polygon((0.0, 0.0), 0.045, 10)
    skin = textures.noise(seed + 2, body.skin, size=16, contrast=0.1)
    # one mesh per material: fewer render actors, faster frames
    parts = [
        BodyPart("legs", merge(legs), trousers),
        BodyPart("upper_body", merge(upper), shirt),
        BodyPart("head", merge([prism(neck, shoulder, h - 2 * head_r + 0.01, 0.25, smooth_center=np.zeros(2)), uv_sphere(np.array([0.0, 0.0, h - head_r]), head_r)]), skin),
    ]
    return tuple(parts)
