"""Gravity and metric scale on synthetic data whose answer is known by construction."""

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from reconstruct.align import (
    camera_height_scale,
    camera_up,
    fit_floor,
    known_distance_scale,
    marker_scale,
    parse_known_distance,
    world_from_model_transform,
)
from reconstruct.errors import ReconstructionError
from reconstruct.model import SparseModel

pycolmap = pytest.importorskip("pycolmap")
F, W, H = 500.0, 640, 480


def look_at(p, target):
    """cam_from_world (3, 4) of an upright OpenCV camera at p looking at target (W, z up)."""
    z = (target - p) / np.linalg.norm(target - p)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    R_WC = np.column_stack([x, np.cross(z, x), z])
    return np.hstack([R_WC.T, (-R_WC.T @ p)[:, None]])


def model_of(cam_from_world_W, points_W, units_per_metre, M_from_W_rotation, observations=(), names=None):
    """A SparseModel in a model frame M: p_M = units_per_metre * R @ p_W."""
    R = M_from_W_rotation
    cams = []
    for P in cam_from_world_W:
        R_cw = P[:, :3] @ R.T
        c_M = units_per_metre * R @ (-P[:, :3].T @ P[:, 3])
        cams.append(np.hstack([R_cw, (-R_cw @ c_M)[:, None]]))
    n = len(cams)
    camera = pycolmap.Camera.create_from_model_name(1, "SIMPLE_PINHOLE", F, W, H)
    return SparseModel(tuple(names or [f"{i:06d}.png" for i in range(n)]), np.arange(n), np.array(cams), units_per_metre * points_W @ R.T,
                       np.zeros((len(points_W), 3), np.uint8), np.arange(len(points_W)), np.full(len(points_W), 3), np.zeros(len(points_W)),
                       tuple(observations), camera)


def room_points(rng):
    floor = np.column_stack([rng.uniform(-3, 3, 3000), rng.uniform(-2, 2, 3000), rng.normal(0, 0.003, 3000)])
    ceiling = np.column_stack([rng.uniform(-3, 3, 5000), rng.uniform(-2, 2, 5000), np.full(5000, 2.5)])
    wall = np.column_stack([np.full(4000, 3.0), rng.uniform(-2, 2, 4000), rng.uniform(0, 2.5, 4000)])
    box = np.column_stack([rng.uniform(0, 0.5, 800), rng.uniform(0, 0.5, 800), np.full(800, 0.7)])
    return np.vstack([floor, ceiling, wall, box])


def test_floor_is_found_below_the_cameras_even_when_a_ceiling_has_more_points():
    rng = np.random.default_rng(0)
    pts = room_points(rng)
    cams = [look_at(np.array([2 * np.cos(a), 1.5 * np.sin(a), 1.4]), np.array([0, 0, 0.5])) for a in np.linspace(0, 6, 20)]
    R = Rotation.random(random_state=1).as_matrix()
    model = model_of(cams, pts, 0.3, R)
    up = camera_up(model.cam_from_world)
    assert up @ (R @ [0, 0, 1.0]) > np.cos(np.radians(25))  # cameras pitched down ~20 deg
    normal, offset, inliers = fit_floor(model.points, model.centers, up, 0.005, 1000, seed=0)
    assert np.degrees(np.arccos(normal @ (R @ [0, 0, 1.0]))) < 0.2
    assert inliers[:3000].mean() > 0.95 and inliers[3000:].mean() < 0.01
    s, R_WM, t = world_from_model_transform(normal, offset, 1 / 0.3, model.cam_from_world[0])
    floor_W = s * model.points[:3000] @ R_WM.T + t
    assert np.abs(floor_W[:, 2]).max() < 0.015
    centers_W = s * model.centers @ R_WM.T + t
    np.testing.assert_allclose(centers_W[:, 2], 1.4, atol=0.005)
    np.testing.assert_allclose(centers_W[0, :2], 0.0, atol=1e-9)  # origin: the first camera's foot


def test_no_floor_gives_a_clear_error():
    rng = np.random.default_rng(1)
    wall = np.column_stack([np.full(500, 3.0), rng.uniform(-2, 2, 500), rng.uniform(0, 2.5, 500)])
    cams = [look_at(np.array([0, y, 1.4]), np.array([3, y, 1.4])) for y in np.linspace(-1, 1, 10)]
    model = model_of(cams, wall, 1.0, np.eye(3))
    with pytest.raises(ReconstructionError, match="no floor plane"):
        fit_floor(model.points, model.centers, camera_up(model.cam_from_world), 0.005, 300, seed=0)


def test_camera_height_prior_and_its_warning():
    est = camera_height_scale(np.array([2.0, 2.1, 1.9, 2.05]), 1.4)
    assert est.metres_per_unit == pytest.approx(1.4 / 2.025)
    assert est.source == "camera_height" and "LEAST ACCURATE" in est.detail and est.rel_uncertainty >= 0.1


def test_parse_known_distance():
    kd = parse_known_distance("40:102,388.5,530,371,1.20")
    assert (kd.frame_index, kd.pixel1, kd.pixel2, kd.metres) == (40, (102.0, 388.5), (530.0, 371.0), 1.2)
    for bad in ("40:1,2,3,4", "1,2,3,4,5", "4:1,2,3,4,-1"):
        with pytest.raises(ValueError, match="FRAME:X1,Y1,X2,Y2,METRES|positive"):
            parse_known_distance(bad)


def test_known_distance_scale_recovers_model_units():
    rng = np.random.default_rng(2)
    # A textured wall 3 m in front of the camera; two pixels picked on it 1.0 m apart.
    pts = np.column_stack([rng.uniform(-1.5, 1.5, 400), np.full(400, 3.0), rng.uniform(0.2, 2.2, 400)])
    cam = look_at(np.array([0, 0, 1.2]), np.array([0, 3, 1.2]))
    model = model_of([cam], pts, 0.25, Rotation.random(random_state=3).as_matrix())
    p_C = pts @ cam[:, :3].T + cam[:, 3]
    pix = F * p_C[:, :2] / p_C[:, 2:] + [W / 2, H / 2]  # COLMAP pixels
    model = model.__class__(**{**model.__dict__, "observations": ((pix, np.arange(400)),)})
    ends = np.array([[-0.5, 3.0, 1.2], [0.5, 3.0, 1.2]]) @ cam[:, :3].T + cam[:, 3]
    picked = F * ends[:, :2] / ends[:, 2:] + [W / 2, H / 2] - 0.5  # OpenCV pixels, as a user picks them
    text = "0:{},{},{},{},1.0".format(*picked.ravel())
    est = known_distance_scale(model, parse_known_distance(text), image_scale=1.0)
    assert est.metres_per_unit == pytest.approx(1 / 0.25, rel=0.005)
    with pytest.raises(ReconstructionError, match="not a registered frame"):
        known_distance_scale(model, parse_known_distance(text.replace("0:", "7:", 1)), 1.0)


def render_marker(img, tex, quad, cam):
    """Paint the bordered marker texture (square) onto img where quad (4, 3; W) projects in camera cam."""
    p_C = quad @ cam[:, :3].T + cam[:, 3]
    img_px = F * p_C[:, :2] / p_C[:, 2:] + [W / 2, H / 2] - 0.5  # OpenCV pixel convention
    n = tex.shape[0] - 0.5
    Hm = cv2.getPerspectiveTransform(np.float32([[-0.5, -0.5], [n, -0.5], [n, n], [-0.5, n]]), img_px.astype(np.float32))
    warped = cv2.warpPerspective(cv2.cvtColor(tex, cv2.COLOR_GRAY2BGR), Hm, (W, H), flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.full(tex.shape, 255, np.uint8), Hm, (W, H)) > 128
    img[mask] = warped[mask]


def test_marker_scale_from_rendered_views(tmp_path):
    size_m, units_per_metre = 0.3, 0.4
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    texture = lambda marker_id: cv2.copyMakeBorder(cv2.aruco.generateImageMarker(dictionary, marker_id, 240), 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255)
    square = np.array([[-1, 0, 1], [1, 0, 1], [1, 0, -1], [-1, 0, -1]]) / 2  # top-left first, seen from -y
    # The real marker (id 3) on the plane y = 2, and a half-size impostor (id 9) seen in only 3 frames.
    c = np.array([0.2, 2.0, 1.2])
    quad = c + square * size_m * 320 / 240
    impostor = np.array([-0.6, 2.0, 1.5]) + square * 0.5 * size_m * 320 / 240
    cams = []
    for k, x in enumerate(np.linspace(-0.8, 0.8, 5)):
        cam = look_at(np.array([x, 0.0, 1.3]), c)
        img = np.full((H, W, 3), 90, np.uint8)
        render_marker(img, texture(3), quad, cam)
        if k < 3:
            render_marker(img, texture(9), impostor, cam)
        cv2.imwrite(str(tmp_path / f"{k:06d}.png"), img)
        cams.append(cam)
    model = model_of(cams, np.zeros((0, 3)), units_per_metre, Rotation.random(random_state=4).as_matrix())
    est = marker_scale(model, tmp_path, "DICT_4X4_50", size_m)
    assert est is not None and est.source == "aruco"
    assert est.metres_per_unit == pytest.approx(1 / units_per_metre, rel=0.005)
    assert "id 3 in 5 frames" in est.detail and "id 9" not in est.detail
    assert marker_scale(model, tmp_path, "DICT_6X6_250", size_m) is None  # wrong dictionary: no marker
    with pytest.raises(ValueError, match="unknown ArUco dictionary"):
        marker_scale(model, tmp_path, "DICT_NOPE", size_m)
