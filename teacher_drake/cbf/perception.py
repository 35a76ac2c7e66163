"""The teacher's observation model: privileged observations -> barrier inputs (pure numpy, batched).

What the teacher may use is restricted to what the student could infer from its
frames, so the distilled filter has a chance to match it:

- Static geometry: the nearest hit per bearing inside the camera's field of view
  becomes one small disc whose surface touches the hit point. Bearings with no hit
  (``inf`` range) give masked rows.
- The human: only if seen (some body point inside the image, not occluded:
  ``teacher_drake.world.visibility``) in one of the history frames t-2D, t-D, t
  (``human_seen``, also the student's visibility label), and estimated only from those frames (never from a
  step the student does not see). Each frame j has an age a_j >= 0 (s before t);
  normally (2D, D, 0), less at the start of an episode, where the history repeats
  the first frame. With j2 the most recent sighting (tau = a_j2) and j1 the most
  recent earlier sighting taken at a different time (a_j1 > a_j2), the velocity is
  the difference over their actual time gap, v^ = (p_j2 - p_j1) / (a_j1 - a_j2),
  and the position is extrapolated at that velocity, p^ = p_j2 + tau v^.
  Fallback when the human was seen at one time only: v^ = 0, ``velocity_known``
  False; the teacher then takes the velocity covariance isotropic at its largest
  (sigma_par in every direction), since a standing and a walking human look alike.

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
    velocity_known: np.ndarray
    """(...) bool: seen at two different times inside the history, so ``v_WH`` is a difference;
    False (v^ = 0, the fallback) where seen at one time only or not at all."""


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


def history_ages(stride_s: np.ndarray | float) -> np.ndarray:
    """(..., 3) ages of evenly spaced history frames t-2D, t-D, t: (2D, D, 0), s."""
    stride = np.asarray(stride_s, dtype=np.float64)
    return stride[..., None] * np.array([2.0, 1.0, 0.0])


def human_seen(visible: np.ndarray) -> np.ndarray:
    """(...) bool: the human seen in any of the history frames t-2D, t-D, t, from (..., 3) per-frame visibility.

    The teacher keeps the human's row exactly where this holds (``HumanEstimate.seen``), and the student's
    visibility head is trained on it, so what the student is told it saw is what the teacher used."""
    return np.asarray(visible, dtype=bool).any(axis=-1)


def estimate_human(
    track: np.ndarray, visible: np.ndarray, stride_s: np.ndarray | float, age_s: np.ndarray | None = None
) -> HumanEstimate:
    """p^, v^ from the human's track and per-frame visibility (see the module docstring).

    Args:
        track: (..., 4, 2) true human position in W at t-3D, t-2D, t-D, t, m. Only the last three
            entries (the history frames) are used; the first is kept for the observation contract.
        visible: (..., 3) bool, seen in frames t-2D, t-D, t.
        stride_s: (...) D, s (> 0).
        age_s: (..., 3) age of each history frame, s (non-increasing, >= 0, last entry 0);
            None: evenly spaced, ``history_ages(stride_s)``.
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
    if age_s is None:
        age = np.broadcast_to(history_ages(stride), visible.shape)
    else:
        age = np.broadcast_to(np.asarray(age_s, dtype=np.float64), visible.shape)
        if not (np.all(np.isfinite(age)) and np.all(age >= 0.0) and np.all(np.diff(age, axis=-1) <= 0.0)):
            raise ValueError("history_age_s must be finite, >= 0 and non-increasing (oldest frame first)")
    frames = track[..., 1:, :]
    seen = human_seen(visible)
    # j2: most recent sighting in {0: t-2D, 1: t-D, 2: t}.
    j2 = 2 - np.argmax(visible[..., ::-1], axis=-1)
    a2 = np.take_along_axis(age, j2[..., None], axis=-1)[..., 0]
    # j1: most recent sighting strictly older than j2 (a different time stamp).
    earlier = visible & (age > a2[..., None])
    known = earlier.any(axis=-1)
    j1 = 2 - np.argmax(earlier[..., ::-1], axis=-1)
    a1 = np.take_along_axis(age, j1[..., None], axis=-1)[..., 0]
    p2 = np.take_along_axis(frames, j2[..., None, None].repeat(2, axis=-1), axis=-2)[..., 0, :]
    p1 = np.take_along_axis(frames, j1[..., None, None].repeat(2, axis=-1), axis=-2)[..., 0, :]
    gap = np.where(known, a1 - a2, 1.0)
    v = np.where(known[..., None], (p2 - p1) / gap[..., None], 0.0)
    tau = np.where(seen, a2, 0.0)
    p = p2 + tau[..., None] * v
    return HumanEstimate(np.where(seen[..., None], p, 0.0), np.where(seen[..., None], v, 0.0), seen, tau, known & seen)
