"""Frame conventions and the geometry core: closed-form cases and seeded random round trips."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from reconstruct.geometry import X_WC_from_cam_from_world, ransac_plane, similarity_from_points, triangulate
from reconstruct.model import SparseModel


def test_X_WC_of_a_camera_looking_along_world_x():
    # Camera at p_WC = (1, 2, 3) looking along +x_W with image right = -y_W, image down = -z_W.
    R_WC = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]]).astype(float)
    p_WC = np.array([1.0, 2.0, 3.0])
    cam_from_world = np.hstack([R_WC.T, (-R_WC.T @ p_WC)[:, None]])
    X_WC = X_WC_from_cam_from_world(cam_from_world)
    np.testing.assert_allclose(X_WC[:3, :3], R_WC, atol=1e-12)
    np.testing.assert_allclose(X_WC[:3, 3], p_WC, atol=1e-12)
    np.testing.assert_allclose(X_WC[3], [0, 0, 0, 1])
    # A point 2 m straight ahead of the camera is at x_W = 3.
    np.testing.assert_allclose(X_WC @ np.array([0, 0, 2.0, 1]), [3, 2, 3, 1], atol=1e-12)


def test_X_WC_agrees_with_pycolmap_and_the_world_side_look_at():
    pycolmap = pytest.importorskip("pycolmap")
    from teacher_drake.world.render import look_at

    X_WC = look_at(np.array([0.5, -1.0, 1.4]), np.array([2.0, 1.0, 0.3]))
    R_CW = X_WC[:3, :3].T
    rigid = pycolmap.Rigid3d(pycolmap.Rotation3d(R_CW), -R_CW @ X_WC[:3, 3])
    np.testing.assert_allclose(X_WC_from_cam_from_world(rigid.matrix()), X_WC, atol=1e-9)


def test_sparse_model_transform_keeps_projections():
    pycolmap = pytest.importorskip("pycolmap")
    rng = np.random.default_rng(3)
    camera = pycolmap.Camera.create_from_model_name(1, "SIMPLE_RADIAL", 500.0, 640, 480)
    R = Rotation.random(random_state=4).as_matrix()
    cam_from_world = np.hstack([R, rng.normal(size=(3, 1))])[None]
    points = (R.T @ (np.array([0, 0, 4.0]) + rng.normal(size=(20, 3)) * 0.3 - cam_from_world[0, :, 3]).T).T
    model = SparseModel(("000000.png",), np.array([0]), cam_from_world, points, np.zeros((20, 3), np.uint8), np.arange(20), np.full(20, 2), np.zeros(20), (), camera)
    s, R2, t = 2.5, Rotation.random(random_state=5).as_matrix(), np.array([1.0, -2.0, 0.5])
    moved = model.transformed(s, R2, t)
    np.testing.assert_allclose(moved.centers[0], s * R2 @ model.centers[0] + t, atol=1e-9)
    np.testing.assert_allclose(moved.project(0, moved.points)[0], model.project(0, points)[0], atol=1e-6)
    np.testing.assert_allclose(model.project(0, points)[0], camera.img_from_cam(points @ R.T + cam_from_world[0, :, 3]), atol=1e-6)


def test_similarity_recovers_a_known_transform():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(30, 3))
    R = Rotation.random(random_state=1).as_matrix()
    dst = 0.37 * src @ R.T + np.array([3.0, -1.0, 2.0])
    s, R_est, t = similarity_from_points(src, dst)
    assert s == pytest.approx(0.37, rel=1e-9)
    np.testing.assert_allclose(R_est, R, atol=1e-9)
    np.testing.assert_allclose(t, [3.0, -1.0, 2.0], atol=1e-9)


def test_ransac_plane_finds_the_plane_among_outliers_and_respects_orientation():
    rng = np.random.default_rng(2)
    normal = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    basis = np.linalg.svd(normal[None])[2][1:]
    plane = rng.uniform(-2, 2, size=(400, 2)) @ basis + 0.5 * normal + rng.normal(0, 0.002, (400, 1)) * normal
    wall = np.column_stack([rng.uniform(-2, 2, 600), np.full(600, 1.5), rng.uniform(0, 2, 600)])  # a bigger vertical plane
    pts = np.vstack([plane, wall, rng.uniform(-2, 2, size=(200, 3))])
    n, d, inliers = ransac_plane(pts, 0.01, 500, np.random.default_rng(0), axis=np.array([0, 0, 1.0]), max_angle_deg=30)
    assert abs(n @ normal) > np.cos(np.radians(0.5))
    assert abs(abs(d) - 0.5) < 0.005
    assert inliers[:400].mean() > 0.95 and inliers[400:1000].mean() < 0.05


def test_triangulate_is_exact_for_noise_free_views():
    X = np.array([0.3, -0.2, 5.0])
    projections, pixels = [], []
    K = np.array([[500, 0, 320], [0, 500, 240], [0, 0, 1.0]])
    for k in range(3):
        R = Rotation.from_euler("y", 5 * k, degrees=True).as_matrix()
        P = K @ np.hstack([R, np.array([[-0.2 * k], [0], [0]])])
        x = P @ np.append(X, 1)
        projections.append(P)
        pixels.append(x[:2] / x[2])
    np.testing.assert_allclose(triangulate(projections, pixels), X, atol=1e-9)
