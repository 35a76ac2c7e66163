"""The teacher's observation model: privileged observations -> barrier inputs (pure numpy, batched).

What the teacher may use is restricted to what the student could infer from its
frames, so the distilled filter has a chance to match it:

- Static geometry: the nearest hit per bearing inside the camera's field of view
  becomes one small disc whose surface touches the hit point. Bearings with no hit
  (``inf`` range) give masked rows.
- The human: only if seen (inside the field of view, not occluded) at one of the
  history steps t-2D, t-D, t. With t - tau the most recent such step (tau in
  {0, D, 2D}), the velocity estimate is the backward difference over one stride at
  that step, v^ = (p(t-tau) - p(t-tau-D)) / D (stale by tau), and the position is
  extrapolated at that velocity, p^ = p(t-tau) + tau v^.

Frames: positions and velocities in the world frame W; ray bearings relative to
the robot heading, counter-clockwise positive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RayDiscs:
    """Static obstacles seen by the rays, one disc per bearing."""

    p_WO: np.ndarray
    """(..., N, 2) disc centres in W, m (zeros where masked)."""
    valid: np.ndarray
    """(..., N) bool: the bearing hit something within range."""


@dataclass(frozen=True)
class HumanEstimate:
    """The teacher's estimate of the human at t."""

    p_WH: np.ndarray
    """(..., 2) estimated position p^ in W, m (zeros where not seen)."""
    v_WH: np.ndarray
    """(..., 2) estimated velocity v^ in W, m/s (zeros where not seen)."""
    seen: np.ndarray
    """(...) bool: seen at t-2D, t-D or t."""
    tau_s: np.ndarray
    """(...) age of the most recent sighting, s (0 at t; 0 where not seen)."""


def ray_discs(x: np.ndarray, bearings: np.ndarray, ranges: np.ndarray, disc_radius: float) -> RayDiscs:
    """Discs of radius ``disc_radius`` (m) placed beyond each hit point, so their surface is at the hit.

    Args:
        x: (..., 4) robot state (px, py, psi, v) in W.
        bearings: (..., N) ray bearings relative to the heading, rad (CCW positive).
        ranges: (..., N) distance from the robot centre to the hit, m (>= 0; ``inf`` = no hit).
        disc_radius: radius of each disc, m (> 0).
    """
    x = np.asarray(x, dtype=np.float64)
    bearings = np.asarray(bearings, dtype=np.float64)
    ranges = np.asarray(ranges, dtype=np.float64)
    if x.ndim == 0 or x.shape[-1] != 4:
        raise ValueError(f"x must have shape (..., 4), got {x.shape}")
    if bearings.ndim == 0 or ranges.ndim == 0 or bearings.shape[-1] != ranges.shape[-1]:
        raise ValueError(f"ray_bearings {bearings.shape} and ray_ranges {ranges.shape} must share their last dimension N")
    if not np.all(np.isfinite(x)) or not np.all(np.isfinite(bearings)):
        raise ValueError("x and ray_bearings must be finite")
    if np.any(np.isnan(ranges)) or np.any(ranges < 0.0):
        raise ValueError("ray_ranges must be >= 0 or inf (no NaN)")
    if not disc_radius > 0.0:
        raise ValueError(f"disc_radius must be > 0, got {disc_radius}")
    valid = np.isfinite(ranges)
    angle = x[..., 2:3] + bearings
    reach = np.where(valid, ranges + disc_radius, 0.0)
    p = x[..., None, 0:2] + reach[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    return RayDiscs(np.where(valid[..., None], p, 0.0), valid)


def estimate_human(track: np.ndarray, visible: np.ndarray, stride_s: np.ndarray | float) -> HumanEstimate:
    """p^, v^ from the human's track and per-frame visibility.

    Args:
        track: (..., 4, 2) true human position in W at t-3D, t-2D, t-D, t, m.
        visible: (..., 3) bool, seen at t-2D, t-D, t.
        stride_s: (...) D, s (> 0).
    """
    track = np.asarray(track, dtype=np.float64)
    visible = np.asarray(visible)
    stride = np.asarray(stride_s, dtype=np.float64)
    if track.ndim < 2 or track.shape[-2:] != (4, 2):
        raise ValueError(f"human_track must have shape (..., 4, 2), got {track.shape}")
    if visible.shape != track.shape[:-2] + (3,):
        raise ValueError(f"human_visible must have shape {track.shape[:-2] + (3,)}, got {visible.shape}")
    if visible.dtype != np.bool_:
        raise ValueError(f"human_visible must be bool, got {visible.dtype}")
    if not np.all(np.isfinite(track)):
        raise ValueError("human_track contains NaN or inf")
    if not np.all(stride > 0.0) or not np.all(np.isfinite(stride)):
        raise ValueError(f"stride_s must be finite and > 0, got {stride_s}")
    seen = visible.any(axis=-1)
    # Most recent seen history step j in {0: t-2D, 1: t-D, 2: t}; its track index is j + 1.
    latest = 2 - np.argmax(visible[..., ::-1], axis=-1)
    s = np.where(seen, latest + 1, 1)
    at = np.take_along_axis(track, s[..., None, None].repeat(2, axis=-1), axis=-2)[..., 0, :]
    before = np.take_along_axis(track, (s - 1)[..., None, None].repeat(2, axis=-1), axis=-2)[..., 0, :]
    v = (at - before) / stride[..., None]
    tau = np.where(seen, (3 - s) * stride, 0.0)
    p = at + tau[..., None] * v
    return HumanEstimate(np.where(seen[..., None], p, 0.0), np.where(seen[..., None], v, 0.0), seen, tau)
