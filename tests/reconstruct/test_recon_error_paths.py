"""Reconstruction paths no round trip reaches: the scale fall-through (marker -> known distance -> camera
height) on a model whose metric scale is known by construction, and the errors for too few sharp frames,
too few triangulated features, no initial pair and a video in disconnected pieces."""

from __future__ import annotations

import json
import re

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from reconstruct import align
from reconstruct.config import FramesConfig, ScaleConfig
from reconstruct.errors import ReconstructionError
from reconstruct.frames import FRAMES_JSON, IMAGES_DIR, frame_name
from reconstruct.model import SparseModel

pycolmap = pytest.importorskip("pycolmap")

F, W, H = 500.0, 640, 480
UNITS_PER_METRE = 0.4
"""The synthetic model's scale: 1 m is 0.4 model units, so every scale source must find 2.5 m per unit."""
CAMERA_HEIGHT_M = 1.3
MARKER_M = 0.3
MARKER_CENTRE_W = np.array([0.2, 4.0, 1.2])
R_MW = Rotation.from_euler("zyx", [40.0, -25.0, 70.0], degrees=True).as_matrix()
"""Model frame M: p_M = UNITS_PER_METRE * R_MW @ p_W (COLMAP's frame has no gravity and no scale)."""


def look_at(p, target):
    """cam_from_world (3, 4) of an upright OpenCV camera at p looking at target (W, z up)."""
    z = (target - p) / np.linalg.norm(target - p)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    R_WC = np.column_stack([x, np.cross(z, x), z])
    return np.hstack([R_WC.T, (-R_WC.T @ p)[:, None]])


def project(cam, p_W):
    """COLMAP pixels (M, 2) and depths (M,) of W points in an OpenCV camera with focal F, centre (W/2, H/2)."""
    p_C = p_W @ cam[:, :3].T + cam[:, 3]
    return F * p_C[:, :2] / p_C[:, 2:] + [W / 2, H / 2], p_C[:, 2]


def marker_image(cam):
    """A grey frame showing the DICT_4X4_50 marker 3 (black square MARKER_M wide) on the wall y = 4 m."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    tex = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(dictionary, 3, 240), 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255)
    half = MARKER_M * 320 / 240 / 2  # the texture's white border widens the printed square
    quad = MARKER_CENTRE_W + np.array([[-half, 0, half], [half, 0, half], [half, 0, -half], [-half, 0, -half]])
    corners = project(cam, quad)[0] - 0.5  # OpenCV pixels
    n = tex.shape[0] - 0.5
    Hm = cv2.getPerspectiveTransform(np.float32([[-0.5, -0.5], [n, -0.5], [n, n], [-0.5, n]]), corners.astype(np.float32))
    img = np.full((H, W, 3), 90, np.uint8)
    warped = cv2.warpPerspective(cv2.cvtColor(tex, cv2.COLOR_GRAY2BGR), Hm, (W, H), flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.full(tex.shape, 255, np.uint8), Hm, (W, H)) > 128
    img[mask] = warped[mask]
    return img


def room_points(rng):
    floor = np.column_stack([rng.uniform(-2, 2, 1500), rng.uniform(0.5, 4, 1500), np.zeros(1500)])
    wall = np.column_stack([rng.uniform(-2, 2, 1500), np.full(1500, 4.0), rng.uniform(0.0, 2.5, 1500)])
    return np.vstack([floor, wall])


CAMS_W = [look_at(np.array([x, 0.0, CAMERA_HEIGHT_M]), np.array([0.2, 4.0, 0.9])) for x in np.linspace(-0.8, 0.8, 6)]


def write_model(folder, points_W, cams_W):
    """A COLMAP model of the room in frame M (as SfM would leave it): cameras, points and their observations."""
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera.create_from_model_name(1, "SIMPLE_PINHOLE", F, W, H))
    points_M = UNITS_PER_METRE * points_W @ R_MW.T
    tracks = [[] for _ in points_W]
    for i, cam in enumerate(cams_W):
        pix, depth = project(cam, points_W)
        seen = np.flatnonzero((depth > 0) & (pix[:, 0] > 0) & (pix[:, 0] < W) & (pix[:, 1] > 0) & (pix[:, 1] < H))
        R_cm = cam[:, :3] @ R_MW.T
        t_cm = UNITS_PER_METRE * cam[:, 3]
        image = pycolmap.Image(name=frame_name(i), keypoints=pix[seen], camera_id=1, image_id=i + 1)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(np.hstack([R_cm, t_cm[:, None]])))
        for k, p in enumerate(seen):
            tracks[p].append(pycolmap.TrackElement(i + 1, k))
    for xyz, track in zip(points_M, tracks):
        if len(track) >= 2:
            rec.add_point3D(xyz, pycolmap.Track(track))
    folder.mkdir(parents=True)
    rec.write(str(folder))


def write_frames(folder, images):
    (folder / IMAGES_DIR).mkdir(parents=True)
    for k, img in enumerate(images):
        cv2.imwrite(str(folder / IMAGES_DIR / frame_name(k)), img)
    records = [{"name": frame_name(k), "frame_index": k, "timestamp_s": k / 10} for k in range(len(images))]
    (folder / FRAMES_JSON).write_text(json.dumps({"frames": records, "num_decoded": len(images), "image_scale": 1.0}))
    return folder / FRAMES_JSON


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """(sfm dir, frames.json with the marker in view, frames.json of the same poses without it)."""
    root = tmp_path_factory.mktemp("room")
    write_model(root / "sfm" / align.MODEL_DIR, room_points(np.random.default_rng(0)), CAMS_W)
    with_marker = write_frames(root / "marker", [marker_image(cam) for cam in CAMS_W])
    without = write_frames(root / "plain", [np.full((H, W, 3), 90, np.uint8) for _ in CAMS_W])
    return root / "sfm", with_marker, without


def known_distance(metres: float) -> str:
    """Two pixels of frame 0 on the wall, 1 m apart in truth, claimed to be ``metres`` apart."""
    ends = np.array([[-0.6, 4.0, 0.6], [0.4, 4.0, 0.6]])
    picked = project(CAMS_W[0], ends)[0] - 0.5  # OpenCV pixels, as a user picks them
    return "0:{},{},{},{},{}".format(*picked.ravel(), metres)


def scale_of(tmp_path, sfm_dir, frames_json, conf):
    out = align.main(conf, frames_json, sfm_dir, tmp_path / "align")
    return json.loads(out.read_text())["scale"]


def test_marker_first_even_when_a_known_distance_is_given(room, tmp_path):
    sfm_dir, with_marker, _ = room
    conf = ScaleConfig(aruco_size_m=MARKER_M, known_distance=known_distance(2.0), camera_height_m=2 * CAMERA_HEIGHT_M)  # the others are wrong
    scale = scale_of(tmp_path, sfm_dir, with_marker, conf)
    assert scale["source"] == "aruco"
    assert scale["metres_per_unit"] == pytest.approx(1 / UNITS_PER_METRE, rel=0.01)


def test_no_marker_in_view_falls_back_to_the_known_distance(room, tmp_path, caplog):
    sfm_dir, _, without = room
    conf = ScaleConfig(aruco_size_m=MARKER_M, known_distance=known_distance(1.0), camera_height_m=2 * CAMERA_HEIGHT_M)
    scale = scale_of(tmp_path, sfm_dir, without, conf)
    assert scale["source"] == "known_distance"
    assert scale["metres_per_unit"] == pytest.approx(1 / UNITS_PER_METRE, rel=0.01)
    assert "falling back" in caplog.text


def test_without_marker_and_known_distance_the_camera_height_sets_the_scale(room, tmp_path):
    sfm_dir, _, without = room
    # A claimed height of twice the true one doubles the scale: proof that this source was the one used.
    scale = scale_of(tmp_path, sfm_dir, without, ScaleConfig(aruco_size_m=MARKER_M, camera_height_m=2 * CAMERA_HEIGHT_M))
    assert scale["source"] == "camera_height" and "LEAST ACCURATE" in scale["detail"]
    assert scale["metres_per_unit"] == pytest.approx(2 / UNITS_PER_METRE, rel=0.005)  # floor fit: 0.15 % off
    # No marker size at all: the marker in view is not even looked for.
    _, with_marker, _ = room
    scale = scale_of(tmp_path / "b", sfm_dir, with_marker, ScaleConfig(aruco_size_m=0.0, camera_height_m=CAMERA_HEIGHT_M))
    assert scale["source"] == "camera_height"
    assert scale["metres_per_unit"] == pytest.approx(1 / UNITS_PER_METRE, rel=0.005)


def test_known_distance_on_a_frame_with_too_few_triangulated_features():
    camera = pycolmap.Camera.create_from_model_name(1, "SIMPLE_PINHOLE", F, W, H)
    pts = np.column_stack([np.linspace(-1, 1, 5), np.full(5, 3.0), np.full(5, 1.2)])
    pix = project(CAMS_W[0], pts)[0]
    model = SparseModel((frame_name(0),), np.array([0]), CAMS_W[0][None], pts, np.zeros((5, 3), np.uint8), np.arange(5), np.full(5, 2),
                        np.zeros(5), ((pix, np.arange(5)),), camera)
    with pytest.raises(ReconstructionError, match="frame 0 has only 5 triangulated features; pick another frame"):
        align.known_distance_scale(model, align.parse_known_distance("0:100,200,300,200,1.0"), 1.0)


def test_too_few_sharp_frames(tmp_path):
    from reconstruct.frames import main as extract

    rng = np.random.default_rng(0)
    base = (rng.random((480, 640, 3)) * 255).astype(np.uint8)
    video = tmp_path / "v.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (320, 240))
    for k in range(12):
        frame = base[k : k + 240, 2 * k : 2 * k + 320].copy()
        writer.write(cv2.GaussianBlur(frame, (0, 0), 6) if k in (2, 6, 10) else frame)
    writer.release()
    with pytest.raises(ReconstructionError, match=r"only 9 sharp frames \(need 10\). Move more slowly"):
        extract(FramesConfig(num_frames=20, min_frames=10, max_size_px=160), video, tmp_path / "frames")
    assert not (tmp_path / "frames" / FRAMES_JSON).exists()
    # asking to keep fewer frames than SfM needs names that, not the video's sharpness
    with pytest.raises(ReconstructionError, match=r"frames to keep \(8\) is below the 10 .* \(--frames\)"):
        extract(FramesConfig(num_frames=8, min_frames=10, max_size_px=160), video, tmp_path / "frames")


def rendered_walk(scene_name: str, frames: int, size=(320, 240)) -> list[np.ndarray]:
    """BGR frames of a camera sliding sideways (6 cm a frame) through a built-in scene: real parallax."""
    from teacher_drake.world.render import SceneRenderer, fov_y_from_x, robot_camera_pose
    from teacher_drake.world.scenarios import sample_trial
    from teacher_drake.world.scene import load_scene

    scene, folder = load_scene(scene_name)
    renderer = SceneRenderer(scene, folder)
    x0, y0, psi = sample_trial(scene_name, 0, 0).start
    out = []
    for k in range(frames):
        s = 0.06 * k
        X_WC = robot_camera_pose(x0 + s * np.cos(psi + 1.2), y0 + s * np.sin(psi + 1.2), psi, 0.1, 1.2, np.deg2rad(15))
        out.append(renderer.render(X_WC, *size, fov_y_from_x(np.deg2rad(70), *size))[:, :, ::-1].copy())
    return out


def run_sfm(tmp_path, images):
    from reconstruct.config import SfmConfig
    from reconstruct.sfm import main as sfm

    return sfm(SfmConfig(num_threads=2, max_num_features=1024), write_frames(tmp_path / "frames", images), tmp_path / "sfm")


@pytest.mark.expensive
def test_a_camera_that_never_moves_has_no_initial_pair(tmp_path):
    """Twelve views from one spot (pixel noise apart): they match, but nothing triangulates (~15 s)."""
    still = rendered_walk("lobby", 1)[0]
    images = [np.clip(still.astype(int) + np.random.default_rng(k).integers(-2, 3, still.shape), 0, 255).astype(np.uint8) for k in range(12)]
    with pytest.raises(ReconstructionError, match="no initial pair: the camera barely translates"):
        run_sfm(tmp_path, images)


@pytest.mark.expensive
def test_a_video_of_three_unrelated_walks_is_in_disconnected_pieces(tmp_path):
    """Three rooms one after another: each walk reconstructs alone, none joins another (~30 s)."""
    images = rendered_walk("lobby", 11) + rendered_walk("library", 11) + rendered_walk("outside", 11)
    with pytest.raises(ReconstructionError, match=r"registers (\d+) of 33 frames \(need 50%\): the video breaks into disconnected pieces") as err:
        run_sfm(tmp_path, images)
    assert int(re.search(r"registers (\d+) of", str(err.value)).group(1)) <= 11  # at most one walk
