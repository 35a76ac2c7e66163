"""NeRF-CBF-like filter: depth images against exact geometry, the barrier, seeded candidates, braking."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from teacher_drake.baselines.nerf_cbf import NerfCBFConfig, NerfCBFFilter, depth_barrier, sample_candidates, trial_rng
from teacher_drake.world.depth_render import DepthRenderer
from teacher_drake.world.drake_scene import DrakeScene
from teacher_drake.world.human import HumanBehavior
from teacher_drake.world.human_body import HumanBody
from teacher_drake.policy import SafetyFilter
from teacher_drake.world.render import fov_y_from_x, robot_camera_pose
from teacher_drake.world.scenarios import Trial
from teacher_drake.world.scene import CameraConfig, Floor, Obstacle, Scene

CAMERA = CameraConfig()
WALL = Scene(name="wall", boundary=((-6.0, -6.0), (6.0, -6.0), (6.0, 6.0), (-6.0, 6.0)),
             obstacles=(Obstacle("wall", "box", 3.0, center=(3.0, 0.0), size=(0.3, 30.0)),
                        Obstacle("pole", "cylinder", 2.0, center=(1.5, -1.0), radius=0.2)))


@pytest.fixture(scope="module")
def renderer():
    return DepthRenderer(WALL, CAMERA)


def _exact_depth_to_plane(renderer, X_WC, axis: int, value: float) -> np.ndarray:
    """Depth (along +z_C) at which each pixel's ray meets the plane p_W[axis] = value."""
    dir_W = renderer.pixel_rays_C() @ X_WC[:3, :3].T
    with np.errstate(divide="ignore"):
        return (value - X_WC[axis, 3]) / dir_W[..., axis]


def test_intrinsics_and_mount_are_the_robot_cameras(renderer):
    fov_y = fov_y_from_x(np.deg2rad(CAMERA.fov_x_deg), CAMERA.width, CAMERA.height)
    assert (renderer.info.width(), renderer.info.height()) == (CAMERA.width, CAMERA.height)
    assert renderer.info.fov_y() == pytest.approx(fov_y) and renderer.info.fov_x() == pytest.approx(np.deg2rad(CAMERA.fov_x_deg))
    x = np.array([0.3, -0.2, 0.4, 0.5])
    np.testing.assert_array_equal(renderer.camera_pose(x), robot_camera_pose(0.3, -0.2, 0.4, CAMERA.mount_forward_m, CAMERA.mount_height_m, 0.0))


def test_depth_sees_what_the_robot_camera_sees(tmp_path):
    """Above the horizon (no floor in either image) the pixels with a depth are the RGB camera's obstacle pixels."""
    scene = Scene(name="two", boundary=WALL.boundary, floor=Floor(color=(0.0, 1.0, 0.0)), obstacles=(
        Obstacle("box", "box", 1.0, center=(2.0, 0.4), yaw=0.3, size=(0.5, 0.7), color=(1.0, 0.0, 0.0)),
        Obstacle("pole", "cylinder", 2.0, center=(3.0, -1.2), radius=0.3, color=(1.0, 0.0, 0.0))))
    depth_renderer = DepthRenderer(scene, CAMERA)
    X_WC = depth_renderer.camera_pose(np.array([0.0, 0.0, 0.1, 0.0]))
    rgb = DrakeScene(scene, tmp_path).render(X_WC, CAMERA.width, CAMERA.height, fov_y_from_x(np.deg2rad(CAMERA.fov_x_deg), CAMERA.width, CAMERA.height))
    upper = slice(0, CAMERA.height // 2 - 1)
    obstacle = np.abs(rgb[upper].astype(float) - 255.0 * np.array(scene.lighting.background)).max(axis=-1) > 30
    hit = np.isfinite(depth_renderer.render(X_WC))[upper]
    assert obstacle.sum() > 200
    # a few anti-aliased edge pixels may differ; a one-pixel shift of either camera would flip ~50
    assert (obstacle != hit).sum() <= 6 < (obstacle != np.roll(hit, 1, axis=1)).sum()


def test_depth_matches_the_exact_wall_plane_at_an_angle(renderer):
    renderer.set_human(None)
    X_WC = renderer.camera_pose(np.array([0.0, 0.5, 0.35, 0.0]))
    depth = renderer.render(X_WC)
    exact = _exact_depth_to_plane(renderer, X_WC, 0, 2.85)  # the wall's face
    wall = np.isfinite(depth) & (depth > 0) & (np.abs(depth - exact) < 0.3)
    assert wall.sum() > 0.3 * depth.size  # most pixels see the face (the pole and the void below z = 0 are the rest)
    np.testing.assert_allclose(depth[wall], exact[wall], atol=2e-4)
    # below the horizon rays pass under the floor-less scene once beyond the wall's foot: nothing there
    assert np.all(~np.isfinite(depth[-1]) | (depth[-1] < exact[-1]))


def test_barrier_is_the_nearest_visible_surface(renderer):
    renderer.set_human(None)
    x = np.array([0.5, -1.0, 0.0, 0.0])  # facing the pole's centre 1.0 m ahead, the wall behind it
    X_WC = renderer.camera_pose(x)
    h = depth_barrier(renderer.render(X_WC), renderer.pixel_rays_C(), X_WC, x[:2], 0.35, 29.0)
    assert h == pytest.approx(1.0 - 0.2 - 0.35, abs=5e-3)
    renderer.set_human(np.array([1.0, -0.8]), 0.25, 1.75)  # a human in front of the pole: nearer
    h_human = depth_barrier(renderer.render(X_WC), renderer.pixel_rays_C(), X_WC, x[:2], 0.35, 29.0)
    assert h_human == pytest.approx(np.hypot(0.5, 0.2) - 0.25 - 0.35, abs=5e-3)
    renderer.set_human(None)
    empty = renderer.render(renderer.camera_pose(np.array([0.0, 0.0, np.pi, 0.0])))
    assert depth_barrier(empty, renderer.pixel_rays_C(), X_WC, x[:2], 0.35, 29.0) == 29.0  # nothing in view: the cap


def test_candidates_are_seeded_sorted_and_distributed_as_documented():
    cfg = NerfCBFConfig()
    u_nom = np.array([0.3, -0.2])
    a = sample_candidates(u_nom, np.random.default_rng(5), cfg)
    b = sample_candidates(u_nom, np.random.default_rng(5), cfg)
    assert a.shape == (cfg.candidates, 2) and np.array_equal(a, b) and np.array_equal(a[0], u_nom)
    dist = np.linalg.norm(a - u_nom, axis=1)
    assert np.all(np.diff(dist) >= 0.0) and np.all((a >= cfg.limits.u_min) & (a <= cfg.limits.u_max))
    many = sample_candidates(np.array([-0.5, 0.0]), np.random.default_rng(6), replace(cfg, candidates=20001, sigma_a=0.3, sigma_omega=0.2))
    np.testing.assert_allclose(many[1:].std(axis=0), [0.3, 0.2], rtol=0.03)
    np.testing.assert_allclose(many[1:].mean(axis=0), [-0.5, 0.0], atol=0.01)


def _trial(scene: str, index: int) -> Trial:
    human = HumanBehavior(kind="crossing", waypoints=((-5.0, 3.5),), start_delay_s=0.0, speed_mps=1.0, body=HumanBody(height_m=1.6))
    return Trial(scene=scene, seed=0, index=index, start=(-2.0, 0.0, 0.0), goal=(5.0, 0.0), human=human)


def test_every_candidate_unsafe_brakes(yard, obs_at):
    filt = NerfCBFFilter(yard, CAMERA)
    assert isinstance(filt, SafetyFilter)
    filt.reset(_trial("yard", 0))
    x = np.array([1.25, 0.0, 0.0, 1.0])  # 0.45 m from the block's face at full speed
    obs = obs_at(x)
    u_nom = np.array([0.5, 0.2])
    cands = sample_candidates(u_nom, trial_rng(filt.config.seed, _trial("yard", 0)), filt.config)
    step = filt.step(obs, u_nom)
    filt.renderer.set_human(obs.privileged.human_track[-1], 0.25, 1.6)
    h_now = filt.barrier(x)
    assert all(filt.barrier(filt.predict(x, u)) < (1.0 - filt.config.gamma) * h_now for u in cands)
    assert np.array_equal(step.u_safe, [filt.config.limits.a_min, 0.0])
    assert not step.feasible and step.intervened and step.reason == "no candidate passes" and step.tried == filt.config.candidates


def test_safe_nominal_passes_unchanged_with_two_renders(yard, obs_at):
    filt = NerfCBFFilter(yard, CAMERA)
    filt.reset(_trial("yard", 1))
    step = filt.step(obs_at([-3.0, 0.0, 0.0, 0.5]), np.array([0.2, 0.1]))
    assert step.feasible and not step.intervened and step.tried == 1 and np.array_equal(step.u_safe, [0.2, 0.1])
    assert step.h_now == pytest.approx(1.7 - (-3.0) - 0.35, abs=5e-3)  # the block's face, 4.7 m ahead


def test_same_trial_same_commands(yard, obs_at):
    """Near the block u_nom fails and a perturbation is chosen: identical for two filters on the same trial."""
    steps = []
    for _ in range(2):
        filt = NerfCBFFilter(yard, CAMERA)
        filt.reset(_trial("yard", 2))
        steps.append([filt.step(obs_at([1.2, 0.1, 0.2, 0.3]), np.array([0.5, 0.5])) for _ in range(3)])
    assert all(s.feasible and s.intervened and s.tried > 1 for s in steps[0])
    np.testing.assert_array_equal([s.u_safe for s in steps[0]], [s.u_safe for s in steps[1]])
    assert len({tuple(s.u_safe) for s in steps[0]}) > 1  # each step draws new perturbations


def test_non_finite_input_brakes(yard, obs_at):
    filt = NerfCBFFilter(yard, CAMERA)
    u, info = filt.filter(obs_at([0.0, 0.0, 0.0, 0.5], p_WH=np.array([np.nan, 0.0])), np.array([0.1, 0.0]))
    assert np.array_equal(u, [-2.0, 0.0]) and info["reason"] == "non-finite input: human_track"
    with pytest.raises(ValueError, match="shape"):
        filt.filter(obs_at([0.0, 0.0, 0.0, 0.5]), np.zeros(1))
