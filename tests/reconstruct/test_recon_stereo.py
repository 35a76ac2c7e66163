"""Real images: two-view relative pose and triangulated depth on the Middlebury motorcycle pair.

scikit-image ships the pair downsampled by 4 with ground-truth disparity; the
calibration below is the one its docstring gives for the downsampled images.
"""

import numpy as np
import pytest

from reconstruct.twoview import relative_pose, sift_matches, triangulate_depths

FOCAL_PX = 994.978
CX0, CY = 311.193, 254.877
DOFFS_PX = 31.086  # principal point offset of the right camera, px
BASELINE_M = 0.193001


@pytest.fixture(scope="module")
def stereo():
    data = pytest.importorskip("skimage.data")
    left, right, disparity = data.stereo_motorcycle()
    K1 = np.array([[FOCAL_PX, 0, CX0], [0, FOCAL_PX, CY], [0, 0, 1.0]])
    K2 = K1.copy()
    K2[0, 2] += DOFFS_PX
    pts1, pts2 = sift_matches(left, right)
    return left, disparity, K1, K2, relative_pose(pts1, pts2, K1, K2)


def test_relative_pose_is_a_pure_baseline_shift(stereo):
    _, _, _, _, result = stereo
    # Rectified pair: R = I, the right camera sits +baseline along x of the left one,
    # so cam2_from_cam1 translation points along -x.
    angle_deg = np.degrees(np.arccos(np.clip((np.trace(result.R) - 1) / 2, -1, 1)))
    assert angle_deg < 0.1
    assert result.t @ np.array([-1.0, 0.0, 0.0]) > np.cos(np.radians(2.0))
    assert len(result.pixels1) > 500


def test_triangulated_depth_matches_ground_truth(stereo):
    _, disparity, K1, K2, result = stereo
    depth = triangulate_depths(result, K1, K2, BASELINE_M)
    cols = np.round(result.pixels1[:, 0]).astype(int)
    rows = np.round(result.pixels1[:, 1]).astype(int)
    d = disparity[rows, cols]
    valid = np.isfinite(d) & (depth > 0)
    truth = FOCAL_PX * BASELINE_M / (d[valid] + DOFFS_PX)
    rel_err = np.abs(depth[valid] - truth) / truth
    assert valid.sum() > 300
    assert np.median(rel_err) < 0.02
    assert np.mean(rel_err < 0.05) > 0.8
