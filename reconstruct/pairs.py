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
