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
