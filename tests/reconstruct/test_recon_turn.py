"""A turn on the spot inside a walk, through frames and SfM (rendered, 30 frames): the rotation-only frames register by
PnP against the map the walk made, at the turn's one centre, and no pair of them is taken for a wrong loop pair."""

import json

import numpy as np
import pytest

TURN_FRAMES = 10
TURN_STEP_DEG = 4.0


@pytest.fixture(scope="module")
def turn(tmp_path_factory):
    pytest.importorskip("pycolmap")
    pytest.importorskip("pydrake")
    from reconstruct import frames, sfm
    from reconstruct.config import FramesConfig, SfmConfig
    from reconstruct.synthetic import RoomSpec, phone_pose, render_poses

    # A sideways pass along the room looking at the +x wall (12 cm a frame: parallax for the map), then a turn on the
    # spot at its end, 4 deg a frame towards +y, the centre fixed (no baseline at all: nothing it sees anew triangulates).
    walk = [phone_pose(np.array([-1.6, y, 1.4]), 0.0, np.radians(20)) for y in np.linspace(-1.2, 1.2, 20)]
    spin = [phone_pose(np.array([-1.6, 1.2, 1.4]), np.radians(TURN_STEP_DEG * (k + 1)), np.radians(20)) for k in range(TURN_FRAMES)]
    root = tmp_path_factory.mktemp("turn")
    video = render_poses(root, RoomSpec(), np.array(walk + spin))
    frames_json = frames.main(FramesConfig(num_frames=len(video.X_WC), min_sharpness_ratio=0.0), video.video, root / "frames")
    conf = SfmConfig(num_threads=2, overlap=4, calibrate_focal=True, loop_check_px=4.0)
    summary = json.loads(sfm.main(conf, frames_json, root / "sfm").read_text())
    return video, root, summary


def test_the_rotation_only_frames_register_at_the_turns_centre(turn):
    """Every frame registers (the registered_fraction gate passes: a turn on the spot is no reason to refuse the twin),
    and after the similarity onto the true centres the turn's ten cameras lie within 3 cm of the one true centre."""
    import pycolmap

    from reconstruct.config import QualityConfig
    from reconstruct.frames import frame_index
    from reconstruct.geometry import similarity_from_points

    video, root, summary = turn
    assert summary["frames_registered"] == summary["frames_total"] == len(video.X_WC)
    assert summary["frames_registered"] / summary["frames_total"] >= QualityConfig().min_registered_fraction
    model = pycolmap.Reconstruction(str(root / "sfm" / "sparse"))
    images = sorted(model.images.values(), key=lambda im: frame_index(im.name))
    est = np.array([im.projection_center() for im in images])
    true = video.X_WC[[frame_index(im.name) for im in images], :3, 3]
    s, R, t = similarity_from_points(est, true)
    error = np.linalg.norm(s * est @ R.T + t - true, axis=1)
    assert np.median(error) < 0.03 and error[-TURN_FRAMES:].max() < 0.03, error


def test_no_pair_of_the_turn_is_deleted_as_a_wrong_loop(turn):
    """The turn's pairs more than ``overlap`` (4) frames apart are long-range pairs from one place: checked by the
    rotation's homography (their epipolar geometry is undefined), they are right and stay. The model's focal length is
    within 2 % of the true 515 px (the view graph's own estimate is not: 385 px on this short walk, 25 % off; the
    mapper refines it)."""
    video, _, summary = turn
    check = summary["loop_check"]
    assert check["long_range_pairs"] > 0 and check["chain_model_registered"] == len(video.X_WC)
    assert check["rejected"] == []
    assert abs(summary["camera"]["params"][0] / video.focal_px - 1) < 0.02
