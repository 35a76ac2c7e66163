"""The small RGB network shared by the learned nominal policies (IL, and the SAC actor/critics in ``rl``).

Input: the three-frame history as one uint8 image (9, H, W) (``base.frames_chw``),
scaled to [0, 1] by the caller, and the state features (4,) of
``base.state_features``. Output: a feature vector. The convolution stack ends in
an adaptive pool to a fixed 3 x 6 grid, so any camera size works and the
features keep where in the image things are (left/right matters for steering).

Actions of learned policies live in the unit box [-1, 1]^2 and map affinely to
a in [a_min, a_max], omega in [-omega_max, omega_max] (``unit_to_command``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.base import STATE_FEATURES

POOL_GRID = (3, 6)


class ImageEncoder(nn.Module):
    """float (B, 9, H, W) in [0, 1] -> (B, features)."""

    def __init__(self, channels: int = 9, width: int = 32, features: int = 128):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(channels, width // 2, 5, stride=2, padding=2),
            nn.ReLU(),
            nn.Conv2d(width // 2, width, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(width, width, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(POOL_GRID),
            nn.Flatten(),
            nn.Linear(width * POOL_GRID[0] * POOL_GRID[1], features),
            nn.ReLU(),
        )
        self.features = features

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)


class BCNet(nn.Module):
    """Behaviour-cloning network: (image uint8 (B, 9, H, W), state (B, 4)) -> unit action (B, 2) in [-1, 1]."""

    def __init__(self, width: int = 32, features: int = 128, hidden: int = 128):
        super().__init__()
        self.encoder = ImageEncoder(width=width, features=features)
        self.head = nn.Sequential(nn.Linear(features + STATE_FEATURES, hidden), nn.ReLU(), nn.Linear(hidden, 2), nn.Tanh())

    def forward(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.encoder(image.float() / 255.0), state], dim=1))


def unit_to_command(x: np.ndarray, limits: RobotLimits) -> np.ndarray:
    """Unit action (..., 2) in [-1, 1] -> command (a m/s^2, omega rad/s), affine per axis."""
    x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
    a = limits.a_min + 0.5 * (x[..., 0] + 1.0) * (limits.a_max - limits.a_min)
    return np.stack([a, x[..., 1] * limits.omega_max], axis=-1)


def command_to_unit(u: np.ndarray, limits: RobotLimits) -> np.ndarray:
    """Inverse of ``unit_to_command`` (commands outside the bounds are clipped first), float32 (..., 2)."""
    u = np.asarray(u, dtype=float)
    a = np.clip(u[..., 0], limits.a_min, limits.a_max)
    omega = np.clip(u[..., 1], -limits.omega_max, limits.omega_max)
    unit = np.stack([2.0 * (a - limits.a_min) / (limits.a_max - limits.a_min) - 1.0, omega / limits.omega_max], axis=-1)
    return unit.astype(np.float32)
