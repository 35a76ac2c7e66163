"""The focal length from frames that turn (reconstruct.focal) and its use as the mapper's prior (SfmConfig.focal_from_rotation)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from reconstruct.config import SfmConfig
from reconstruct.focal import focal_from_homography, focal_from_rotations, rotation_residual

F_TRUE, C = 515.0, (320.0, 240.0)
K = np.array([[F_TRUE, 0.0, C[0]], [0.0, F_TRUE, C[1]], [0.0, 0.0, 1.0]])
RANGE = (192.0, 1920.0)


def rotation(axis, deg: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    S = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * S + (1.0 - np.cos(t)) * S @ S


def turn(axis, deg: float, scale: float = 1.0) -> np.ndarray:
    """The homography (pixels of image 1 -> image 2) of a camera turning about its centre, up to ``scale``."""
    return scale * K @ rotation(axis, deg) @ np.linalg.inv(K)


def plane_seen_from_two_places(deg: float, t, depth_m: float = 3.0) -> np.ndarray:
    """H = K (R + t n^T / d) K^-1 of a fronto-parallel plane at ``depth_m``, the camera moved by t (m) and turned."""
    return K @ (rotation((0, 1, 0), deg) + np.outer(t, [0.0, 0.0, 1.0]) / depth_m) @ np.linalg.inv(K)


@pytest.mark.parametrize("axis, deg", [((0, 1, 0), 10.0), ((1, 0, 0), 6.0), ((0.3, 1.0, 0.1), 20.0), ((0, 1, 0), -4.0)])
def test_a_turn_gives_back_its_focal_length(axis, deg):
    H = turn(axis, deg, scale=-2.5)  # a homography is defined up to scale, its sign included
    f, residual, sharpness = focal_from_homography(H, C, RANGE)
    assert f == pytest.approx(F_TRUE, rel=1e-6)
    assert residual < 1e-8 and sharpness > 0.01
    assert rotation_residual(H, 1.1 * F_TRUE, C) > 0.005  # a wrong focal leaves a misfit


def test_a_roll_and_a_tiny_turn_do_not_constrain_the_focal():
    for H in (turn((0, 0, 1), 10.0), turn((0, 1, 0), 0.5), np.eye(3)):
        _, residual, sharpness = focal_from_homography(H, C, RANGE)
        assert residual < 1e-8 and sharpness < 0.01


def test_a_turn_fitted_from_noisy_matches_gives_its_focal_within_a_percent():
    rng = np.random.default_rng(3)
    x1 = np.column_stack([rng.uniform(0, 640, 300), rng.uniform(0, 480, 300)])
    p = np.column_stack([x1, np.ones(300)]) @ turn((0, 1, 0), 8.0).T
    x2 = p[:, :2] / p[:, 2:] + rng.normal(0.0, 0.5, (300, 2))
    H, _ = cv2.findHomography(x1, x2, 0)
    f, _, _ = focal_from_homography(H, C, RANGE)
    assert f == pytest.approx(F_TRUE, rel=0.01)


def test_the_turning_pairs_outvote_rolls_walks_and_a_plane():
    turns = [turn((0, 1, 0), d) for d in (5, 8, 12, -6, -10)] + [turn((1, 0.2, 0), 7), turn((0.2, 1, 0), 15)]
    rolls = [turn((0, 0, 1), 9), turn((0, 1, 0), 0.5)]  # a roll, and a turn too small to say anything (sharpness 0.002)
    walks = [plane_seen_from_two_places(0.5, [0.0, 0.0, 0.3]), plane_seen_from_two_places(1.0, [0.1, 0.0, 0.4])]
    near_plane = [plane_seen_from_two_places(12.0, [0.6, 0.0, 0.3], depth_m=1.2)]  # sharpness 0.013 beside a residual of 0.43
    planes = [plane_seen_from_two_places(8.0, [0.3, 0.0, 0.0])]
    found = focal_from_rotations(turns + rolls + walks + near_plane + planes, C, RANGE)
    kept = [ok for *_, ok in found["per_pair"]]
    n = len(turns)
    assert kept[:n] == [True] * n
    assert kept[n : n + 2] == [False, False]  # the roll and the tiny turn
    assert kept[n + 2 : n + 4] == [False, False]  # walking forward: no turn to speak of
    assert kept[n + 4] is False  # its misfit is not the focal's: f 950 px
    assert found["kept"] == sum(kept) and found["pairs"] == 13
    assert found["focal_px"] == pytest.approx(F_TRUE, rel=1e-3)  # the last plane, if kept, is outvoted
    assert focal_from_rotations(rolls + walks, C, RANGE)["focal_px"] is None


def test_a_bad_focal_range_is_refused():
    with pytest.raises(ValueError, match="focal_range_px"):
        focal_from_homography(np.eye(3), C, (500.0, 400.0))


def _database(path: Path, homographies: list[np.ndarray]) -> list[str]:
    """A COLMAP database of one camera (COLMAP's 768 px guess), len + 1 images and each homography as the verified
    geometry of a consecutive pair (40 inlier matches each)."""
    import pycolmap

    names = [f"{k:06d}.png" for k in range(len(homographies) + 1)]
    with pycolmap.Database.open(str(path)) as db:
        camera = db.write_camera(pycolmap.Camera.create_from_model_name(1, "SIMPLE_RADIAL", 768.0, 640, 480))
        ids = [db.write_image(pycolmap.Image(name=n, camera_id=camera)) for n in names]
        for k, H in enumerate(homographies):
            geometry = pycolmap.TwoViewGeometry()
            geometry.config = pycolmap.TwoViewGeometryConfiguration.PLANAR_OR_PANORAMIC
            geometry.H = H
            geometry.inlier_matches = np.tile(np.arange(40, dtype=np.uint32)[:, None], (1, 2))
            db.write_two_view_geometry(ids[k], ids[k + 1], geometry)
    return names


def _prior(path: Path) -> tuple[float, bool]:
    import pycolmap

    with pycolmap.Database.open(str(path)) as db:
        camera = db.read_all_cameras()[0]
    return float(camera.params[0]), bool(camera.has_prior_focal_length)


def test_sfm_gives_the_turns_focal_to_the_mapper_only_where_the_view_graph_gave_none(tmp_path):
    from reconstruct.sfm import _focal_from_rotation

    conf = SfmConfig(focal_from_rotation=True)
    homographies = [turn((0, 1, 0), 6.0 + k) for k in range(conf.rotation_focal_min_pairs)]
    names = _database(tmp_path / "a.db", homographies)
    result = _focal_from_rotation(conf, tmp_path / "a.db", names, None)
    assert result["used"] and result["kept"] == conf.rotation_focal_min_pairs
    assert _prior(tmp_path / "a.db") == (pytest.approx(F_TRUE, rel=1e-6), True)

    # the view graph's calibration moved the focal: it is kept
    _database(tmp_path / "b.db", homographies)
    moved = {"succeeded": True, "initial_focal_px": 768.0, "calibrated_focal_px": 500.0}
    assert not _focal_from_rotation(conf, tmp_path / "b.db", names, moved)["used"]
    assert _prior(tmp_path / "b.db") == (768.0, False)
    # ... but a calibration that stayed at the guess (repeating textures) counts as none
    stuck = {**moved, "calibrated_focal_px": 772.0}
    assert _focal_from_rotation(conf, tmp_path / "b.db", names, stuck)["used"]

    # too few turning pairs: nothing is written
    _database(tmp_path / "c.db", homographies[:2])
    result = _focal_from_rotation(conf, tmp_path / "c.db", names[:3], None)
    assert not result["used"] and "need" in result["reason"]
    assert _prior(tmp_path / "c.db") == (768.0, False)
