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


@dataclass(frozen=True)
class Solid:
    """One convex part of the body in frame H as the renderer draws it: the prism of ``footprint`` from ``z0`` to
    ``z1`` (a sphere is given by its equator, ``z0`` = ``z1`` at its centre; the crown by a one-point footprint)."""

    name: str
    footprint: np.ndarray
    """(K, 2) convex CCW polygon in H, m (the mesh's own vertices)."""
    z0: float
    """Bottom above the floor, m."""
    z1: float
    """Top above the floor, m."""
    center: np.ndarray
    """(2,) the footprint's centre in H, m (the axis its side normals are smoothed about)."""


@dataclass(frozen=True, eq=False)
class BodyShape:
    """The body's solids and the head's sphere, in frame H (m): what ``body_parts`` meshes and what
    ``teacher_drake.world.visibility`` samples, so the visibility rule sees the body the camera renders. Compared and
    hashed by identity (its fields are arrays), so a layout derived from it can be cached per shape."""

    legs: tuple[Solid, Solid]
    arms: tuple[Solid, Solid]
    torso: Solid
    neck: Solid
    head_center: np.ndarray
    """(3,) centre of the head's sphere in H, m."""
    head_radius: float
    """m."""

    @property
    def solids(self) -> tuple[Solid, ...]:
        """The prisms, then the head's equator (a ``Solid`` with z0 = z1)."""
        c = self.head_center
        equator = Solid("head", disc_polygon((c[0], c[1]), self.head_radius, HEAD_LONGITUDES), float(c[2]), float(c[2]), c[:2].copy())
        return (*self.legs, *self.arms, self.torso, self.neck, equator)

    def head_meridian(self, longitude: float) -> np.ndarray:
        """(HEAD_LATITUDES + 1, 3) the head mesh's vertices on ``longitude`` (rad, in H), pole to pole, m."""
        lat = np.linspace(-0.5 * np.pi, 0.5 * np.pi, HEAD_LATITUDES + 1)
        unit = np.column_stack([np.cos(lat) * np.cos(longitude), np.cos(lat) * np.sin(longitude), np.sin(lat)])
        return self.head_center + self.head_radius * unit


HEAD_LONGITUDES, HEAD_LATITUDES = 12, 8
"""The head's low-poly sphere (``visual_mesh.uv_sphere``): its equator is a 12-gon, its meridians 9 vertices."""


def body_shape(body: HumanBody) -> BodyShape:
    """The solids of ``body`` in frame H (legs 0.075 m, arms 0.045 m and neck 0.045 m in radius, a 0.22 x 0.30 m
    elliptical torso, arms 0.19 m off the centre line, a head 0.065 ``height_m`` in radius)."""
    h = body.height_m
    hip, shoulder, head_r = 0.47 * h, 0.81 * h, 0.065 * h
    legs = tuple(Solid(f"leg_{i}", disc_polygon((0.0, y), 0.075, 12), 0.0, hip, np.array([0.0, y])) for i, y in enumerate((0.09, -0.09)))
    arms = tuple(Solid(f"arm_{i}", disc_polygon((0.0, y), 0.045, 10), hip - 0.02 * h, shoulder - 0.01 * h, np.array([0.0, y]))
                 for i, y in enumerate((0.19, -0.19)))
    t = np.arange(16) * 2 * np.pi / 16
    torso = Solid("torso", np.column_stack([0.11 * np.cos(t), 0.15 * np.sin(t)]), hip, shoulder, np.zeros(2))
    neck = Solid("neck", disc_polygon((0.0, 0.0), 0.045, 10), shoulder, h - 2 * head_r + 0.01, np.zeros(2))
    return BodyShape(legs, arms, torso, neck, np.array([0.0, 0.0, h - head_r]), head_r)  # type: ignore[arg-type]


def body_parts(body: HumanBody) -> tuple[BodyPart, ...]:
    """The textured parts of ``body`` in frame H, one mesh per material (legs, upper body, head), from ``body_shape``."""
    shape = body_shape(body)
    seed = body.texture_seed
    trousers = textures.noise(seed, body.trousers, size=32, contrast=0.3)
    if body.shirt_pattern == "stripes":
        dark = tuple(0.45 * c for c in body.shirt)
        shirt = textures.stripes(seed + 1, body.shirt, dark, size=32, period=8)  # type: ignore[arg-type]
    else:
        shirt = textures.noise(seed + 1, body.shirt, size=32, contrast=0.5)

    def mesh(s: Solid) -> TexturedMesh:
        return prism(s.footprint, s.z0, s.z1, 0.25, smooth_center=s.center)

    skin = textures.noise(seed + 2, body.skin, size=16, contrast=0.1)
    # one mesh per material: fewer render actors, faster frames
    return (
        BodyPart("legs", merge([mesh(s) for s in shape.legs]), trousers),
        BodyPart("upper_body", merge([mesh(s) for s in (*shape.arms, shape.torso)]), shirt),
        BodyPart("head", merge([mesh(shape.neck), uv_sphere(shape.head_center, shape.head_radius, HEAD_LONGITUDES, HEAD_LATITUDES)]), skin),
    )
