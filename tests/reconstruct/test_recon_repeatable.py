"""The same frames and the same SfmConfig (seed included) give the same model, run after run (rendered, 16 frames).

Before every ``random_seed`` in pycolmap's options was set (reconstruct.sfm.seed_options), the two-view verification's
RANSAC drew a seed from the clock: the verified pairs, and so the model, differed from one run to the next on the same
frames (phone room 3: 2.0 cm once, 37 cm another time; docs/reconstruct.md, issue 40)."""

import json

import numpy as np
import pytest


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    pytest.importorskip("pycolmap")
    pytest.importorskip("pydrake")
    from reconstruct import frames, sfm
    from reconstruct.config import FramesConfig, SfmConfig
    from reconstruct.synthetic import RoomSpec, phone_pose, render_poses

    # A sideways pass along the room looking at the +x wall, 16 cm a frame.
    walk = [phone_pose(np.array([-1.6, y, 1.4]), 0.0, np.radians(20)) for y in np.linspace(-1.2, 1.2, 16)]
    root = tmp_path_factory.mktemp("repeatable")
    video = render_poses(root, RoomSpec(), np.array(walk))
    frames_json = frames.main(FramesConfig(num_frames=len(video.X_WC), min_sharpness_ratio=0.0), video.video, root / "frames")
    conf = SfmConfig(num_threads=2, overlap=6, seed=7)
    runs = [json.loads(sfm.main(conf, frames_json, root / f"sfm{k}").read_text()) for k in range(2)]
    return video, root, runs


def _verified_pairs(database) -> dict:
    """(name, name) -> inlier matches of every verified pair in a COLMAP database (image ids differ between runs: the
    extraction's threads number the images in the order they finish)."""
    import pycolmap

    with pycolmap.Database.open(str(database)) as db:
        names = {im.image_id: im.name for im in db.read_all_images()}
        pair_ids, inliers = db.read_two_view_geometry_num_inliers()
    return {tuple(sorted(names[i] for i in pycolmap.pair_id_to_image_pair(pid))): int(n) for pid, n in zip(pair_ids, inliers)}


def _poses(sparse_dir) -> tuple[list[str], np.ndarray]:
    import pycolmap

    model = pycolmap.Reconstruction(str(sparse_dir))
    images = sorted(model.images.values(), key=lambda im: im.name)
    return [im.name for im in images], np.array([im.cam_from_world().matrix() for im in images])


def test_the_images_are_numbered_in_the_videos_order(two_runs):
    """COLMAP's image ids follow the frames' order in both runs (SfmConfig.repeatable: on two extraction threads they
    follow the order the threads finish in, which varies, and the mapping goes by them)."""
    import pycolmap

    _, root, _ = two_runs
    for k in range(2):
        with pycolmap.Database.open(str(root / f"sfm{k}" / "database.db")) as db:
            images = sorted(db.read_all_images(), key=lambda im: im.image_id)
        assert [im.name for im in images] == sorted(im.name for im in images)


def test_the_verified_pairs_are_the_same(two_runs):
    """Every verified pair has the same inlier count in both runs: the verification's RANSAC is seeded."""
    _, root, _ = two_runs
    first, second = _verified_pairs(root / "sfm0" / "database.db"), _verified_pairs(root / "sfm1" / "database.db")
    assert len(first) > 30
    assert first == second, {k: (first.get(k), second.get(k)) for k in set(first) | set(second) if first.get(k) != second.get(k)}


def test_the_model_is_the_same(two_runs):
    """Same frames registered, same poses (to 1e-6 in the model's units: multithreaded bundle adjustment sums in a
    varying order, so bit equality is not promised), and the same camera error against the truth to 0.1 mm."""
    from reconstruct.frames import frame_index
    from reconstruct.geometry import similarity_from_points

    video, root, runs = two_runs
    assert runs[0]["frames_registered"] == runs[1]["frames_registered"] == len(video.X_WC)
    (names0, poses0), (names1, poses1) = _poses(root / "sfm0" / "sparse"), _poses(root / "sfm1" / "sparse")
    assert names0 == names1
    assert np.abs(poses0 - poses1).max() < 1e-6
    errors = []
    for poses in (poses0, poses1):
        centres = -np.einsum("nji,nj->ni", poses[:, :3, :3], poses[:, :3, 3])
        true = video.X_WC[[frame_index(n) for n in names0], :3, 3]
        s, R, t = similarity_from_points(centres, true)
        errors.append(np.linalg.norm(s * centres @ R.T + t - true, axis=1))
    assert np.abs(errors[0] - errors[1]).max() < 1e-4


def test_a_repeatable_run_matches_and_verifies_on_one_thread():
    """The race the two-run test above can only catch now and then (under full load): more matching threads verify a
    pair with the draws of whichever thread takes it. Repeatable runs use one; the others as many as asked."""
    pytest.importorskip("pycolmap")
    from reconstruct.config import SfmConfig
    from reconstruct.sfm import matching_options

    assert matching_options(SfmConfig(num_threads=4, repeatable=True)).num_threads == 1
    assert matching_options(SfmConfig(num_threads=4, repeatable=False)).num_threads == 4
