"""SIFT extraction on several processes (here three) gives the database one thread gives (reconstruct.features): the same images in
the video's order, ids, one shared camera and rig, a frame per image, and bit-identical keypoints and descriptors."""

from pathlib import Path

import numpy as np
import pytest

from reconstruct.features import MIN_FRAMES_PER_PART, extract, parts_for


def test_parts_are_contiguous_cover_every_frame_and_hold_enough_frames():
    for n, threads in ((240, 2), (96, 3), (17, 4), (5, 2), (240, -1)):
        parts = parts_for(n, threads)
        assert parts[0].start == 0 and parts[-1].stop == n
        assert all(a.stop == b.start for a, b in zip(parts, parts[1:]))
        assert len(parts) == 1 or min(p.stop - p.start for p in parts) >= MIN_FRAMES_PER_PART
    assert len(parts_for(240, 2)) == 2 and len(parts_for(240, 1)) == 1 and len(parts_for(10, 2)) == 1


def _database(path: Path) -> dict:
    import pycolmap

    with pycolmap.Database.open(str(path)) as db:
        images = sorted(db.read_all_images(), key=lambda im: im.image_id)
        return {
            "cameras": [(c.camera_id, c.model.name, tuple(c.params)) for c in db.read_all_cameras()],
            "rigs": len(db.read_all_rigs()),
            "frames": sorted(str(f) for f in db.read_all_frames()),
            "images": [(im.image_id, im.name, im.camera_id, im.frame_id) for im in images],
            "keypoints": [np.asarray(db.read_keypoints(im.image_id)) for im in images],
            "descriptors": [np.asarray(db.read_descriptors(im.image_id).data) for im in images],
        }


def test_three_processes_give_the_one_thread_database(tmp_path):
    pytest.importorskip("pycolmap")
    import cv2

    rng = np.random.default_rng(3)
    base = cv2.GaussianBlur(rng.integers(0, 255, (480, 1000), dtype=np.uint8), (0, 0), 2.0)
    names = []
    for k in range(24):  # a pan over a random texture: features in every frame
        names.append(f"{k:06d}.png")
        cv2.imwrite(str(tmp_path / names[-1]), base[:, 12 * k: 12 * k + 640])
    extract(tmp_path / "one.db", tmp_path, names, "SIMPLE_RADIAL", 1024, 0, num_threads=1)
    assert len(parts_for(len(names), 3)) == 3
    extract(tmp_path / "two.db", tmp_path, names, "SIMPLE_RADIAL", 1024, 0, num_threads=3)
    one, two = _database(tmp_path / "one.db"), _database(tmp_path / "two.db")
    assert [im[1] for im in two["images"]] == names and two["images"] == one["images"]
    assert two["cameras"] == one["cameras"] and len(two["cameras"]) == 1 and two["rigs"] == one["rigs"] == 1
    assert two["frames"] == one["frames"]
    assert all(len(k) > 100 for k in one["keypoints"])
    for a, b in zip(one["keypoints"], two["keypoints"]):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(one["descriptors"], two["descriptors"]):
        np.testing.assert_array_equal(a, b)
    assert not list(tmp_path.glob("*.part*.db"))
