"""Domain randomisation for sim-to-real: lighting, texture tint, background, camera noise (off by default).

The world draws one appearance per trial from a stream seeded by (scene, seed,
index), so a randomised trial is still reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teacher_drake.world.drake_scene import RenderStyle


@dataclass(frozen=True)
class DomainRandomization:
    enabled: bool = False
    """Off in evaluation; on for data collection meant for a real robot."""
    light_scale: tuple[float, float] = (0.6, 1.4)
    """Range of the factor on every light's intensity."""
    tint: float = 0.15
    """Each colour channel of every static surface is multiplied by a factor in [1 - tint, 1 + tint]."""
    background: float = 0.1
    """Each background channel moves by up to this much, RGB in [0, 1]."""
    camera_noise_std: float = 3.0
    """Standard deviation of Gaussian pixel noise, in uint8 levels."""

    def __post_init__(self) -> None:
        lo, hi = self.light_scale
        if not (0.0 < lo <= hi) or not (0.0 <= self.tint < 1.0) or self.background < 0.0 or self.camera_noise_std < 0.0:
            raise ValueError(f"inconsistent domain randomisation: {self}")


def sample_style(dr: DomainRandomization, rng: np.random.Generator, base_background: tuple[float, float, float] = (0.8, 0.85, 0.9)) -> RenderStyle:
    """One random appearance drawn from ``dr``."""
    tint = tuple(float(t) for t in rng.uniform(1.0 - dr.tint, 1.0 + dr.tint, 3))
    background = tuple(float(c) for c in np.clip(np.asarray(base_background) + rng.uniform(-dr.background, dr.background, 3), 0.0, 1.0))
    return RenderStyle(light_scale=float(rng.uniform(*dr.light_scale)), tint=tint, background=background)  # type: ignore[arg-type]
