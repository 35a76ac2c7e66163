"""The one visibility rule (points on the rendered body reaching a pixel's centre, not hidden by an obstacle's
prism) and the human's image box, against the renderer's own label image."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_drake.world.drake_scene import DrakeScene
from teacher_drake.world.human_body import HumanBody, body_parts, body_shape
from teacher_drake.world.render import fov_y_from_x, robot_camera_pose
from teacher_drake.world.scene import CameraConfig, Obstacle, Scene
from teacher_drake.world.visibility import Occluders, covers_pixel_centre, human_view, project

CAM = CameraConfig()
FOV_X = np.deg2rad(CAM.fov_x_deg)
FOV_Y = fov_y_from_x(FOV_X, CAM.width, CAM.height)
F_PX = 0.5 * CAM.width / np.tan(0.5 * FOV_X)
"""Focal length, px (28.0 at 80 px and 110 deg)."""
X_WC = robot_camera_pose(0.0, 0.0, 0.0, CAM.mount_forward_m, CAM.mount_height_m)
"""The robot at the origin heading +x_W: the camera at (0.1, 0, 0.4) m looking along +x_W."""
BODY = HumanBody()
OPEN = Scene(name="open", boundary=((-9.0, -9.0), (9.0, -9.0), (9.0, 9.0), (-9.0, 9.0)), obstacles=())


def _facing_camera(p_WH) -> float:
    to_camera = X_WC[:2, 3] - np.asarray(p_WH, float)
    return float(np.arctan2(to_camera[1], to_camera[0]))


def _view(p_WH, scene: Scene = OPEN, X=X_WC, heading: float | None = None):
    """The rule's view of BODY at ``p_WH`` facing ``heading`` (default: facing the camera, its widest)."""
    heading = _facing_camera(p_WH) if heading is None else heading
    return human_view(X, CAM.width, CAM.height, FOV_X, CAM.near_m, CAM.far_m, np.asarray(p_WH, float), heading, body_shape(BODY), Occluders.from_scene(scene))


def _at_bearing(bearing_deg: float, distance_m: float) -> np.ndarray:
    """A human position at ``bearing_deg`` (CCW from the heading) and ``distance_m`` from the camera, m."""
    b = np.deg2rad(bearing_deg)
    return X_WC[:2, 3] + distance_m * np.array([np.cos(b), np.sin(b)])


def _mesh_vertices_W(p_WH, heading: float) -> np.ndarray:
    """(V, 3) every vertex of the rendered body's meshes in W, m."""
    c, s = np.cos(heading), np.sin(heading)
    v = np.concatenate([part.mesh.vertices for part in body_parts(BODY)])
    return np.column_stack([v[:, 0] * c - v[:, 1] * s + p_WH[0], v[:, 0] * s + v[:, 1] * c + p_WH[1], v[:, 2]])


@pytest.fixture(scope="module")
def drake_open(tmp_path_factory):
    return DrakeScene(OPEN, tmp_path_factory.mktemp("open"), robot_radius=None, human=BODY)


@pytest.mark.parametrize("heading_deg", [180.0, 90.0, 135.0, 20.0])
def test_box_is_the_projection_of_the_rendered_mesh(heading_deg):
    # in full view and unoccluded, the box is the hull of the mesh's projected vertices: its columns exactly (a
    # vertical prism's left and right edges in the image are its footprint's extreme-bearing vertices), its rows to
    # a fifth of a pixel (the head's top is sampled on one meridian)
    for p_WH in ([2.4, 0.0], [3.0, 1.2], [2.8, -0.9], [5.0, 2.0]):
        heading = np.deg2rad(heading_deg)
        view = _view(p_WH, heading=heading)
        uv, _ = project(X_WC, _mesh_vertices_W(p_WH, heading), CAM.width, CAM.height, FOV_X)
        assert view.visible
        np.testing.assert_allclose(view.box_px[:2], [uv[:, 0].min(), uv[:, 0].max()], atol=1e-4, err_msg=str(p_WH))
        np.testing.assert_allclose(view.box_px[2:], [uv[:, 1].min(), uv[:, 1].max()], atol=0.2, err_msg=str(p_WH))
    # 1.2 m ahead, the head out of view: the feet's lowest row is the footprint vertex nearest the camera (0.6 px
    # below the feet's left and right edges)
    heading = np.deg2rad(heading_deg)
    uv, _ = project(X_WC, _mesh_vertices_W([1.3, 0.1], heading), CAM.width, CAM.height, FOV_X)
    assert _view([1.3, 0.1], heading=heading).box_px[3] == pytest.approx(uv[:, 1].max(), abs=0.05)


def test_a_person_walking_across_is_narrower_than_one_facing_the_camera():
    # 2 m ahead (1.9 m from the camera): facing it, arms included, 0.466 m wide; walking across it, the torso's 0.22 m
    # (0.228 m in perspective: its tangent points lie a little towards the camera)
    facing, across = _view([2.0, 0.0], heading=np.pi).box_px, _view([2.0, 0.0], heading=0.5 * np.pi).box_px
    assert facing[1] - facing[0] == pytest.approx(F_PX * 2 * (0.19 + 0.045 * np.sin(0.4 * np.pi)) / 1.9, rel=0.01)
    assert across[1] - across[0] == pytest.approx(F_PX * 0.228 / 1.9, rel=0.01)


def test_a_solid_is_drawn_when_its_box_holds_a_pixel_centre():
    # one solid: between two columns' centres (10.5 and 11.5) it covers none; reaching one, it does
    assert not covers_pixel_centre(np.array([[10.6, 5.2], [11.4, 9.8]]), np.zeros(2, int), 80, 40)
    assert covers_pixel_centre(np.array([[10.4, 5.2], [11.4, 9.8]]), np.zeros(2, int), 80, 40)
    assert not covers_pixel_centre(np.array([[10.2, 5.6], [14.8, 6.4]]), np.zeros(2, int), 80, 40)  # between two rows
    # two solids, one covering a column's centre only, the other a row's only: each on its own, so nothing drawn
    uv = np.array([[10.4, 5.6], [10.6, 6.4], [12.6, 7.4], [13.4, 7.6]])
    assert not covers_pixel_centre(uv, np.array([0, 0, 1, 1]), 80, 40)
    assert covers_pixel_centre(uv, np.zeros(4, int), 80, 40)
    # beyond the border: clipped to the image, so only the part inside counts
    assert not covers_pixel_centre(np.array([[-5.0, 10.0], [0.4, 20.0]]), np.zeros(2, int), 80, 40)
    assert covers_pixel_centre(np.array([[-5.0, 10.0], [0.6, 20.0]]), np.zeros(2, int), 80, 40)
    assert not covers_pixel_centre(np.zeros((0, 2)), np.zeros(0, int), 80, 40)


def test_a_human_half_inside_the_view_is_visible():
    # centre 56 deg to the left, 1 deg outside the 55 deg half field of view; at 3 m its arm reaches 3.4 deg inside
    view = _view(_at_bearing(56.0, 3.0))
    assert view.visible
    assert 0.0 <= view.box_px[0] < view.box_px[1] < 39.5 - F_PX * np.tan(np.deg2rad(51.0))  # u = 39.5 - f tan(bearing)
    assert not _view(_at_bearing(62.0, 3.0)).visible  # wholly outside: its arm's edge at 57.6 deg


def test_at_the_edge_of_the_view_what_is_seen_is_what_is_drawn(drake_open):
    # 58.2 deg to the left at 3 m: the footprint disc (0.25 m) would reach 53.4 deg, inside the view; the person
    # facing the camera shows its arm, the person walking across the view shows nothing (its torso ends at 56.1 deg)
    p_WH = _at_bearing(58.2, 3.0)
    for heading, drawn in ((_facing_camera(p_WH), True), (_facing_camera(p_WH) + 0.5 * np.pi, False)):
        drake_open.set_human_pose(p_WH[0], p_WH[1], heading)
        mask = drake_open.human_mask(X_WC, CAM.width, CAM.height, FOV_Y)
        assert bool(mask.any()) is drawn
        assert _view(p_WH, heading=heading).visible is drawn


def _placed_reaching(u_target: float, distance_m: float) -> np.ndarray:
    """The position at ``distance_m`` left of the view, facing the camera, whose rightmost mesh vertex projects to
    ``u_target`` px (bisection on the bearing)."""
    lo, hi = 40.0, 80.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        p_WH = _at_bearing(mid, distance_m)
        uv, _ = project(X_WC, _mesh_vertices_W(p_WH, _facing_camera(p_WH)), CAM.width, CAM.height, FOV_X)
        lo, hi = (mid, hi) if uv[:, 0].max() > u_target else (lo, mid)
    return _at_bearing(0.5 * (lo + hi), distance_m)


def test_a_sliver_short_of_the_first_pixel_centre_is_neither_drawn_nor_seen(drake_open):
    # the arm's edge 0.3 px into the image covers no pixel's centre (column 0's is at u = 0.5); at 0.7 px it does
    for u_edge, drawn in ((0.3, False), (0.7, True)):
        p_WH = _placed_reaching(u_edge, 1.5)
        drake_open.set_human_pose(p_WH[0], p_WH[1], _facing_camera(p_WH))
        assert bool(drake_open.human_mask(X_WC, CAM.width, CAM.height, FOV_Y).any()) is drawn
        assert _view(p_WH).visible is drawn


def test_the_rule_agrees_with_the_label_image_near_the_border(drake_open):
    """Seeded placements from 3 deg inside to 9 deg outside the view's left or right edge, 0.6-8 m, any heading: the rule says seen
    exactly where the renderer draws a pixel of the person (a placement whose innermost point lies within 0.1 px of
    the first or last column's centre is skipped: there the rasteriser's tie rule decides)."""
    rng = np.random.default_rng(7)
    half = 0.5 * CAM.fov_x_deg
    checked, seen = 0, 0
    for _ in range(200):
        bearing = float(rng.choice([-1.0, 1.0]) * (half + rng.uniform(-3.0, 9.0)))
        p_WH, heading = _at_bearing(bearing, float(rng.uniform(0.6, 8.0))), float(rng.uniform(-np.pi, np.pi))
        verts = _mesh_vertices_W(p_WH, heading)
        uv, z = project(X_WC, verts, CAM.width, CAM.height, FOV_X)
        u = uv[z > CAM.near_m, 0]
        innermost = u.max() - 0.5 if bearing > 0 else CAM.width - 0.5 - u.min()  # how far it reaches past the centres
        if u.size and abs(innermost) < 0.1:
            continue
        drake_open.set_human_pose(p_WH[0], p_WH[1], heading)
        drawn = bool(drake_open.human_mask(X_WC, CAM.width, CAM.height, FOV_Y).any())
        assert _view(p_WH, heading=heading).visible is drawn, (bearing, p_WH, heading)
        checked, seen = checked + 1, seen + drawn
    assert checked >= 170 and 40 <= seen <= checked - 40  # both outcomes well represented


def test_a_near_human_whose_head_and_feet_are_out_of_view_is_visible_by_its_legs():
    # 0.35 m ahead of the camera the view spans 0.4 +- 0.25 m in height: the legs' points at 0.27 and 0.55 m are in it,
    # the head and feet not
    assert _view([0.45, 0.0]).visible


def test_a_human_behind_a_wall_is_not_visible_and_one_behind_a_sofa_is():
    wall = Scene(name="wall", boundary=OPEN.boundary, obstacles=(Obstacle("wall", "box", 2.0, center=(2.0, 0.0), size=(0.2, 3.0)),))
    assert not _view([3.0, 0.0], wall).visible
    assert np.all(np.isnan(_view([3.0, 0.0], wall).box_px))
    # a 0.45 m sofa between hides the legs (the camera is at 0.4 m) but not the head and shoulders
    sofa = Scene(name="sofa", boundary=OPEN.boundary, obstacles=(Obstacle("sofa", "box", 0.45, center=(2.0, 0.0), size=(0.8, 2.0)),))
    view = _view([3.5, 0.0], sofa)
    assert view.visible
    assert view.box_px[3] < 19.5  # only points above the camera's row: the legs are hidden
    disc = Scene(name="pillar", boundary=OPEN.boundary, obstacles=(Obstacle("pillar", "cylinder", 3.0, center=(2.0, 0.0), radius=0.6),))
    assert not _view([3.5, 0.0], disc).visible


def test_a_wall_hides_only_the_part_of_the_body_behind_it():
    # a wall ending at y = 0 between camera and human hides the human's right half (-y_W is the image's right)
    half = Scene(name="half", boundary=OPEN.boundary, obstacles=(Obstacle("wall", "box", 3.0, center=(2.0, -1.5), size=(0.2, 3.0)),))
    full, cut = _view([3.1, 0.0]), _view([3.1, 0.0], half)
    assert cut.visible
    assert cut.box_px[0] == pytest.approx(full.box_px[0]) and cut.box_px[1] < 0.5 * (full.box_px[0] + full.box_px[1]) + 0.5


def test_box_columns_are_the_rendered_human_columns(drake_open):
    """The renderer is the oracle: its first and last drawn column of the person are the box's, to the pixel
    centres (column j is drawn when the body covers u = j + 0.5), for people facing and walking across the view."""
    for p_WH in ([2.1, 0.0], [3.0, 1.2], _at_bearing(50.0, 2.5), _at_bearing(-40.0, 5.0), [1.2, 0.3]):
        for heading in (_facing_camera(p_WH), _facing_camera(p_WH) + 0.5 * np.pi, 0.3):
            drake_open.set_human_pose(p_WH[0], p_WH[1], heading)
            cols = np.flatnonzero(drake_open.human_mask(X_WC, CAM.width, CAM.height, FOV_Y).any(axis=0))
            box = _view(p_WH, heading=heading).box_px
            assert cols.size
            # [first column, last column + 1) px against the box: each end within half a pixel
            np.testing.assert_allclose([cols.min(), cols.max() + 1.0], box[:2], atol=0.5 + 1e-3, err_msg=str((p_WH, heading)))


def test_the_world_sees_the_human_where_its_camera_draws_it():
    """Along two rendered lobby episodes (the expert nominal under the teacher; trials in which the human crosses the
    view's border, where its heading decides 5 frames each) the world's per-frame visibility, the one record the
    teacher and the label read, equals its own label image having a human pixel."""
    from teacher_drake.cbf.teacher import Teacher, teacher_config_for
    from teacher_drake.nominal.registry import load_nominal
    from teacher_drake.world.scenarios import sample_trial
    from teacher_drake.world.simulation import World, WorldConfig

    world = World("lobby", WorldConfig(render=True, time_limit_s=20.0))
    teacher, policy = Teacher(teacher_config_for(world)), load_nominal("expert", world)
    seen = drawn = agree = steps = 0
    for index in (4, 11):
        trial = sample_trial(world.scene, 41, index)
        obs = world.reset(trial)
        policy.reset(trial)
        for _ in range(200):
            visible, mask = world.human_view().visible, world.human_mask()
            assert bool(obs.privileged.human_visible[-1]) is visible
            seen, drawn, agree, steps = seen + visible, drawn + bool(mask.any()), agree + (visible is bool(mask.any())), steps + 1
            record = world.step(teacher.filter(obs.privileged, policy.act(obs)).u_safe)
            obs = record.observation
            if record.collision_static or record.collision_human or record.goal_distance_m <= world.config.goal_tolerance_m:
                break
    assert agree == steps and 30 <= seen <= steps - 30, (agree, seen, drawn, steps)
