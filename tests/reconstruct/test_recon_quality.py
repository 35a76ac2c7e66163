"""Quality gates and per-frame marker scale on models whose answer is known by construction.

A good model (cameras on a walk round a floor with a rendered ArUco marker)
passes every gate; the same model with its poses shuffled among the frames (so
each image is paired with another frame's pose), or with its floor tilted,
fails the gate that names the cause.
"""

from dataclasses import asdict

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from reconstruct.align import camera_up, fit_floor, marker_evidence, marker_pnp_scales
from reconstruct.config import QualityConfig
from reconstruct.errors import LowQualityError
from reconstruct.model import SparseModel
from reconstruct.quality import checks, enforce, section

pycolmap = pytest.importorskip("pycolmap")
F, W, H = 500.0, 640, 480
SIZE_M, UNITS_PER_METRE = 0.3, 0.4


def phone(p, heading, tilt_deg):
    """cam_from_world (3, 4) of an upright camera at p (W) looking along heading (rad), pitched down tilt_deg."""
    t = np.radians(tilt_deg)
    f = np.array([np.cos(heading), np.sin(heading), 0.0])
    z = np.cos(t) * f - np.sin(t) * np.array([0, 0, 1.0])
    x = np.array([np.sin(heading), -np.cos(heading), 0.0])
    R_WC = np.column_stack([x, np.cross(z, x), z])
    return np.hstack([R_WC.T, (-R_WC.T @ np.asarray(p, float))[:, None]])


def in_model(cams_W, points_W, R):
    """cam_from_world and points moved into a model frame M: p_M = UNITS_PER_METRE * R @ p_W."""
    out = []
    for P in cams_W:
        R_cw = P[:, :3] @ R.T
        c_M = UNITS_PER_METRE * R @ (-P[:, :3].T @ P[:, 3])
        out.append(np.hstack([R_cw, (-R_cw @ c_M)[:, None]]))
    return np.array(out), UNITS_PER_METRE * points_W @ R.T


def sparse_model(cams, points):
    n = len(cams)
    camera = pycolmap.Camera.create_from_model_name(1, "SIMPLE_PINHOLE", F, W, H)
    return SparseModel(tuple(f"{i:06d}.png" for i in range(n)), np.arange(n), cams, points, np.zeros((len(points), 3), np.uint8),
                       np.arange(len(points)), np.full(len(points), 3), np.zeros(len(points)), tuple((np.zeros((0, 2)), np.zeros(0, int)) for _ in range(n)), camera)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """Frames of a marker lying on the floor, seen from 8 phone poses; the good model in a rotated, scaled frame M."""
    folder = tmp_path_factory.mktemp("marker_frames")
    rng = np.random.default_rng(0)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    texture = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(dictionary, 5, 240), 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255)
    c, h = np.array([1.5, 0.2, 0.0]), SIZE_M * 320 / 240 / 2
    quad = np.array([c + [h, h, 0], c + [h, -h, 0], c + [-h, -h, 0], c + [-h, h, 0]])  # lying face up, top edge to +x
    cams_W = []
    for k, a in enumerate(np.linspace(-0.6, 0.6, 8)):
        p = np.array([0.0, 2.0 * np.sin(a), 1.4 + 0.02 * np.sin(3 * k)])
        cam = phone(p, np.arctan2(*(c - p)[1::-1]) + 0.05 * np.cos(k), 35.0)
        p_C = quad @ cam[:, :3].T + cam[:, 3]
        px = F * p_C[:, :2] / p_C[:, 2:] + [W / 2, H / 2] - 0.5
        n = texture.shape[0] - 0.5
        Hm = cv2.getPerspectiveTransform(np.float32([[-0.5, -0.5], [n, -0.5], [n, n], [-0.5, n]]), px.astype(np.float32))
        img = np.full((H, W, 3), 90, np.uint8)
        warped = cv2.warpPerspective(cv2.cvtColor(texture, cv2.COLOR_GRAY2BGR), Hm, (W, H), flags=cv2.INTER_AREA)
        mask = cv2.warpPerspective(np.full(texture.shape, 255, np.uint8), Hm, (W, H)) > 128
        img[mask] = warped[mask]
        cv2.imwrite(str(folder / f"{k:06d}.png"), img)
        cams_W.append(cam)
    floor = np.column_stack([rng.uniform(-1, 4, 3000), rng.uniform(-3, 3, 3000), rng.normal(0, 0.003, 3000)])
    wall = np.column_stack([np.full(2000, 4.0), rng.uniform(-3, 3, 2000), rng.uniform(0, 2.5, 2000)])
    R = Rotation.random(random_state=7).as_matrix()
    cams, points = in_model(cams_W, np.vstack([floor, wall]), R)
    return folder, sparse_model(cams, points), R


def measurements(model, folder):
    """sfm.json- and align.json-like dicts of a model, as the pipeline would write them (metres from the marker)."""
    normal, offset, inliers = fit_floor(model.points, model.centers, camera_up(model.cam_from_world), 0.005, 1000, seed=0)
    marker = marker_evidence(model, folder, "DICT_4X4_50", SIZE_M)
    s = marker.estimate.metres_per_unit if marker.estimate else 1.0 / UNITS_PER_METRE
    heights = (model.centers @ normal + offset) * s
    sfm_info = {"frames_total": len(model.names), "frames_registered": len(model.names), "initial_focal_px": 1.2 * W,
                "camera": {"width": W, "height": H, "params": [F, W / 2, H / 2]}}
    align_info = {"camera_height_m": {"median": float(np.median(heights)), "min": float(heights.min()), "max": float(heights.max())},
                  "floor": {"inliers": int(inliers.sum()), "points": len(model.points)},
                  "scale": asdict(marker.estimate) if marker.estimate else {"source": "camera_height"}, "marker": marker.summary()}
    return sfm_info, align_info, marker


def test_per_frame_pnp_scale_matches_the_truth_in_every_frame(scene):
    folder, model, _ = scene
    _, _, marker = measurements(model, folder)
    assert marker.frames_seen == 8 and len(marker.pnp_metres_per_unit) == 8
    np.testing.assert_allclose(marker.pnp_metres_per_unit, 1 / UNITS_PER_METRE, rtol=0.01)
    assert marker.pnp_spread < 0.005
    assert marker.estimate.metres_per_unit == pytest.approx(1 / UNITS_PER_METRE, rel=0.005)
    assert "PnP" in marker.estimate.detail


def test_good_model_passes_every_gate(scene):
    folder, model, _ = scene
    sfm_info, align_info, _ = measurements(model, folder)
    result = checks(QualityConfig(), sfm_info, align_info, marker_requested=True)
    assert {c.name for c in result} >= {"min_camera_height_m", "camera_height_spread", "focal_change", "floor_inliers", "marker_frames", "marker_inconsistency"}
    assert all(c.passed for c in result), [c for c in result if not c.passed]
    enforce(result, accept_low_quality=False)  # no error
    assert section(result, False)["passed"] is True


def test_shuffled_frames_fail_the_marker_gate(scene):
    """Poses shuffled among frames: each image is read with another frame's pose, so the marker is no longer consistent."""
    folder, model, _ = scene
    order = np.roll(np.arange(len(model.names)), 3)  # no frame keeps its own pose
    shuffled = SparseModel(**{**model.__dict__, "cam_from_world": model.cam_from_world[order]})
    sfm_info, align_info, marker = measurements(shuffled, folder)
    result = checks(QualityConfig(), sfm_info, align_info, marker_requested=True)
    failed = {c.name for c in result if not c.passed}
    assert "marker_inconsistency" in failed, result
    with pytest.raises(LowQualityError, match="(?s)marker_inconsistency.*Remedy.*--accept-low-quality"):
        enforce(result, accept_low_quality=False)
    enforce(result, accept_low_quality=True)  # accepted: no error, but the section says it failed
    quality = section(result, True)
    assert quality["passed"] is False and quality["accepted_low_quality"] is True
    bad = [c for c in quality["checks"] if c["name"] == "marker_inconsistency"][0]
    assert bad["value"] > bad["threshold"] and "remedy" in bad and not bad["passed"]


def test_pnp_scales_of_shuffled_poses_spread():
    """Per-frame PnP against the wrong poses gives scales that disagree (or no consistent fit at all)."""
    rng = np.random.default_rng(1)
    # Exact corner pixels of a 0.3 m square seen from 6 cameras; the poses then shuffled.
    h = SIZE_M / 2
    square = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]]) @ np.diag([1, -1, -1]) + [1.5, 0, 0]  # marker frame -> W, facing up
    cams = [phone([0.0, y, 1.4], np.arctan2(-y, 1.5), 40.0) for y in np.linspace(-1.5, 1.5, 6)]
    views = []
    for i, cam in enumerate(cams):
        p_C = square @ cam[:, :3].T + cam[:, 3]
        views.append((i, F * p_C[:, :2] / p_C[:, 2:] + [W / 2, H / 2] - 0.5))
    model = sparse_model(np.array(cams), np.zeros((0, 3)))
    good = marker_pnp_scales(model, views, SIZE_M)
    np.testing.assert_allclose(good, 1.0, rtol=1e-3)  # model units are metres here
    order = np.array([3, 5, 0, 4, 1, 2])
    bad = marker_pnp_scales(SparseModel(**{**model.__dict__, "cam_from_world": model.cam_from_world[order]}), views, SIZE_M)
    assert len(bad) == 0 or np.ptp(bad) / np.median(bad) > 0.1


def test_tilted_floor_fails_the_height_gates():
    """A floor plane 40 deg off: cameras along a walk lie above and below it."""
    sfm_info = {"frames_total": 50, "frames_registered": 50, "initial_focal_px": 768.0, "camera": {"width": W, "height": H, "params": [515.0, 320, 240]}}
    heights = 1.4 + 2.5 * np.sin(np.radians(40)) * np.linspace(-1, 1, 50)
    align_info = {"camera_height_m": {"median": float(np.median(heights)), "min": float(heights.min()), "max": float(heights.max())},
                  "floor": {"inliers": 900, "points": 9000}, "scale": {"source": "camera_height"}}
    result = {c.name: c for c in checks(QualityConfig(), sfm_info, align_info, marker_requested=False)}
    assert not result["min_camera_height_m"].passed and not result["camera_height_spread"].passed
    assert result["focal_change"].passed and result["floor_inliers"].passed and "marker_frames" not in result
    with pytest.raises(LowQualityError, match="(?s)below it when negative.*Remedy"):
        enforce(list(result.values()), accept_low_quality=False)


def test_focal_floor_and_registration_gates_trip_at_their_thresholds():
    base_sfm = {"frames_total": 100, "frames_registered": 100, "initial_focal_px": 768.0, "camera": {"width": W, "height": H, "params": [515.0, 320, 240]}}
    base_align = {"camera_height_m": {"median": 1.4, "min": 1.3, "max": 1.5}, "floor": {"inliers": 900, "points": 9000}, "scale": {"source": "aruco"},
                  "marker": {"frames_seen": 1, "distortion": None, "pnp_spread": None}}
    conf = QualityConfig()

    def failed(sfm_info=base_sfm, align_info=base_align):
        return {c.name for c in checks(conf, sfm_info, align_info, marker_requested=True) if not c.passed}

    assert failed() == {"marker_frames"}  # a marker size was given but the marker was seen once
    assert "focal_change" in failed({**base_sfm, "camera": {**base_sfm["camera"], "params": [1300.0, 320, 240]}})
    assert "registered_fraction" in failed({**base_sfm, "frames_registered": 94}) and "registered_fraction" not in failed({**base_sfm, "frames_registered": 95})
    assert {"floor_inliers", "floor_inlier_fraction"} <= failed(align_info={**base_align, "floor": {"inliers": 150, "points": 9000}})


def test_camera_up_is_exact_for_steeply_tilted_phones_and_falls_back_on_a_straight_walk():
    R = Rotation.random(random_state=2).as_matrix()
    up_M = R @ [0, 0, 1.0]
    turning = np.array([phone([np.cos(a), np.sin(a), 1.4], a + 2.5, 35.0) for a in np.linspace(0, 5, 20)])
    cams, _ = in_model(turning, np.zeros((0, 3)), R)
    assert np.degrees(np.arccos(min(1.0, camera_up(cams) @ up_M))) < 1e-4
    straight = np.array([phone([x, 0.0, 1.4], 0.0, 35.0) for x in np.linspace(0, 3, 10)])
    cams, _ = in_model(straight, np.zeros((0, 3)), R)
    assert np.degrees(np.arccos(camera_up(cams) @ up_M)) == pytest.approx(35.0, abs=1e-6)  # the cameras' -y: leans by the tilt


def test_marker_inconsistency_is_the_pnp_spread_or_its_disagreement_with_triangulation():
    from reconstruct.quality import marker_inconsistency

    pnp = {"frames_seen": 10, "distortion": 0.052, "pnp_spread": 0.0015, "pnp_metres_per_unit_median": 0.40, "pnp_frames": 10}
    # A right model on a short baseline: the triangulated square is 5.2 % off, the per-frame scales agree.
    assert marker_inconsistency(pnp, {"detail": "per-frame PnP of ...", "metres_per_unit": 0.40}) == pytest.approx(0.0015)
    assert marker_inconsistency({**pnp, "pnp_spread": 0.24}, {"detail": "per-frame PnP", "metres_per_unit": 0.40}) == pytest.approx(0.24)
    assert marker_inconsistency(pnp, {"detail": "triangulated DICT_4X4_50 ...", "metres_per_unit": 0.40 / 1.08}) == pytest.approx(0.08)
    no_pnp = {"frames_seen": 3, "distortion": None, "pnp_spread": None, "pnp_metres_per_unit_median": None, "pnp_frames": 2}
    assert marker_inconsistency(no_pnp, {}) == float("inf")
    assert marker_inconsistency({**no_pnp, "distortion": 0.02}, {}) == pytest.approx(0.02)
