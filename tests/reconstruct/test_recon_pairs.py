"""Long-range pairs against the chained rotations (reconstruct.pairs): a pair one texture period off is rejected,
a consistent one kept, on hand-built relative rotations (cam_j_from_cam_i)."""

import numpy as np
from scipy.spatial.transform import Rotation

from reconstruct.pairs import chain_disagreement, chained_rotation, pairs_against_chain, rotation_angle_deg


def _walk(num_frames=12, seed=0):
    """World-from-camera rotations of a camera that turns 8-15 deg per frame about changing axes (the steps do not
    commute), and the exact relative rotations R_ji = R_WC_j^T R_WC_i of every pair."""
    rng = np.random.default_rng(seed)
    R_WC = [np.eye(3)]
    for _ in range(num_frames - 1):
        axis = rng.normal(size=3)
        R_WC.append(R_WC[-1] @ Rotation.from_rotvec(np.radians(rng.uniform(8, 15)) * axis / np.linalg.norm(axis)).as_matrix())
    return R_WC, lambda i, j: R_WC[j].T @ R_WC[i]


def _noisy(R, deg, rng):
    axis = rng.normal(size=3)
    return Rotation.from_rotvec(np.radians(deg) * axis / np.linalg.norm(axis)).as_matrix() @ R


def test_the_chain_composes_consecutive_rotations_in_order():
    _, relative = _walk()
    rotations = {(k, k + 1): relative(k, k + 1) for k in range(11)}
    np.testing.assert_allclose(chained_rotation(rotations, 2, 9), relative(2, 9), atol=1e-12)
    del rotations[(5, 6)]
    assert chained_rotation(rotations, 2, 9) is None and chained_rotation(rotations, 6, 9) is not None


def test_a_pair_one_period_off_is_rejected_and_a_consistent_one_kept():
    """Consecutive pairs with 0.3 deg of noise each; pair (1, 9) right to 1 deg, kept; pair (2, 10) as a turn one
    texture period (here 30 deg of yaw in camera 2's frame) off would measure it, rejected; pair (0, 11) has a gap
    in its chain and is not judged."""
    rng = np.random.default_rng(1)
    _, relative = _walk()
    rotations = {(k, k + 1): _noisy(relative(k, k + 1), 0.3, rng) for k in range(11)}
    del rotations[(4, 5)]
    rotations[(1, 4)] = _noisy(relative(1, 4), 1.0, rng)
    rotations[(6, 9)] = _noisy(relative(6, 9), 1.0, rng)
    rotations[(5, 10)] = relative(5, 10) @ Rotation.from_euler("y", 30, degrees=True).as_matrix()
    rotations[(0, 11)] = relative(0, 11) @ Rotation.from_euler("y", 30, degrees=True).as_matrix()
    angles = chain_disagreement(rotations)
    assert set(angles) == {(1, 4), (6, 9), (5, 10)}
    assert angles[(1, 4)] < 3 and angles[(6, 9)] < 3 and abs(angles[(5, 10)] - 30) < 3
    assert pairs_against_chain(rotations, max_deg=5.0, per_step_deg=0.5) == [(5, 10)]


def test_the_allowance_grows_with_the_chain():
    """A 6 deg disagreement passes on a long chain (5 + 0.5 * 8 deg allowed over 9 links), not on a short one."""
    _, relative = _walk()
    rotations = {(k, k + 1): relative(k, k + 1) for k in range(11)}
    off = Rotation.from_euler("x", 6, degrees=True).as_matrix()
    rotations[(0, 9)] = relative(0, 9) @ off
    rotations[(3, 5)] = relative(3, 5) @ off
    assert pairs_against_chain(rotations, max_deg=5.0, per_step_deg=0.5) == [(3, 5)]
    assert abs(rotation_angle_deg(off) - 6.0) < 1e-9


F_TRUE, F_GUESS = 515.0, 768.0
"""The family's focal length (640 x 480, 50 deg vertical field of view) and COLMAP's first guess, 1.2 x 640, px."""


def _look_along_x(p_W):
    """cam_from_world (R_CW, t_CW) of a camera at ``p_W`` looking along +x (OpenCV axes: x right = -y_W, y down = -z_W)."""
    R_CW = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    return R_CW, -R_CW @ np.asarray(p_W, float)


def _pixels(p_W, pose, f):
    R, t = pose
    p_C = p_W @ R.T + t
    return f * p_C[:, :2] / p_C[:, 2:3] + [320.0, 240.0], p_C[:, 2] > 0


def _wallpaper(period, rng):
    """Feature points on the end wall x = 4 m and on the floor, repeating every ``period`` m along y: 60 in one period of
    wallpaper, copied to y in [-4, 6] m; the floor's own, non-repeating points between x = 1.5 and 3.8 m."""
    one = np.column_stack([rng.uniform(0, period, 60), rng.uniform(0.2, 2.4, 60)])
    wall = np.vstack([np.column_stack([np.full(60, 4.0), one[:, 0] + k * period, one[:, 1]]) for k in range(-2, 4)])
    floor = np.column_stack([rng.uniform(1.5, 3.8, 150), rng.uniform(-3, 5, 150), np.zeros(150)])
    return wall[(wall[:, 1] > -4) & (wall[:, 1] < 6)], floor


def test_a_loop_pair_one_period_off_disagrees_with_the_chain_and_a_right_one_agrees():
    """Two parallel legs 2.35 m apart along the wallpaper (period 2.39 m, family room 1's): the pair joining them
    matches each wallpaper feature of frame i to the same-looking one a period further along in frame j. Those matches
    are a right pair's matches for a camera one period away (the same rotation: a rotation check cannot see it), so they
    verify with hundreds of inliers; against the poses the chain gave the two frames, with the refined focal length,
    they are off their epipolar lines, and the pair is rejected. The right matches of the same two frames agree. With
    COLMAP's focal guess instead of the refined one, even the right matches would not agree: the check must use the
    refined camera."""
    from reconstruct.pairs import agreeing_share

    rng = np.random.default_rng(0)
    period = 2.39
    wall, floor = _wallpaper(period, rng)
    pose_i, pose_j = _look_along_x([0.5, 0.0, 1.4]), _look_along_x([1.0, 2.35, 1.4])
    R_21 = pose_j[0] @ pose_i[0].T
    t_21 = pose_j[1] - R_21 @ pose_i[1]

    def seen(points, shift):
        """Pixels of ``points`` in frame i and of the same points moved by ``shift`` along y in frame j, in view in both."""
        a, front_a = _pixels(points, pose_i, F_TRUE)
        b, front_b = _pixels(points + [0.0, shift, 0.0], pose_j, F_TRUE)
        keep = front_a & front_b & np.all((a >= 0) & (a < [640, 480]) & (b >= 0) & (b < [640, 480]), axis=1)
        return a[keep] + rng.normal(0, 0.5, (keep.sum(), 2)), b[keep] + rng.normal(0, 0.5, (keep.sum(), 2))

    def normalised(px, f):
        return (px - [320.0, 240.0]) / f

    right = [np.vstack(v) for v in zip(seen(wall, 0.0), seen(floor, 0.0))]
    wrong = seen(wall, period)  # the wallpaper matched one period off
    assert len(wrong[0]) > 50
    share = {name: agreeing_share(normalised(a, F_TRUE), normalised(b, F_TRUE), R_21, t_21, F_TRUE, max_px=4.0) for name, (a, b) in
             (("right", right), ("wrong", wrong))}
    assert share["right"] > 0.95 and share["wrong"] < 0.5, share
    # The wrong matches are a right pair for camera j moved back by one period, with the same rotation.
    t_moved = pose_j[1] - pose_j[0] @ np.array([0.0, -period, 0.0]) - R_21 @ pose_i[1]
    assert agreeing_share(normalised(wrong[0], F_TRUE), normalised(wrong[1], F_TRUE), R_21, t_moved, F_TRUE, max_px=4.0) > 0.95
    guessed = agreeing_share(normalised(right[0], F_GUESS), normalised(right[1], F_GUESS), R_21, t_21, F_GUESS, max_px=4.0)
    assert guessed < 0.8, guessed


def test_two_views_from_one_place_are_checked_by_the_rotation():
    """A turn on the spot (the two centres 0.3 mm apart): the epipolar geometry is undefined, the rotation's homography
    carries the right matches and not matches from a turn 5 deg off."""
    from reconstruct.pairs import rotation_agreeing_share

    rng = np.random.default_rng(2)
    p_C1 = np.column_stack([rng.uniform(-1, 1, (200, 2)) * 2.0, rng.uniform(2, 6, 200)])
    R_21 = Rotation.from_euler("y", 25, degrees=True).as_matrix()
    p_C2 = p_C1 @ R_21.T
    x1, x2 = p_C1[:, :2] / p_C1[:, 2:], p_C2[:, :2] / p_C2[:, 2:]
    assert rotation_agreeing_share(x1, x2, R_21, F_TRUE, max_px=2.0) == 1.0
    off = Rotation.from_euler("y", 30, degrees=True).as_matrix()
    assert rotation_agreeing_share(x1, x2, off, F_TRUE, max_px=2.0) == 0.0
