"""The focal length from frames that only turn: two views from one place are related by the homography
H ~ K R K^-1 (pixels of image 1 to image 2), so K^-1 H K is a rotation up to scale only for the true K.

Pure math, no I/O (reconstruct.sfm reads the homographies of the verified window pairs from COLMAP's database). A
pinhole with square pixels and a known principal point (cx, cy), px: K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]. This
is what a turn on the spot offers where the view graph's fundamental matrices do not: on repeating textures the
view-graph calibration stays at COLMAP's guess, while a turn's homographies carry the focal by themselves.

A pair says something about f only if it turns about an axis other than the optical one (a roll is a rotation for
every f), by a few degrees at least (H ~ I fits every f), and only if it is a rotation at all (a plane seen from two
places is a homography too, H ~ K (R + t n^T / d) K^-1, and no f makes it a rotation): ``focal_from_homography``
reports how well the best f fits and how sharply, ``focal_from_rotations`` keeps the pairs that pass both tests.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import minimize_scalar


def rotation_residual(H: np.ndarray, focal_px: float, principal_point: Sequence[float]) -> float:
    """||M M^T - I||_F of M = K^-1 H K scaled to determinant 1 (0 for a homography of a pure rotation at this focal);
    inf for a singular H."""
    cx, cy = principal_point
    K = np.array([[focal_px, 0.0, cx], [0.0, focal_px, cy], [0.0, 0.0, 1.0]])
    K_inv = np.array([[1.0 / focal_px, 0.0, -cx / focal_px], [0.0, 1.0 / focal_px, -cy / focal_px], [0.0, 0.0, 1.0]])
    M = K_inv @ np.asarray(H, float) @ K
    det = np.linalg.det(M)
    if not np.isfinite(det) or abs(det) < 1e-12:
        return float("inf")
    M = M / np.cbrt(det)
    return float(np.linalg.norm(M @ M.T - np.eye(3)))


def focal_from_homography(H: np.ndarray, principal_point: Sequence[float], focal_range_px: tuple[float, float], *,
                          grid: int = 160, sharpness_step: float = 0.1) -> tuple[float, float, float]:
    """(f, residual at f, sharpness) for one homography: f minimises ``rotation_residual`` over ``focal_range_px``
    (a log-spaced grid, then scipy's bounded scalar minimiser between the best grid point's neighbours); sharpness is
    the smaller residual at f x (1 +- ``sharpness_step``) minus the residual at f (how much a 10 % error in f costs:
    ~0 where the pair does not constrain f)."""
    lo, hi = focal_range_px
    if not 0.0 < lo < hi:
        raise ValueError(f"focal_range_px must be 0 < lo < hi, got {focal_range_px}")
    logs = np.linspace(np.log(lo), np.log(hi), grid)
    costs = np.array([rotation_residual(H, float(np.exp(x)), principal_point) for x in logs])
    k = int(np.argmin(costs))
    bracket = (logs[max(k - 1, 0)], logs[min(k + 1, grid - 1)])
    result = minimize_scalar(lambda x: rotation_residual(H, float(np.exp(x)), principal_point), bounds=bracket,
                             method="bounded", options={"xatol": 1e-9})
    f = float(np.exp(result.x))
    best = rotation_residual(H, f, principal_point)
    sharp = min(rotation_residual(H, f * (1.0 + sharpness_step), principal_point), rotation_residual(H, f / (1.0 + sharpness_step), principal_point)) - best
    return f, best, float(sharp)


def focal_from_rotations(homographies: Sequence[np.ndarray], principal_point: Sequence[float], focal_range_px: tuple[float, float], *,
                         min_sharpness: float = 0.01, min_sharpness_ratio: float = 0.1) -> dict:
    """The focal length from the pairs that turn: per homography ``focal_from_homography``; a pair is kept where a 10 %
    error in f costs at least ``min_sharpness`` and at least ``min_sharpness_ratio`` times the residual left at its
    best f (the focal, not a translation, is what its misfit depends on), and the kept pairs' median f is the estimate.

    A phone turned on the spot in a hand moves on a circle (``synthetic.HAND_FORWARD_M`` = 0.3 m in front of the
    body), so a turn's pairs are rotations with some parallax: on phone room 2's verified window pairs (COLMAP's H,
    pixels) the turn's pairs left residuals of 0.05-0.27 at sharpness 0.03-0.08 and gave f 527-535 px (true 515 px,
    the orbit's bias: 1-4 % in a synthetic check), while the walking pairs had sharpness 0.0002-0.003 at residuals
    0.02-0.5 (ratio under 0.01), and a plane seen from two places gives a wrong f at a small residual (synthetic:
    f 675 px at residual 0.011, sharpness 0.04, so only the median keeps it out).

    Returns {focal_px (None without a kept pair), pairs, kept, spread (median absolute deviation of the kept pairs'
    f, relative), per_pair: [(f, residual, sharpness, kept)]}."""
    per_pair = []
    for H in homographies:
        f, residual, sharp = focal_from_homography(H, principal_point, focal_range_px)
        per_pair.append((f, residual, sharp, bool(sharp >= min_sharpness and sharp >= min_sharpness_ratio * residual)))
    kept = np.array([f for f, _, _, ok in per_pair if ok])
    focal = float(np.median(kept)) if kept.size else None
    spread = float(np.median(np.abs(kept - focal)) / focal) if kept.size else None
    return {"focal_px": focal, "pairs": len(per_pair), "kept": int(kept.size), "spread": spread, "per_pair": per_pair}
