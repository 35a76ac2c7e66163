"""Frame pairs checked against the video's order: a long-range pair is kept only where its relative rotation agrees
with the rotation chained through the consecutive pairs between its two frames.

Pure math on rotations, no I/O (reconstruct.sfm reads the rotations from COLMAP's database and deletes the pairs
rejected here before mapping). Frames are numbered by their position in the kept sequence (0, 1, ...); the
rotation of pair (i, j), i < j, is ``R_ji``: cam_j_from_cam_i's rotation (a direction in camera i's frame, rotated
into camera j's), as pycolmap's ``TwoViewGeometry.cam2_from_cam1`` with image 1 = frame i.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of the rotation matrix ``R`` (3, 3), deg, in [0, 180]."""
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def chained_rotation(rotations: Mapping[tuple[int, int], np.ndarray], i: int, j: int) -> np.ndarray | None:
    """cam_j_from_cam_i's rotation composed from the consecutive pairs (i, i+1), ..., (j-1, j): R_{j,j-1} ... R_{i+1,i};
    None when one of them is missing."""
    R = np.eye(3)
    for k in range(i, j):
        step = rotations.get((k, k + 1))
        if step is None:
            return None
        R = np.asarray(step, float) @ R
    return R


def chain_disagreement(rotations: Mapping[tuple[int, int], np.ndarray]) -> dict[tuple[int, int], float]:
    """Per non-consecutive pair (i, j) whose chain of consecutive pairs is complete: the angle (deg) between its own
    rotation R_ji and the chained one (the angle of R_ji^T R_chain). Pairs with a gap in their chain are left out."""
    out = {}
    for (i, j), R in rotations.items():
        if j <= i + 1:
            continue
        chained = chained_rotation(rotations, i, j)
        if chained is not None:
            out[(i, j)] = rotation_angle_deg(np.asarray(R, float).T @ chained)
    return out


def pairs_against_chain(rotations: Mapping[tuple[int, int], np.ndarray], max_deg: float, per_step_deg: float) -> list[tuple[int, int]]:
    """The non-consecutive pairs (i, j) whose rotation disagrees with the chained one by more than
    ``max_deg + per_step_deg * (j - i - 1)`` deg (the chain's own error grows with its length), sorted."""
    return sorted(p for p, angle in chain_disagreement(rotations).items() if angle > max_deg + per_step_deg * (p[1] - p[0] - 1))


def sampson_px(x1: np.ndarray, x2: np.ndarray, R_21: np.ndarray, t_21: np.ndarray, focal_px: float) -> np.ndarray:
    """(N,) Sampson distance (px) of the matches ``x1`` <-> ``x2`` (N, 2 each: normalised image coordinates, i.e. the
    camera's ``cam_from_img`` of the pixels, so distortion and the focal length are already taken out) from the
    epipolar geometry of the pose ``cam2_from_cam1`` = (R_21, t_21), converted to px at ``focal_px``."""
    t = np.asarray(t_21, float)
    E = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ np.asarray(R_21, float)
    a = np.column_stack([x1, np.ones(len(x1))])
    b = np.column_stack([x2, np.ones(len(x2))])
    Ea, Etb = a @ E.T, b @ E
    num = np.einsum("ij,ij->i", b, Ea)
    den = Ea[:, 0] ** 2 + Ea[:, 1] ** 2 + Etb[:, 0] ** 2 + Etb[:, 1] ** 2
    return focal_px * np.abs(num) / np.sqrt(np.maximum(den, 1e-300))


def agreeing_share(x1: np.ndarray, x2: np.ndarray, R_21: np.ndarray, t_21: np.ndarray, focal_px: float, max_px: float) -> float:
    """Share of the matches within ``max_px`` (Sampson, px) of the epipolar geometry of ``cam2_from_cam1`` (see
    :func:`sampson_px`): how much of a verified pair agrees with the poses a chain of nearby pairs gave its two frames.

    A pair that joins two parallel legs one texture period apart matches the texture at the wrong shift: its rotation
    is the true one (a shifted texture looks like a shifted camera), so a rotation check cannot see it, but its matches
    lie on the epipolar lines of a camera one period away from where the chain put it."""
    if len(x1) == 0:
        return 0.0
    return float(np.mean(sampson_px(x1, x2, R_21, t_21, focal_px) <= max_px))


def rotation_agreeing_share(x1: np.ndarray, x2: np.ndarray, R_21: np.ndarray, focal_px: float, max_px: float) -> float:
    """Share of the matches (normalised coordinates, as :func:`sampson_px`) that the rotation ``R_21`` alone carries
    from image 1 to within ``max_px`` of image 2 (the infinite homography): the check for two views from one place,
    where the epipolar geometry is undefined. (A right match of a pure rotation, x2 parallel to R x1, lies on every
    epipolar line x2 . (t x R x1) = 0 whatever t, so the Sampson test passes it too; but it also passes a wrong match
    anywhere on a line that a noise-sized t points at random, where this test asks for the point.)"""
    if len(x1) == 0:
        return 0.0
    rays = np.column_stack([x1, np.ones(len(x1))]) @ np.asarray(R_21, float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        moved = rays[:, :2] / rays[:, 2:3]
    error = np.where(rays[:, 2] > 0, np.linalg.norm(moved - x2, axis=1) * focal_px, np.inf)
    return float(np.mean(error <= max_px))
