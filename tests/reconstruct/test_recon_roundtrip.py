"""Round trip at CI scale: render a video of a seeded test room, reconstruct it, compare to the truth.

48 frames at 640x480 of a 6 m x 5 m room (three obstacles, textured walls and
floor, an ArUco marker on a wall), rendered with teacher_drake.world.render, written
as MP4 and run through the whole pipeline with default settings except the
frame count and the marker size.
"""

import json

import numpy as np
import pytest

from reconstruct.config import FramesConfig, ReconstructConfig, ScaleConfig
from reconstruct.evaluate import compare

NUM_FRAMES = 48


@pytest.fixture(scope="module")
def roundtrip(tmp_path_factory):
    pytest.importorskip("pycolmap")
    pytest.importorskip("pydrake")
    from reconstruct.pipeline import run
    from reconstruct.synthetic import render_video

    root = tmp_path_factory.mktemp("roundtrip")
    video = render_video(root, num_frames=NUM_FRAMES, seed=0)
    conf = ReconstructConfig(frames=FramesConfig(num_frames=NUM_FRAMES), scale=ScaleConfig(aruco_size_m=video.marker_size_m))
    report_path = run(conf, video.video, root / "twin", quiet=True)
    return video, root / "twin", json.loads(report_path.read_text())


def test_reconstruction_matches_the_truth(roundtrip):
    from teacher_drake.world.scene_geometry import footprint_polygon

    video, _, report = roundtrip
    truth = {ob.name: footprint_polygon(ob) for ob in video.scene.obstacles if ob.name in video.objects}
    acc = compare(report, video.X_WC, truth)
    assert acc["registered_fraction"] >= 0.95
    assert acc["center_error_max_m"] < 0.02
    assert acc["floor_normal_error_deg"] < 1.0
    assert report["scale"]["source"] == "aruco"
    assert acc["scale_error"] < 0.02
    assert min(acc["obstacle_iou"].values()) >= 0.88, acc["obstacle_iou"]  # measured 0.95 (box_a), 0.97 (box_b), 0.94 (drum); 0.90 for box_a before fit_to_faces
    assert [c["frame_index"] for c in report["cameras"]] == sorted(c["frame_index"] for c in report["cameras"])
    walls = [ob for ob in report["obstacles"] if ob["kind"] == "wall"]
    assert len(walls) == 4


def test_output_is_a_valid_scene_with_report_and_map(roundtrip):
    from teacher_drake.world.scene import load_scene
    from teacher_drake.world.scene_check import validate_scene

    _, twin, report = roundtrip
    scene, folder = load_scene(twin)
    validate_scene(twin)
    assert all(ob.mesh and (folder / ob.mesh).is_file() for ob in scene.obstacles)
    assert scene.floor.mesh and (folder / scene.floor.mesh).is_file()
    assert (twin / "map.png").stat().st_size > 10_000
    assert set(report["timings_s"]) == {"frames", "sfm", "align", "dense", "obstacles", "scene"}
    assert report["sfm"]["mean_reprojection_error_px"] < 1.0
    assert report["frames"]["registered"] == len(report["cameras"])


def test_rendered_twin_looks_like_the_room(roundtrip):
    """A render of the twin from a true camera pose matches the video frame (textures, geometry, alignment)."""
    import cv2

    from reconstruct.geometry import similarity_from_points
    from teacher_drake.world.render import SceneRenderer
    from teacher_drake.world.scene import load_scene

    video, twin, report = roundtrip
    idx = np.array([c["frame_index"] for c in report["cameras"]])
    s, R, t = similarity_from_points(video.X_WC[idx, :3, 3], np.array([c["center"] for c in report["cameras"]]))
    scene, folder = load_scene(twin)
    renderer = SceneRenderer(scene, folder)
    capture = cv2.VideoCapture(str(video.video))
    frames = [capture.read()[1] for _ in range(NUM_FRAMES)]
    errors = []
    for k in (7, 23, 40):
        X = np.eye(4)
        X[:3, :3] = R @ video.X_WC[k, :3, :3]
        X[:3, 3] = s * R @ video.X_WC[k, :3, 3] + t
        twin_img = renderer.render(X, 640, 480, np.radians(50.0)).astype(float)
        real = cv2.cvtColor(frames[k], cv2.COLOR_BGR2RGB).astype(float)
        # Compare blurred images: texture detail at the pixel level is not expected to match.
        errors.append(np.median(np.abs(cv2.GaussianBlur(twin_img, (0, 0), 4) - cv2.GaussianBlur(real, (0, 0), 4))))
    assert max(errors) < 6.0, errors  # grey levels out of 255; a frame 3 steps later is ~15 off


def test_cli_rerun_skips_every_stage(roundtrip, capsys):
    from dcbf.cli import main

    video, twin, _ = roundtrip
    sfm_json = twin / "work" / "sfm" / "sfm.json"
    stamp = sfm_json.stat().st_mtime_ns
    rc = main(["reconstruct", str(video.video), "--out", str(twin), "--aruco-size", str(video.marker_size_m), "--frames", str(NUM_FRAMES), "--quiet"])
    assert rc == 0
    assert sfm_json.stat().st_mtime_ns == stamp
    report = json.loads((twin / "reconstruction_report.json").read_text())
    assert report["timings_s"]["sfm"] < 2.0  # skipped, not recomputed


def test_cli_rejects_a_malformed_known_distance(tmp_path):
    from dcbf.cli import main

    assert main(["reconstruct", str(tmp_path / "v.mp4"), "--out", str(tmp_path / "o"), "--known-distance", "1,2,3"]) == 1
    assert not (tmp_path / "o").exists()


def test_quality_gates_pass_on_the_good_twin_and_trip_when_its_frames_are_shuffled(roundtrip, tmp_path):
    """The good twin passes every check (per-frame marker PnP agrees within 1 %); the same SfM model with the frame
    images shuffled (each image paired with another frame's pose) is refused, naming the marker, unless accepted."""
    import shutil

    from reconstruct.errors import LowQualityError
    from reconstruct.frames import IMAGES_DIR
    from reconstruct.pipeline import run

    video, twin, report = roundtrip
    quality = report["quality"]
    assert quality["passed"] is True and not quality["accepted_low_quality"]
    assert {c["name"] for c in quality["checks"]} >= {"min_camera_height_m", "camera_height_spread", "focal_change", "floor_inliers", "marker_inconsistency",
                                                      "observed_boundary_share", "observed_obstacle_surface", "obstacle_inferred_area", "obstacle_frames_in_view"}
    # The walk loops round the room: every obstacle is seen nearly all round, none has an inferred back.
    objects = [ob for ob in report["obstacles"] if ob["kind"] == "object"]
    assert len(objects) == 3 and all(ob["observed_share"] > 0.8 and not ob["back_inferred"] for ob in objects), objects
    assert report["marker"]["pnp_frames"] >= 3 and report["marker"]["pnp_spread"] < 0.01

    broken = tmp_path / "broken"
    for stage in ("frames", "sfm"):
        shutil.copytree(twin / "work" / stage, broken / "work" / stage)
    images = sorted((broken / "work" / "frames" / IMAGES_DIR).iterdir())
    data = [p.read_bytes() for p in images]
    order = np.random.default_rng(0).permutation(len(images))
    for p, k in zip(images, order):
        p.write_bytes(data[k])
    conf = ReconstructConfig(frames=FramesConfig(num_frames=NUM_FRAMES), scale=ScaleConfig(aruco_size_m=video.marker_size_m))
    with pytest.raises(LowQualityError, match="(?s)marker_inconsistency.*Remedy.*--accept-low-quality"):
        run(conf, video.video, broken, quiet=True)
    assert not (broken / "scene.yaml").exists() and not (broken / "reconstruction_report.json").exists()
