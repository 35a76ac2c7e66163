"""Dense depth (plane sweep + multi-view consistency) against the synthetic room's rendered depth (Drake's VTK depth camera).

The reference frame and its four neighbours are rendered from true poses of the original test
room's walking loop at 320 x 240, so the test isolates the dense stage from SfM; the truth is the
same scene's depth image from the same pose.
"""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from reconstruct.config import DenseConfig
from reconstruct.dense import consistency_filter, pinhole_of, plane_sweep, scaled_K

W, H, FOV_Y_DEG = 320, 240, 50.0


def cam_from_world(X_WC):
    R = X_WC[:3, :3].T
    return np.hstack([R, (-R @ X_WC[:3, 3])[:, None]])


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    pytest.importorskip("pydrake")
    from reconstruct.synthetic import RoomSpec, SyntheticVideo, build_spec_room, render_depth, walking_loop
    from teacher_drake.world.render import SceneRenderer

    folder = tmp_path_factory.mktemp("dense") / "room"
    scene, objects = build_spec_room(folder, RoomSpec(seed=0))
    poses = walking_loop(48, seed=0)[[8, 9, 10, 11, 12]]
    renderer = SceneRenderer(scene, folder)
    grey = [renderer.render(X, W, H, np.radians(FOV_Y_DEG)).astype(np.float32).mean(axis=2) / 255.0 for X in poses]
    video = SyntheticVideo(video=folder / "none.mp4", scene_dir=folder, scene=scene, X_WC=poses, marker_size_m=0.4, objects=objects, fov_y_deg=FOV_Y_DEG)
    truth = render_depth(video, poses[2], W, H)
    f = 0.5 * H / np.tan(0.5 * np.radians(FOV_Y_DEG))
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
    return grey, poses, truth, K


def sweep(views, conf=DenseConfig()):
    grey, poses, _, K = views
    P = [cam_from_world(X) for X in poses]
    R_r, t_r = P[2][:, :3], P[2][:, 3]
    neighbours = []
    for j in (0, 1, 3, 4):
        R = P[j][:, :3] @ R_r.T
        neighbours.append((grey[j], np.column_stack([R, P[j][:, 3] - R @ t_r])))
    return plane_sweep(grey[2], K, neighbours, (0.5, 9.0), conf)


def test_plane_sweep_depth_matches_the_rendered_depth(views):
    _, _, truth, _ = views
    depth, score = sweep(views)
    valid = depth > 0
    seen = np.isfinite(truth) & (truth < 40)
    rel = np.abs(depth[valid & seen] - truth[valid & seen]) / truth[valid & seen]
    # Measured: median 0.5 %, 97 % within 5 %, 75 % of the pixels with a depth.
    assert np.median(rel) < 0.015
    assert np.mean(rel < 0.05) > 0.9
    assert (valid & seen).sum() / seen.sum() > 0.6
    assert (score[valid] >= DenseConfig().min_score).all()


def test_consistency_filter_drops_depths_no_neighbour_confirms(views):
    """The reference frame's true depth and two neighbours' depth maps made from it: a patch of the reference moved
    20 % nearer is dropped, the rest is kept."""
    _, poses, truth, K = views
    P = np.stack([cam_from_world(poses[k]) for k in (2, 1, 3)])
    ref = np.where(np.isfinite(truth) & (truth < 40), truth, 0.0).astype(np.float32)
    depth = np.stack([ref, _depth_from(ref, K, P[0], P[1]), _depth_from(ref, K, P[0], P[2])])
    depth[0, 100:140, 140:180] *= 0.8
    kept = consistency_filter(depth, K, P, [np.array([1, 2]), np.array([0, 2]), np.array([0, 1])], DenseConfig())
    assert (kept[0, 105:135, 145:175] == 0).all()
    outside = np.ones((H, W), bool)
    outside[95:145, 135:185] = False
    assert (kept[0][(ref > 0) & outside] > 0).mean() > 0.8


def _depth_from(depth, K, P_from, P_to):
    """The depth map seen from P_to of the points of ``depth`` (seen from P_from), by forward splatting (nearest wins)."""
    h, w = depth.shape
    v, u = np.indices((h, w))
    ok = depth > 0
    z = depth[ok]
    p_C = np.column_stack([(u[ok] - K[0, 2]) / K[0, 0] * z, (v[ok] - K[1, 2]) / K[1, 1] * z, z])
    p_W = (p_C - P_from[:, 3]) @ P_from[:, :3]
    q = p_W @ P_to[:, :3].T + P_to[:, 3]
    uu = np.round(K[0, 0] * q[:, 0] / q[:, 2] + K[0, 2]).astype(int)
    vv = np.round(K[1, 1] * q[:, 1] / q[:, 2] + K[1, 2]).astype(int)
    inside = (q[:, 2] > 0) & (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
    out = np.full((h, w), np.inf, np.float32)
    np.minimum.at(out, (vv[inside], uu[inside]), q[inside, 2].astype(np.float32))
    return np.where(np.isfinite(out), out, 0.0)


def test_pinhole_of_moves_colmaps_pixel_centres_to_opencvs():
    from types import SimpleNamespace

    camera = SimpleNamespace(params=[500.0, 320.0, 240.0, 0.01], model=SimpleNamespace(name="SIMPLE_RADIAL"))
    K, dist = pinhole_of(camera)
    assert K[0, 2] == 319.5 and K[1, 2] == 239.5 and dist[0] == 0.01
    half = scaled_K(K, 0.5)
    # The centre of the image stays the centre: OpenCV pixel 319.5 of 640 is pixel 159.5 of 320.
    assert half[0, 2] == pytest.approx(159.5) and half[0, 0] == 250.0


def test_dense_stage_is_reused_only_when_this_stage_version_and_config_made_it(tmp_path):
    import json
    from dataclasses import asdict

    from reconstruct.dense import DENSE_JSON, DEPTH_NPZ, STAGE_VERSION, main

    config = {k: v for k, v in json.loads(json.dumps(asdict(DenseConfig()))).items() if k != "processes"}  # processes do not change the depth
    made_by = {"stage_version": STAGE_VERSION, "config": config, "align": None}  # no align.json: made by none
    (tmp_path / DENSE_JSON).write_text(json.dumps({"made_by": made_by}))
    (tmp_path / DEPTH_NPZ).write_bytes(b"")
    # Complete output: returned without reading the (here missing) inputs.
    assert main(DenseConfig(), tmp_path / "f.json", tmp_path / "no_sfm", tmp_path / "no_align.json", tmp_path) == tmp_path / DENSE_JSON
    for stale, conf in (({**made_by, "stage_version": STAGE_VERSION - 1}, DenseConfig()), (made_by, DenseConfig(num_planes=32))):
        (tmp_path / DENSE_JSON).write_text(json.dumps({"made_by": stale}))
        with pytest.raises(FileNotFoundError):
            main(conf, tmp_path / "f.json", tmp_path / "no_sfm", tmp_path / "no_align.json", tmp_path)
    # Depth maps of an earlier aligned model (the align stage's made_by changed since) are recomputed.
    (tmp_path / DENSE_JSON).write_text(json.dumps({"made_by": made_by}))
    (tmp_path / "align.json").write_text(json.dumps({"made_by": {"stage_version": 1}}))
    with pytest.raises(FileNotFoundError):
        main(DenseConfig(), tmp_path / "f.json", tmp_path / "no_sfm", tmp_path / "align.json", tmp_path)


def test_near_sweep_gives_the_surfaces_nearer_than_the_main_range_their_depth(views):
    """The main sweep starts at the 40th percentile of the true depths (as a frame whose sparse points all lie far
    would): the nearer pixels get no depth or a wrong one from it. With the near sweep merged in they get the right
    depth, and the farther pixels keep theirs. (The four neighbours, 0.28-0.58 m away, are also the nearest ones.)"""
    from dataclasses import replace

    from reconstruct.dense import merge_sweeps

    grey, poses, truth, K = views
    seen = np.isfinite(truth) & (truth < 40)
    lo = float(np.percentile(truth[seen], 40))
    P = [cam_from_world(X) for X in poses]
    R_r, t_r = P[2][:, :3], P[2][:, 3]
    pairs = [(grey[j], np.column_stack([P[j][:, :3] @ R_r.T, P[j][:, 3] - P[j][:, :3] @ R_r.T @ t_r])) for j in (0, 1, 3, 4)]
    conf = DenseConfig()
    main_sweep = plane_sweep(grey[2], K, pairs, (lo, 9.0), conf)
    near_sweep = plane_sweep(grey[2], K, pairs, (conf.min_depth_m, lo), replace(conf, num_planes=conf.near_planes))
    merged = merge_sweeps(main_sweep, near_sweep, conf.min_peak_margin)[0]

    def right(depth, where):
        return np.mean((depth[where] > 0) & (np.abs(depth[where] - truth[where]) < 0.05 * truth[where]))

    near, far = seen & (truth < 0.9 * lo), seen & (truth > 1.1 * lo)
    # Measured: near pixels right 0 % from the main sweep alone, 59 % merged; far pixels 77 % -> 77 %.
    assert right(main_sweep[0], near) < 0.05
    assert right(merged, near) > 0.5
    assert right(merged, far) > right(main_sweep[0], far) - 0.02


def test_merge_sweeps_takes_the_clearly_better_sweep_and_drops_a_tie():
    from reconstruct.dense import merge_sweeps

    main = (np.array([2.0, 2.0, 2.0, 0.0, 2.0], np.float32), np.array([0.9, 0.7, 0.8, 0.5, 0.9], np.float32))
    near = (np.array([0.5, 0.5, 0.5, 0.5, 0.0], np.float32), np.array([0.7, 0.9, 0.82, 0.8, 0.95], np.float32))
    # main clearly better, near clearly better, a tie within the margin, only near kept, near without a depth.
    depth, score = merge_sweeps(main, near, 0.05)
    assert depth.tolist() == [2.0, 0.5, 0.0, 0.5, 2.0]
    # Each kept depth carries the score of the sweep that gave it.
    assert score[[0, 1, 3, 4]].tolist() == pytest.approx([0.9, 0.9, 0.8, 0.9])


def test_near_neighbours_are_the_nearest_candidates_and_main_ones_prefer_wide_baselines():
    from reconstruct.dense import choose_neighbours

    # Cameras on a line along x, all looking along +y (C: x right, y down, z forward = W +y).
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    xs = np.array([0.0, 0.05, 0.12, 0.3, 0.6, 1.0])
    P = np.stack([np.column_stack([R, -R @ np.array([x, 0, 1.4])]) for x in xs])
    covisible = np.full((6, 6), 100.0)
    conf = DenseConfig(num_neighbours=2, near_neighbours=2)
    # 0.05 m is below min_baseline_m (0.08): never a neighbour.
    assert choose_neighbours(P, covisible, conf, near=True)[0].tolist() == [2, 3]
    assert choose_neighbours(P, covisible, conf)[0].tolist() == [4, 5]


def test_depth_frame_indices_spread_at_most_max_frames_over_the_video():
    from reconstruct.dense import depth_frame_indices

    assert depth_frame_indices(96, 120).tolist() == list(range(96))
    assert depth_frame_indices(239, 0).tolist() == list(range(239))
    chosen = depth_frame_indices(239, 120)
    assert len(chosen) == 120 and chosen[0] == 0 and chosen[-1] == 238
    assert set(np.diff(chosen)) <= {1, 2, 3} and np.all(np.diff(chosen) > 0)


def test_dense_with_max_frames_is_the_dense_of_those_frames_alone(views, tmp_path):
    """Depth maps for 3 of 5 frames (DenseConfig.max_frames) are those of a model holding only the 3: the frames'
    images, poses and sparse points stay together; and frames swept on two processes (DenseConfig.processes) get the
    depth one process gives them, to float rounding."""
    import cv2
    import pycolmap

    from reconstruct.dense import compute

    grey, poses, truth, K = views
    names = [f"{k:06d}.png" for k in range(len(grey))]
    for name, img in zip(names, grey):
        cv2.imwrite(str(tmp_path / name), np.round(255 * img).astype(np.uint8))
    rows, cols = np.mgrid[10:H:20, 10:W:20]
    z = truth[rows, cols]
    ok = np.isfinite(z) & (z > 0)
    p_C = np.column_stack([(cols[ok] - K[0, 2]) / K[0, 0] * z[ok], (rows[ok] - K[1, 2]) / K[1, 1] * z[ok], z[ok]])
    points = p_C @ poses[2][:3, :3].T + poses[2][:3, 3]
    camera = pycolmap.Camera(model="SIMPLE_PINHOLE", width=W, height=H, params=[K[0, 0], W / 2, H / 2])

    def model(keep):
        return SimpleNamespace(names=tuple(names[k] for k in keep), cam_from_world=np.array([cam_from_world(poses[k]) for k in keep]), points=points,
                               observations=tuple((np.zeros((len(points), 2)), np.arange(len(points))) for _ in keep), camera=camera, frame_cameras=())

    conf = DenseConfig(max_size_px=W, min_baseline_m=0.01, near_planes=0, num_planes=32)
    some, summary = compute(replace(conf, max_frames=3, processes=2), model(range(5)), tmp_path)
    alone, _ = compute(replace(conf, max_frames=0, processes=1), model([0, 2, 4]), tmp_path)
    assert some.names == (names[0], names[2], names[4]) and summary["frames"] == 3 and summary["registered_frames"] == 5
    assert (some.depth > 0).mean() > 0.1
    # Also: two processes sweep what one does (to float rounding: OpenCV on one thread there, on all here).
    np.testing.assert_allclose(some.depth, alone.depth, rtol=1e-5, atol=0)
    np.testing.assert_allclose(some.score.astype(np.float32), alone.score.astype(np.float32), rtol=1e-2, atol=1e-3)
    np.testing.assert_array_equal(some.cam_from_world, alone.cam_from_world)
