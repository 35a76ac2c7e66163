"""Two-view geometry: SIFT matches, calibrated relative pose and triangulated depth.

Used to check the geometry core on real images (a rectified stereo pair with
ground-truth disparity) independently of the full SfM pipeline.
Pixels are (x right, y down); camera frames are OpenCV's (+z forward).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class TwoViewResult:
    """Relative pose ``cam2_from_cam1`` (p_C2 = R @ p_C1 + t, |t| = 1 unless rescaled) and matches."""

    R: np.ndarray
    t: np.ndarray
    pixels1: np.ndarray
    """(N, 2) inlier pixels in image 1, px."""
    pixels2: np.ndarray
    """(N, 2) matching inlier pixels in image 2, px."""


def sift_matches(image1: np.ndarray, image2: np.ndarray, max_features: int = 8000, ratio: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """SIFT keypoints matched with Lowe's ratio test and a mutual check; returns (N, 2) pixel arrays."""
    sift = cv2.SIFT_create(nfeatures=max_features)
    gray = [cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) if im.ndim == 3 else im for im in (image1, image2)]
    kp1, d1 = sift.detectAndCompute(gray[0], None)
    kp2, d2 = sift.detectAndCompute(gray[1], None)
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    forward = matcher.knnMatch(d1, d2, k=2)
    backward = {m.queryIdx: m.trainIdx for m in matcher.match(d2, d1)}
    pairs = [(m.queryIdx, m.trainIdx) for m, n in forward if m.distance < ratio * n.distance and backward.get(m.trainIdx) == m.queryIdx]
    pts1 = np.array([kp1[i].pt for i, _ in pairs], dtype=float).reshape(-1, 2)
    pts2 = np.array([kp2[j].pt for _, j in pairs], dtype=float).reshape(-1, 2)
    return pts1, pts2


def _normalize(pixels: np.ndarray, K: np.ndarray) -> np.ndarray:
    homogeneous = np.column_stack([pixels, np.ones(len(pixels))])
    return (np.linalg.solve(K, homogeneous.T).T)[:, :2]


def relative_pose(pixels1: np.ndarray, pixels2: np.ndarray, K1: np.ndarray, K2: np.ndarray, threshold_px: float = 1.0, seed: int = 0) -> TwoViewResult:
    """Calibrated relative pose from matched pixels.

    Five-point RANSAC on the essential matrix with a cheirality check, then a
    robust (soft-L1) least-squares refinement of the Sampson error over the
    inliers: the RANSAC minimal-sample pose alone confuses a small yaw with the
    baseline on short-baseline pairs, which biases depth by several percent.

    Args:
        K1, K2: 3x3 intrinsics of the two cameras, px.
        threshold_px: RANSAC inlier threshold on image 1, px.
    Returns:
        ``cam2_from_cam1`` with unit translation, and the inlier matches.
    """
    cv2.setRNGSeed(seed)
    n1, n2 = _normalize(pixels1, K1), _normalize(pixels2, K2)
    E, mask = cv2.findEssentialMat(n1, n2, np.eye(3), method=cv2.RANSAC, prob=0.9999, threshold=threshold_px / K1[0, 0])
    if E is None:
        raise ValueError("no essential matrix: too few or degenerate matches")
    E = E[:3]
    _, R, t, mask = cv2.recoverPose(E, n1, n2, np.eye(3), mask=mask)
    keep = mask.ravel() > 0
    R, t = _refine(R, t.ravel(), n1[keep], n2[keep], scale_px=K1[0, 0])
    return TwoViewResult(R=R, t=t, pixels1=pixels1[keep], pixels2=pixels2[keep])


def _refine(R: np.ndarray, t: np.ndarray, n1: np.ndarray, n2: np.ndarray, scale_px: float) -> tuple[np.ndarray, np.ndarray]:
    x1 = np.column_stack([n1, np.ones(len(n1))])
    x2 = np.column_stack([n2, np.ones(len(n2))])

    def sampson_px(params: np.ndarray) -> np.ndarray:
        rot = Rotation.from_rotvec(params[:3]).as_matrix()
        tt = params[3:] / np.linalg.norm(params[3:])
        E = np.array([[0, -tt[2], tt[1]], [tt[2], 0, -tt[0]], [-tt[1], tt[0], 0]]) @ rot
        Ex1, Etx2 = x1 @ E.T, x2 @ E
        num = np.einsum("ij,ij->i", x2, Ex1)
        den = Ex1[:, 0] ** 2 + Ex1[:, 1] ** 2 + Etx2[:, 0] ** 2 + Etx2[:, 1] ** 2
        return scale_px * num / np.sqrt(den)

    x0 = np.concatenate([Rotation.from_matrix(R).as_rotvec(), t / np.linalg.norm(t)])
    sol = least_squares(sampson_px, x0, loss="soft_l1", f_scale=0.5)
    return Rotation.from_rotvec(sol.x[:3]).as_matrix(), sol.x[3:] / np.linalg.norm(sol.x[3:])


def triangulate_depths(result: TwoViewResult, K1: np.ndarray, K2: np.ndarray, baseline_m: float) -> np.ndarray:
    """Depth (z in camera 1, m) of every inlier match, with the translation scaled to ``baseline_m``."""
    P1 = K1 @ np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = K2 @ np.hstack([result.R, baseline_m * result.t[:, None]])
    X = cv2.triangulatePoints(P1, P2, result.pixels1.T, result.pixels2.T)
    return X[2] / X[3]
