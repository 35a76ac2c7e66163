"""A breathing focal length, refined per frame (reconstruct.sfm._refine_focal_per_frame; SfmConfig.refine_focal_per_frame).

The oracle is built by hand, no rendering: 16 cameras along a sideways pass, turned towards the box's middle, 600 points in a box 2.5-5 m ahead (not a
plane: zoom and dolly differ where depths differ), each frame's focal 500 px times 1 + 2 % sin (a slow breathing),
observations projected with each frame's own focal plus 0.2 px noise. Bundle-adjusted with one shared focal (what the
mapper does), the centres land off along the optical axes; split into one camera per frame, the focal lengths follow
the breathing and the centres come back."""

import numpy as np
import pytest

F_PX = 500.0
BREATHING = 0.02
FRAMES = 16


def _quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _write_model(folder, cam_from_world, focal_px, points, pixels_noise: float, rng) -> None:
    """A COLMAP text model (no rigs.txt / frames.txt: COLMAP reads it as one rig and one frame per camera and image)
    with one shared camera at F_PX, the true poses and points, and observations made with the per-frame focal_px."""
    folder.mkdir(parents=True)
    (folder / "cameras.txt").write_text(f"1 SIMPLE_RADIAL 640 480 {F_PX} 320 240 0\n")
    observed = []
    for T, f in zip(cam_from_world, focal_px):
        p_C = points @ T[:3, :3].T + T[:3, 3]
        uv = f * p_C[:, :2] / p_C[:, 2:3] + np.array([320.0, 240.0]) + rng.normal(0.0, pixels_noise, (len(points), 2))
        seen = (p_C[:, 2] > 0.5) & (uv[:, 0] > 0) & (uv[:, 0] < 640) & (uv[:, 1] > 0) & (uv[:, 1] < 480)
        observed.append((uv, np.flatnonzero(seen)))
    counts = np.bincount(np.concatenate([seen for _, seen in observed]), minlength=len(points))
    tracks = {j: [] for j in np.flatnonzero(counts >= 2)}
    lines = []
    for i, (T, (uv, seen)) in enumerate(zip(cam_from_world, observed)):
        seen = [j for j in seen if j in tracks]
        lines.append(f"{i + 1} {' '.join(map(str, _quaternion_wxyz(T[:3, :3])))} {' '.join(map(str, T[:3, 3]))} 1 {i:06d}.png")
        lines.append(" ".join(f"{uv[j, 0]} {uv[j, 1]} {j + 1}" for j in seen))
        for k, j in enumerate(seen):
            tracks[j].append((i + 1, k))
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    (folder / "points3D.txt").write_text("".join(
        f"{j + 1} {' '.join(map(str, points[j]))} 128 128 128 0 {' '.join(f'{a} {b}' for a, b in track)}\n" for j, track in tracks.items()))


def _centre_errors(model, X_WC_true: np.ndarray) -> np.ndarray:
    from reconstruct.geometry import similarity_from_points

    images = sorted(model.images.values(), key=lambda im: im.name)
    est = np.array([im.projection_center() for im in images])
    true = X_WC_true[[int(im.name[:6]) for im in images], :3, 3]
    s, R, t = similarity_from_points(est, true)
    return np.linalg.norm(s * est @ R.T + t - true, axis=1)


@pytest.fixture(scope="module")
def breathing(tmp_path_factory):
    pycolmap = pytest.importorskip("pycolmap")
    from reconstruct.synthetic import phone_pose

    rng = np.random.default_rng(3)
    # Looking at the box's middle from along the pass (up to 30 deg of heading): a pass that only translates, all
    # views parallel, leaves the focal to the depths (the shared adjustment drifted to 409 px from the true 500).
    X_WC = np.array([phone_pose(np.array([-1.5, y, 1.4]), np.arctan2(-y, 3.75), np.radians(10)) for y in np.linspace(-2.0, 2.0, FRAMES)])
    cam_from_world = np.array([np.linalg.inv(X)[:3] for X in X_WC])
    focal = F_PX * (1.0 + BREATHING * np.sin(np.linspace(0.0, 2 * np.pi, FRAMES)))
    points = np.column_stack([rng.uniform(1.0, 3.5, 600), rng.uniform(-2.5, 2.5, 600), rng.uniform(0.0, 2.6, 600)])
    root = tmp_path_factory.mktemp("breathing")
    _write_model(root / "text", cam_from_world, focal, points, 0.2, rng)
    shared = pycolmap.Reconstruction(str(root / "text"))
    options = pycolmap.BundleAdjustmentOptions()
    options.refine_principal_point = False
    options.refine_extra_params = False
    pycolmap.bundle_adjustment(shared, options)
    return X_WC, focal, shared, root


def test_the_shared_focal_puts_the_centres_off(breathing):
    """The oracle's premise: one focal for all leaves the centres centimetres off (depth x focal error)."""
    X_WC, _, shared, _ = breathing
    assert np.median(_centre_errors(shared, X_WC)) > 0.01


def test_a_focal_per_frame_follows_the_breathing_and_brings_the_centres_back(breathing):
    from reconstruct import sfm
    from reconstruct.config import SfmConfig
    from reconstruct.model import median_focal_camera

    X_WC, focal, shared, root = breathing
    refined, info = sfm._refine_focal_per_frame(SfmConfig(refine_focal_per_frame=True, num_threads=1), shared, root / "sfm")
    assert info["refined"] and refined.num_cameras() == FRAMES, info
    images = sorted(refined.images.values(), key=lambda im: im.name)
    estimated = np.array([refined.cameras[im.camera_id].mean_focal_length() for im in images])
    # The focal lengths up to the model's one scale-free freedom of a common factor: their pattern is the breathing.
    relative = estimated / np.median(estimated) - focal / np.median(focal)
    assert np.abs(relative).max() < 0.004, relative
    before, after = _centre_errors(shared, X_WC), _centre_errors(refined, X_WC)
    assert np.median(after) < 0.3 * np.median(before), (np.median(before), np.median(after))
    assert median_focal_camera(refined).mean_focal_length() == pytest.approx(np.sort(estimated)[FRAMES // 2])


def test_a_focal_that_moves_too_far_keeps_the_shared_camera(breathing):
    """The guard: a breathing of 2 % is over an allowed change of 1 %, so the shared model comes back unchanged."""
    from reconstruct import sfm
    from reconstruct.config import SfmConfig

    _, _, shared, root = breathing
    kept, info = sfm._refine_focal_per_frame(SfmConfig(refine_focal_per_frame=True, focal_per_frame_max_change=0.01, num_threads=1), shared, root / "guard")
    assert not info["refined"] and info["max_change"] > 0.01
    assert kept is shared and kept.num_cameras() == 1


def test_the_dense_stage_warps_a_frame_from_its_own_focal_to_the_shared_one(tmp_path):
    """reconstruct.dense.load_gray with ``K_to``: a dot seen at pixel u by a frame of focal 520 px lies where the same
    ray falls with the shared 500 px (the depth images share one K); without ``K_to`` nothing moves."""
    import cv2

    from reconstruct.dense import load_gray, scaled_K

    K_own = np.array([[520.0, 0, 319.5], [0, 520.0, 239.5], [0, 0, 1]])
    K_to = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    image = np.zeros((480, 640), np.uint8)
    u, v = 560, 400
    image[v - 3:v + 4, u - 3:u + 4] = 255
    cv2.imwrite(str(tmp_path / "f.png"), image)

    def centroid(img):
        ys, xs = np.nonzero(img > 0.2)
        w = img[ys, xs]
        return np.array([xs @ w, ys @ w]) / w.sum()

    same, K_same = load_gray(tmp_path / "f.png", K_own, np.zeros(5), 0.5)
    warped, K = load_gray(tmp_path / "f.png", K_own, np.zeros(5), 0.5, K_to=K_to)
    np.testing.assert_allclose(K, scaled_K(K_to, 0.5))
    ray = np.linalg.solve(K_own, [u, v, 1.0])
    expected = (K @ ray)[:2]
    assert np.linalg.norm(centroid(warped) - expected) < 0.3, (centroid(warped), expected)
    assert np.linalg.norm(centroid(same) - (K_same @ ray)[:2]) < 0.3
    assert np.linalg.norm(expected - (K_same @ ray)[:2]) > 5.0  # the two differ by more than the tolerance
