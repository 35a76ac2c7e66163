"""Plain-numpy geometry shared by the reconstruction stages.

Conventions: a pose named ``cam_from_world`` maps world points into the camera
frame (pycolmap's name): ``p_C = R @ p_W + t``. The camera frame is OpenCV's
(+z forward, +x right, +y down). The simulator side uses Drake monograms:
``X_WC`` is the pose of camera C in world W, a 4x4 homogeneous matrix.
:func:`X_WC_from_cam_from_world` is the one place where the two meet.
"""

from __future__ import annotations

import numpy as np


def X_WC_from_cam_from_world(cam_from_world: np.ndarray) -> np.ndarray:
    """Pose of the camera in the world (4x4) from a ``cam_from_world`` 3x4 [R | t] matrix.

    Both share the world frame and its units (m once the model is metric);
    the camera frame is OpenCV's, as Drake's render cameras use.
    """
    cam_from_world = np.asarray(cam_from_world, dtype=float)
    R_CW = cam_from_world[:3, :3]
    t = cam_from_world[:3, 3]
    X_WC = np.eye(4)
    X_WC[:3, :3] = R_CW.T
    X_WC[:3, 3] = -R_CW.T @ t
    return X_WC


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane n . p + d = 0 through (N, 3) points; returns unit n and d."""
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    normal = vt[2]
    return normal, -float(normal @ centroid)


def ransac_plane(
    points: np.ndarray,
    threshold: float,
    iterations: int,
    rng: np.random.Generator,
    axis: np.ndarray | None = None,
    max_angle_deg: float = 90.0,
    perpendicular: bool = False,
) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC plane n . p + d = 0 through (N, 3) points, refined by least squares on the inliers.

    Args:
        points: (N, 3), any units.
        threshold: inlier distance, same units as points.
        iterations: random 3-point samples drawn.
        rng: seeded generator.
        axis: optional direction constraining the normal: within ``max_angle_deg`` of
            it (or of perpendicular to it when ``perpendicular``, e.g. vertical walls).
    Returns:
        unit normal n, offset d, boolean inlier mask (N,). Raises ValueError when
        fewer than 3 points are given or no plane meets the constraint.
    """
    n_points = len(points)
    if n_points < 3:
        raise ValueError(f"plane fit needs at least 3 points, got {n_points}")
    samples = rng.integers(0, n_points, size=(iterations, 3))
    a, b, c = points[samples[:, 0]], points[samples[:, 1]], points[samples[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    normals = normals[ok] / norms[ok, None]
    offsets = -np.einsum("ij,ij->i", normals, a[ok])
    if axis is not None:
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        cos = np.abs(normals @ axis)
        keep = cos <= np.sin(np.radians(max_angle_deg)) if perpendicular else cos >= np.cos(np.radians(max_angle_deg))
        normals, offsets = normals[keep], offsets[keep]
    if len(normals) == 0:
        raise ValueError("no plane hypothesis meets the orientation constraint")
    best_count, best = -1, None
    for start in range(0, len(normals), 256):
        dist = np.abs(points @ normals[start : start + 256].T + offsets[start : start + 256])
        counts = (dist < threshold).sum(axis=0)
        i = int(np.argmax(counts))
        if counts[i] > best_count:
            best_count, best = int(counts[i]), start + i
    normal, offset = normals[best], float(offsets[best])
    inliers = np.abs(points @ normal + offset) < threshold
    if inliers.sum() >= 3:
        refined, refined_offset = fit_plane(points[inliers])
        if refined @ normal < 0:
            refined, refined_offset = -refined, -refined_offset
        normal, offset = refined, refined_offset
        inliers = np.abs(points @ normal + offset) < threshold
    return normal, offset, inliers


def similarity_from_points(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity (Umeyama) with dst ~ s * R @ src + t for (N, 3) point pairs.

    Returns scale s, rotation R (3x3, det +1) and translation t (3,).
    """
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    u, sig, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    R = u @ sign @ vt
    var_s = (xs**2).sum() / len(src)
    s = float(np.trace(np.diag(sig) @ sign) / var_s)
    return s, R, mu_d - s * R @ mu_s


def triangulate(projections: list[np.ndarray], pixels: list[np.ndarray]) -> np.ndarray:
    """Linear (DLT) triangulation of one point seen in several views.

    Args:
        projections: 3x4 matrices K @ cam_from_world, one per view.
        pixels: matching (2,) pixel coordinates (x right, y down, px).
    Returns:
        the point (3,) in the world frame of the projections.
    """
    rows = []
    for P, (u, v) in zip(projections, pixels):
        rows.append(u * P[2] - P[0])
        rows.append(v * P[2] - P[1])
    _, _, vt = np.linalg.svd(np.asarray(rows))
    X = vt[-1]
    return X[:3] / X[3]
