"""Accuracy of a reconstruction against known truth (synthetic round trips, benchmarks).

Everything is compared in the truth world frame after the least-squares
similarity that maps the reconstructed camera centres onto the true ones, so
the figures measure shape, gravity and scale rather than the arbitrary choice
of W's origin and heading.
"""

from __future__ import annotations

import cv2
import numpy as np

from reconstruct.geometry import similarity_from_points


def polygon_iou(a: np.ndarray, b: np.ndarray, cell_m: float = 0.005) -> float:
    """Intersection over union of two simple polygons (K, 2) in m, by rasterising at ``cell_m``."""
    both = np.vstack([a, b])
    lo = both.min(axis=0) - 2 * cell_m
    size = np.ceil((both.max(axis=0) + 2 * cell_m - lo) / cell_m).astype(int)
    masks = []
    for poly in (a, b):
        mask = np.zeros((size[1], size[0]), np.uint8)
        cv2.fillPoly(mask, [np.round((poly - lo) / cell_m).astype(np.int32)], 1)
        masks.append(mask.astype(bool))
    union = np.logical_or(*masks).sum()
    return float(np.logical_and(*masks).sum() / union) if union else 0.0


def compare(report: dict, X_WC_true: np.ndarray, true_footprints: dict[str, np.ndarray]) -> dict:
    """Accuracy figures of a reconstruction report against the truth.

    Args:
        report: reconstruction_report.json as a dict (cameras and obstacles in its W).
        X_WC_true: (F, 4, 4) true camera poses per decoded video frame, m.
            ``registered_fraction`` is over the frames the pipeline kept.
        true_footprints: name -> (K, 2) true footprint polygon in the truth W, m.
    Returns:
        registered_fraction, centre errors after similarity alignment (max/median/rms, m),
        scale_error (|s - 1|), floor_normal_error_deg, and per obstacle the best IoU.
    """
    cams = report["cameras"]
    idx = np.array([c["frame_index"] for c in cams], dtype=int)
    est = np.array([c["center"] for c in cams], dtype=float)
    true = X_WC_true[idx, :3, 3]
    s, R, t = similarity_from_points(est, true)
    aligned = s * est @ R.T + t
    errors = np.linalg.norm(aligned - true, axis=1)
    up = R @ np.array([0.0, 0.0, 1.0])
    ious = {}
    for name, truth in true_footprints.items():
        best = 0.0
        for ob in report["obstacles"]:
            fp = np.asarray(ob["footprint"], float)
            fp3 = np.column_stack([fp, np.zeros(len(fp))])
            moved = (s * fp3 @ R.T + t)[:, :2]
            best = max(best, polygon_iou(moved, truth))
        ious[name] = best
    return {
        "registered_fraction": len(idx) / report["frames"]["kept"],
        "center_error_max_m": float(errors.max()),
        "center_error_median_m": float(np.median(errors)),
        "center_error_rms_m": float(np.sqrt(np.mean(errors**2))),
        "scale_error": abs(s - 1.0),
        "floor_normal_error_deg": float(np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0)))),
        "obstacle_iou": ious,
    }
