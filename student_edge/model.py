"""The RGB-only student safety filter: a shared residual CNN per frame, an action MLP and a visibility head.

Inputs (what the robot has; ``teacher_drake.observation`` names them):

- ``frames``: uint8 (B, 3, H, W, 3), the camera frames t-2D, t-D, t (oldest first), RGB, HWC;
- ``speed``: float32 (B, 1), wheel speed v, m/s;
- ``u_nom``: float32 (B, 2), the nominal command (a m/s^2, omega rad/s).

Output: ``u_safe`` float32 (B, 2), the filtered command, inside the action box
a in [a_min, a_max], omega in [-omega_max, omega_max], intersected with what one control
period T can realise at the current speed, -v/T <= a <= (v_max - v)/T: the box the teacher
filters into (``TeacherConfig.action_box``), so a label never lies outside it.

Architecture (as published): each frame goes through one shared ten-conv-layer
residual CNN (a stride-2 stem, four two-conv residual blocks, a 1x1 projection,
then a linear map of the flattened grid) to a ``feature_dim`` (20) vector; the
last grid has stride 8 (10 x 5 cells at 80 x 40 px), or 4 with ``grid_stride=4``
(block 3 keeps the resolution: 20 x 10 cells, so a person 2-3 px wide at 6 m still
covers half a cell or more); a
three-layer MLP maps the 3 x 20 features, v and u_nom to the command; an auxiliary
visibility head maps the 60 image features alone (never v or u_nom) to a logit
for "human inside the field of view", used only in training.

Two action heads (``StudentConfig.head``):

- ``mlp`` (as published): the three-layer MLP on the 60 features, v and u_nom, residual on u_nom;
- ``safe-set``: a three-layer MLP on the 60 features and v only (never u_nom) predicts K half-planes
  n_k . z >= c_k in normalised action units and a fallback yaw rate (``StudentNet.safe_set``, a named
  ``SafeSet``); the graph projects u_nom onto their intersection with the realisable box exactly, in
  closed form (``student_edge.safe_set.project``): a command inside passes unchanged, an empty set brakes.
  Auxiliary privileged heads (ray log-ranges, the human in the robot frame, and per frame the image
  columns the human covers) train the features and are left out of the graph like the visibility head.

Design choices:

- Preprocessing (uint8 -> float, normalisation, HWC -> CHW) is inside the model, so
  ``torch.onnx.export(net, (frames, speed, u_nom))`` carries it and no robot code
  re-implements it.
- Residual output: u_safe^ = clip(u_nom + s * MLP(.), box(v)), with s the box half-range per
  axis and the last layer zero-initialised, so the untrained net is the pass-through filter
  and learning only has to model the (usually small, often zero) correction of a
  minimal-change filter.
- Training fits the unclipped output (``act(..., clip=False)``): every label lies in the box
  and clipping onto a box never moves a point further from a point inside it, so the
  unclipped error bounds the deployed one, and it keeps a gradient where an overshoot
  would be clipped flat.
- Residual blocks carry no normalisation layer (the net is shallow, and BatchNorm would make
  the training-mode and deployed functions differ); the second conv of each block starts at
  zero, so each block starts as the identity.
- The conv grid has a fixed size for a camera size, so the features keep where things are in
  the image (left/right matters for steering) through a linear map of the flattened grid.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from typing import Any, NamedTuple

import torch
from torch import nn

from student_edge import safe_set
from teacher_drake.limits import STOPPED_SPEED_MPS

N_FRAMES = 3
"""Frames per state: t-2D, t-D, t."""
HEADS = ("mlp", "safe-set")
"""Action heads (``StudentConfig.head``)."""
AUX_HUMAN = 4
"""Outputs of the human auxiliary head: position (x forward, y left) / 5 m and velocity / 1.5 m/s, in the robot frame."""
GRID_STRIDES = (8, 4)
"""Strides of the encoder's last grid, px (``StudentConfig.grid_stride``)."""


class SafeSet(NamedTuple):
    """The safe-set head's prediction for B states (normalised action units, ``student_edge.safe_set``)."""

    normal: torch.Tensor
    """(B, K, 2) unit normals n_k."""
    offset: torch.Tensor
    """(B, K) offsets c_k: the half-plane is n_k . z >= c_k."""
    omega_fallback: torch.Tensor
    """(B, 1) yaw rate of the empty-set fallback, rad/s."""


@dataclass(frozen=True)
class StudentConfig:
    """Architecture and action box of the student (SI units)."""

    image_height: int = 40
    """Camera image height H, px (training reads it from the dataset)."""
    image_width: int = 80
    """Camera image width W, px (training reads it from the dataset)."""
    feature_dim: int = 20
    """Per-frame CNN feature size."""
    width: int = 16
    """CNN channels in every conv layer but the projection."""
    projection_channels: int = 8
    """Channels of the final 1x1 conv whose flattened grid maps linearly to the feature."""
    grid_stride: int = 8
    """Stride of the encoder's last grid, px: 8 (published; the stem and residual blocks 2 and 3 halve the image,
    10 x 5 cells at 80 x 40 px) or 4 (block 3 keeps the resolution: 20 x 10 cells, four times the linear map's inputs).
    The layers and their weights' shapes are the same but for the linear map."""
    hidden: int = 128
    """Width of the action MLP's two hidden layers."""
    vis_hidden: int = 64
    """Width of the visibility head's hidden layer."""
    a_min: float = -2.0
    """Strongest braking, m/s^2."""
    a_max: float = 1.0
    """Strongest acceleration, m/s^2."""
    omega_max: float = 1.5
    """Yaw-rate bound |omega| <= omega_max, rad/s."""
    v_max: float = 1.0
    """Top speed, m/s: the MLP sees v / v_max, and the plant clips the speed to [0, v_max]."""
    control_period_s: float = 0.1
    """T, s: a command is held one control period, so only a in [-v/T, (v_max - v)/T] is realised
    (the teacher's ``TeacherConfig.action_box``); the output is clipped to that box too."""
    deadzone: float = 0.0
    """Correction dead zone per axis (command units): in the deployed output a correction smaller than
    this is set to exactly zero (hard threshold), so a command the net barely moves passes unchanged;
    training fits the raw correction. 0 = off."""
    rest_hold: float = 0.0
    """Hold at rest, m/s^2: below ``teacher_drake.limits.STOPPED_SPEED_MPS`` (0.05 m/s) a deployed acceleration under this becomes the box's lowest (brake
    to rest; 0 at rest), so the head's noise at the box's edge, where the label of a parked robot lies, cannot start
    a creep towards the wall (issue 36); starting from rest then takes a >= rest_hold. Deployed output only (training
    fits the raw output); both heads. 0 = off."""
    pixel_mean: float = 0.5
    """Pixel value (in [0, 1]) subtracted before the CNN."""
    pixel_std: float = 0.25
    """Pixel scale (in [0, 1] units) divided after subtracting the mean."""
    head: str = "mlp"
    """'mlp': the published residual MLP on (features, v, u_nom); 'safe-set': half-planes predicted from
    (features, v) and u_nom projected onto them exactly (``student_edge.safe_set``)."""
    half_planes: int = 4
    """K, half-planes of the safe-set head: the teacher's admissible set is matched by its best 2 rows at IoU
    0.991 (worst state 0.893) and by 4 at 0.999 (worst 0.971) on 3,544 lobby states (issue 23), and the
    projection's cost grows only as (K + 4)^2 candidates, so 4."""
    aux_rays: int = 0
    """Privileged auxiliary target, training only: predict the teacher's log ray range per bearing (this many
    bearings; 0 = no such head). Dropped at export like the visibility head."""
    aux_human: bool = False
    """Privileged auxiliary target, training only: predict the human's position (m) and velocity (m/s) in the
    robot frame when visible."""
    aux_image: bool = False
    """Image-space auxiliary target, training only: from each frame's feature alone, one logit per image column of
    "the human's box covers this column" in that frame (``labels.human_columns``). Dropped at export."""

    def __post_init__(self) -> None:
        for name in ("image_height", "image_width", "feature_dim", "width", "projection_channels", "hidden", "vis_hidden"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"StudentConfig.{name} must be a positive integer, got {getattr(self, name)!r}")
        if self.image_height < 8 or self.image_width < 8:
            raise ValueError(f"StudentConfig needs images of at least 8x8 px (four stride-2 halvings), got {self.image_height}x{self.image_width}")
        if self.grid_stride not in GRID_STRIDES:
            raise ValueError(f"StudentConfig.grid_stride must be one of {GRID_STRIDES}, got {self.grid_stride!r}")
        if self.head not in HEADS:
            raise ValueError(f"StudentConfig.head must be one of {HEADS}, got {self.head!r}")
        if not (isinstance(self.half_planes, int) and self.half_planes >= 1) or not (isinstance(self.aux_rays, int) and self.aux_rays >= 0):
            raise ValueError(f"StudentConfig needs half_planes >= 1 and aux_rays >= 0 (integers), got {self.half_planes!r}, {self.aux_rays!r}")
        if self.head == "safe-set" and self.deadzone > 0.0:
            raise ValueError("StudentConfig.deadzone applies to the mlp head only (the safe-set head passes an admissible command unchanged already)")
        if not (math.isfinite(self.rest_hold) and 0.0 <= self.rest_hold <= self.a_max):
            raise ValueError(f"StudentConfig.rest_hold must lie in [0, a_max = {self.a_max}] m/s^2, got {self.rest_hold!r}")
        if not (self.a_min < 0.0 < self.a_max and self.omega_max > 0.0 and self.v_max > 0.0 and self.control_period_s > 0.0 and self.pixel_std > 0.0 and self.deadzone >= 0.0):
            raise ValueError(f"StudentConfig needs a_min < 0 < a_max, omega_max > 0, v_max > 0, pixel_std > 0: {self}")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-ready)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StudentConfig:
        """Inverse of ``to_dict``; unknown keys raise ValueError."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown StudentConfig key(s) {unknown} (valid: {', '.join(sorted(known))})")
        return cls(**dict(data))

    @property
    def u_min(self) -> tuple[float, float]:
        """Lower box corner (a_min m/s^2, -omega_max rad/s)."""
        return (self.a_min, -self.omega_max)

    @property
    def u_max(self) -> tuple[float, float]:
        """Upper box corner (a_max m/s^2, omega_max rad/s)."""
        return (self.a_max, self.omega_max)


def _halved(n: int) -> int:
    """Output size of a 3x3 stride-2 conv with padding 1 (and of a ceil-mode 2x2 average pool)."""
    return (n + 1) // 2


class ResidualBlock(nn.Module):
    """Two 3x3 convs with a skip: y = relu(x' + conv2(relu(conv1(x)))); x' = x, or a 2x2 average pool when strided."""

    def __init__(self, channels: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, stride=stride, padding=1)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        nn.init.zeros_(self.conv2.weight)
        nn.init.zeros_(self.conv2.bias)
        self.skip = nn.AvgPool2d(2, ceil_mode=True) if stride == 2 else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.skip(x) + self.conv2(torch.relu(self.conv1(x))))


class FrameEncoder(nn.Module):
    """float (N, 3, H, W) normalised image -> (N, feature_dim): ten conv layers, four residual blocks, the last grid
    at stride ``config.grid_stride``."""

    def __init__(self, config: StudentConfig):
        super().__init__()
        c = config.width
        third = 2 if config.grid_stride == 8 else 1
        self.stem = nn.Conv2d(3, c, 3, stride=2, padding=1)
        self.blocks = nn.Sequential(ResidualBlock(c, 1), ResidualBlock(c, 2), ResidualBlock(c, third), ResidualBlock(c, 1))
        self.project = nn.Conv2d(c, config.projection_channels, 1)
        h, w = config.image_height, config.image_width
        for _ in range(2 if third == 1 else 3):  # stem, block 2 (and block 3 at stride 8)
            h, w = _halved(h), _halved(w)
        self.grid = (h, w)
        self.linear = nn.Linear(config.projection_channels * h * w, config.feature_dim)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = torch.relu(self.stem(image))
        x = torch.relu(self.project(self.blocks(x)))
        return self.linear(torch.flatten(x, 1))


class StudentNet(nn.Module):
    """The student filter. ``forward`` is the deployed graph (no visibility head)."""

    def __init__(self, config: StudentConfig = StudentConfig()):
        super().__init__()
        self.config = config
        self.encoder = FrameEncoder(config)
        n_feat = N_FRAMES * config.feature_dim
        if config.head == "mlp":
            self.mlp = _mlp(n_feat + 3, config.hidden, 2)
        else:
            # K unit normals (raw 2-vectors, normalised), K offsets, one fallback yaw rate. At initialisation the
            # normals point evenly round the circle with offset -2: n . z >= -2 holds on all of [-1, 1]^2
            # (|n . z| <= sqrt 2), so the untrained head admits the whole box (the pass-through filter).
            k = config.half_planes
            self.set_head = _mlp(n_feat + 1, config.hidden, 3 * k + 1)
            angle = torch.arange(k, dtype=torch.float32) * (2.0 * torch.pi / k) + torch.pi / 4
            with torch.no_grad():
                self.set_head[-1].bias.copy_(torch.cat([torch.stack([angle.cos(), angle.sin()], 1).reshape(-1), torch.full((k,), -2.0), torch.zeros(1)]))
        self.vis_head = nn.Sequential(nn.Linear(n_feat, config.vis_hidden), nn.ReLU(), nn.Linear(config.vis_hidden, 1))
        if config.aux_rays:
            self.range_head = nn.Sequential(nn.Linear(n_feat, config.vis_hidden), nn.ReLU(), nn.Linear(config.vis_hidden, config.aux_rays))
        if config.aux_human:
            self.human_head = nn.Sequential(nn.Linear(n_feat, config.vis_hidden), nn.ReLU(), nn.Linear(config.vis_hidden, AUX_HUMAN))
        if config.aux_image:
            self.image_head = nn.Sequential(nn.Linear(config.feature_dim, config.vis_hidden), nn.ReLU(), nn.Linear(config.vis_hidden, config.image_width))
        lo = torch.tensor(config.u_min, dtype=torch.float32)
        hi = torch.tensor(config.u_max, dtype=torch.float32)
        self.register_buffer("u_mid", 0.5 * (lo + hi), persistent=False)
        self.register_buffer("u_half", 0.5 * (hi - lo), persistent=False)

    def preprocess(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 (B, 3, H, W, 3) RGB HWC -> float (3B, 3, H, W) normalised, frames of a state consecutive."""
        cfg = self.config
        x = frames.reshape(-1, cfg.image_height, cfg.image_width, 3).permute(0, 3, 1, 2).float()
        return (x * (1.0 / 255.0) - cfg.pixel_mean) * (1.0 / cfg.pixel_std)

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 (B, 3, H, W, 3) -> features float (B, 3 * feature_dim), frame t-2D's first."""
        return self.encoder(self.preprocess(frames)).reshape(-1, N_FRAMES * self.config.feature_dim)

    def encode_shared(self, frames: torch.Tensor, frame_key: torch.Tensor, encoder: Callable[[torch.Tensor], torch.Tensor] | None = None) -> torch.Tensor:
        """``encode`` with each distinct frame encoded once: uint8 (B, 3, H, W, 3) frames and (B, 3) int64 keys (equal
        keys = the same stored frame, e.g. consecutive states of an episode sharing t-D) -> (B, 3 * feature_dim).
        ``encoder``: what encodes the distinct frames instead of ``self.encoder`` (training's compiled copy of it)."""
        key = frame_key.reshape(-1)
        unique, inverse = torch.unique(key, return_inverse=True)
        positions = torch.arange(key.numel(), device=key.device)
        first = torch.full((unique.numel(),), key.numel(), dtype=torch.long, device=key.device).scatter_reduce(0, inverse, positions, reduce="amin")
        distinct = frames.reshape(-1, *frames.shape[2:])[first]
        return (self.encoder if encoder is None else encoder)(self.preprocess(distinct))[inverse].reshape(-1, N_FRAMES * self.config.feature_dim)

    def act(self, features: torch.Tensor, speed: torch.Tensor, u_nom: torch.Tensor, *, clip: bool = True) -> torch.Tensor:
        """The action head: (..., 60) features, (..., 1) speed m/s, (..., 2) u_nom -> (..., 2) u_safe^.

        Leading dims broadcast, so features of B states (B, 1, 60) serve K candidates each (B, K, 2).
        mlp head: ``clip=False`` returns the raw residual output u_nom + d (no dead zone, no box): what training
        fits. safe-set head: the exact projection onto the predicted set (inside the box by construction;
        ``clip`` does not apply), what training fits too.
        """
        if self.config.head == "safe-set":
            lead = torch.broadcast_shapes(features.shape[:-1], speed.shape[:-1], u_nom.shape[:-1])
            return self.hold_at_rest(self.project(self.safe_set(features, speed), speed.expand(*lead, 1), u_nom.expand(*lead, 2)), speed)
        lead = torch.broadcast_shapes(features.shape[:-1], speed.shape[:-1], u_nom.shape[:-1])
        unit = (u_nom - self.u_mid) / self.u_half
        x = torch.cat(
            [features.expand(*lead, features.shape[-1]), (speed / self.config.v_max).expand(*lead, 1), unit.expand(*lead, 2)],
            dim=-1,
        )
        d = self.u_half * self.mlp(x)
        if not clip:
            return u_nom + d
        if self.config.deadzone > 0.0:
            d = torch.where(d.abs() > self.config.deadzone, d, torch.zeros_like(d))
        return self.hold_at_rest(self.clip_to_box(u_nom + d, speed), speed)

    def hold_at_rest(self, u: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """(..., 2) deployed commands with ``StudentConfig.rest_hold`` applied at speed (..., 1) m/s: below
        ``STOPPED_SPEED_MPS`` an acceleration under rest_hold becomes the box's lowest; unchanged when rest_hold is 0."""
        if self.config.rest_hold <= 0.0:
            return u
        lo, _ = self.action_box(speed)
        hold = (speed < STOPPED_SPEED_MPS) & (u[..., :1] < self.config.rest_hold)
        a = torch.where(hold, lo[..., :1], u[..., :1])
        return torch.cat([a, u[..., 1:].expand_as(a)], dim=-1)

    def safe_set(self, features: torch.Tensor, speed: torch.Tensor) -> SafeSet:
        """The safe-set head: (..., 60) image features and (..., 1) speed m/s (never u_nom) -> K half-planes and the fallback yaw rate."""
        k = self.config.half_planes
        out = self.set_head(torch.cat([features, speed.expand(*features.shape[:-1], 1) / self.config.v_max], dim=-1))
        raw = out[..., : 2 * k].reshape(*out.shape[:-1], k, 2)
        normal = raw / torch.sqrt((raw * raw).sum(-1, keepdim=True) + 1e-12)
        omega = self.config.omega_max * torch.tanh(out[..., 3 * k :])
        return SafeSet(normal, out[..., 2 * k : 3 * k], omega)

    def project(self, predicted: SafeSet, speed: torch.Tensor, u_nom: torch.Tensor) -> torch.Tensor:
        """u_nom (..., 2) projected onto ``predicted`` (leading dims broadcast to u_nom's) intersected with the realisable box at speed (..., 1)."""
        lead = u_nom.shape[:-1]
        k = self.config.half_planes
        G, b = safe_set.physical_rows(predicted.normal, predicted.offset, self.u_mid, self.u_half)
        u_lo, u_hi = self.action_box(speed)
        return safe_set.project(u_nom, G.expand(*lead, k, 2), b.expand(*lead, k), u_lo.expand(*lead, 2), u_hi.expand(*lead, 2), predicted.omega_fallback.expand(*lead, 1))

    def action_box(self, speed: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(..., 2) lower and upper corners of the realisable box at speed (..., 1) m/s (``StudentConfig.control_period_s``).

        The torch mirror of ``teacher_drake.limits.RobotLimits.action_box`` (the graph needs torch ops);
        tests/student/test_student_model.py holds it to that formula."""
        cfg = self.config
        v = torch.clamp(speed, 0.0, cfg.v_max)
        a_lo = torch.clamp(-v / cfg.control_period_s, min=cfg.a_min)
        a_hi = torch.clamp((cfg.v_max - v) / cfg.control_period_s, max=cfg.a_max)
        omega = torch.full_like(v, cfg.omega_max)
        return torch.cat([a_lo, -omega], dim=-1), torch.cat([a_hi, omega], dim=-1)

    def clip_to_box(self, u: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """(..., 2) commands clipped to the realisable box at speed (..., 1) m/s (``action_box``)."""
        lo, hi = self.action_box(speed)
        return torch.minimum(torch.maximum(u, lo), hi)

    def visibility_logit(self, features: torch.Tensor) -> torch.Tensor:
        """(B, 60) image features -> (B,) logit of "the human is inside the field of view at t"."""
        return self.vis_head(features).squeeze(-1)

    def aux_outputs(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        """Training-only privileged predictions from (B, 60) image features: 'log_range' (B, aux_rays) log(m),
        'human' (B, 4) position / 5 m and velocity / 1.5 m/s in the robot frame (``labels.HUMAN_SCALE``), 'columns'
        (B, 3, W) logits per frame (t-2D first) and image column of the human covering it; the heads the config has."""
        out = {}
        if self.config.aux_rays:
            out["log_range"] = self.range_head(features)
        if self.config.aux_human:
            out["human"] = self.human_head(features)
        if self.config.aux_image:
            out["columns"] = self.image_head(features.reshape(-1, N_FRAMES, self.config.feature_dim))
        return out

    def forward(self, frames: torch.Tensor, speed: torch.Tensor, u_nom: torch.Tensor) -> torch.Tensor:
        """uint8 (B, 3, H, W, 3), float32 (B, 1) m/s, float32 (B, 2) -> float32 (B, 2) u_safe (a m/s^2, omega rad/s)."""
        return self.act(self.encode(frames), speed, u_nom)


def _mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    """Three linear layers with ReLUs; the last one's weights start at zero (the output is its bias)."""
    net = nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, n_out))
    nn.init.zeros_(net[-1].weight)
    nn.init.zeros_(net[-1].bias)
    return net


def default_student(seed: int = 0, config: StudentConfig = StudentConfig()) -> StudentNet:
    """An untrained student (the pass-through filter, as its last layer starts at zero) with seeded weights."""
    generator_state = torch.random.get_rng_state()
    try:
        torch.manual_seed(seed)
        net = StudentNet(config)
    finally:
        torch.random.set_rng_state(generator_state)
    return net.eval()
