"""The one visibility rule (body points inside the image, not hidden by an obstacle's prism) and the human's image box."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_drake.world.human_body import HumanBody
from teacher_drake.world.render import SceneRenderer, fov_y_from_x, robot_camera_pose
from teacher_drake.world.scene import CameraConfig, Obstacle, Scene
from teacher_drake.world.visibility import Occluders, human_view

CAM = CameraConfig()
FOV_X = np.deg2rad(CAM.fov_x_deg)
F_PX = 0.5 * CAM.width / np.tan(0.5 * FOV_X)
"""Focal length, px (28.0 at 80 px and 110 deg)."""
X_WC = robot_camera_pose(0.0, 0.0, 0.0, CAM.mount_forward_m, CAM.mount_height_m)
"""The robot at the origin heading +x_W: the camera at (0.1, 0, 0.4) m looking along +x_W."""
BODY = HumanBody()
OPEN = Scene(name="open", boundary=((-9.0, -9.0), (9.0, -9.0), (9.0, 9.0), (-9.0, 9.0)), obstacles=())


def _view(p_WH, scene: Scene = OPEN, X=X_WC):
    return human_view(X, CAM.width, CAM.height, FOV_X, CAM.near_m, CAM.far_m, np.asarray(p_WH, float), BODY.height_m, BODY.radius_m, Occluders.from_scene(scene))


def _at_bearing(bearing_deg: float, distance_m: float) -> np.ndarray:
    """A human position at ``bearing_deg`` (CCW from the heading) and ``distance_m`` from the camera, m."""
    b = np.deg2rad(bearing_deg)
    return X_WC[:2, 3] + distance_m * np.array([np.cos(b), np.sin(b)])


def test_box_of_a_human_straight_ahead_is_the_pinhole_projection_of_its_edges_head_and_feet():
    # 2 m ahead of the camera: the edges at +-0.25 m are +-f 0.25 / 2 px from the centre column, the top of the head
    # (1.75 m, 1.35 m above the camera) f 1.35 / 2 px above the centre row, the feet f 0.4 / 2 px below it.
    view = _view([2.1, 0.0])
    assert view.visible
    expected = [40 - F_PX * 0.125, 40 + F_PX * 0.125, 20 - F_PX * 1.35 / 2.0, 20 + F_PX * 0.4 / 2.0]
    np.testing.assert_allclose(view.box_px, expected, atol=1e-4)
    np.testing.assert_allclose(view.box_px[:2], [36.4986, 43.5014], atol=1e-3)  # columns 36-43


def test_a_human_half_inside_the_view_is_visible():
    # centre 56 deg to the left, 1 deg outside the 55 deg half field of view; at 3 m its near edge is 4.8 deg inside
    view = _view(_at_bearing(56.0, 3.0))
    assert view.visible
    assert 0.0 <= view.box_px[0] < view.box_px[1] < 40.0 - F_PX * np.tan(np.deg2rad(50.0))  # at the left edge: u = 40 - f tan(bearing)
    assert not _view(_at_bearing(62.0, 3.0)).visible  # wholly outside: its near edge at 57.2 deg


def test_a_near_human_whose_head_and_feet_are_out_of_view_is_visible_by_its_knees():
    # 0.35 m ahead of the camera the view spans 0.4 +- 0.25 m in height: the knees (0.44 m) are in it, the head and feet not
    assert _view([0.45, 0.0]).visible


def test_a_human_behind_a_wall_is_not_visible_and_one_behind_a_sofa_is():
    wall = Scene(name="wall", boundary=OPEN.boundary, obstacles=(Obstacle("wall", "box", 2.0, center=(2.0, 0.0), size=(0.2, 3.0)),))
    assert not _view([3.0, 0.0], wall).visible
    assert np.all(np.isnan(_view([3.0, 0.0], wall).box_px))
    # a 0.45 m sofa between hides the legs (the camera is at 0.4 m) but not the head and shoulders
    sofa = Scene(name="sofa", boundary=OPEN.boundary, obstacles=(Obstacle("sofa", "box", 0.45, center=(2.0, 0.0), size=(0.8, 2.0)),))
    view = _view([3.5, 0.0], sofa)
    assert view.visible
    assert view.box_px[3] < 20.0  # only points above the camera's row: the legs are hidden
    disc = Scene(name="pillar", boundary=OPEN.boundary, obstacles=(Obstacle("pillar", "cylinder", 3.0, center=(2.0, 0.0), radius=0.6),))
    assert not _view([3.5, 0.0], disc).visible


def test_a_wall_hides_only_the_part_of_the_body_behind_it():
    # a wall ending at y = 0 between camera and human hides the human's right half (-y_W is the image's right)
    half = Scene(name="half", boundary=OPEN.boundary, obstacles=(Obstacle("wall", "box", 3.0, center=(2.0, -1.5), size=(0.2, 3.0)),))
    full, cut = _view([3.1, 0.0]), _view([3.1, 0.0], half)
    assert cut.visible
    assert cut.box_px[0] == pytest.approx(full.box_px[0]) and cut.box_px[1] < 0.5 * (full.box_px[0] + full.box_px[1]) + 0.5


def test_box_columns_match_the_rendered_human(tmp_path):
    """The renderer is the oracle: the columns where the frame changes when the human is placed are the box's columns."""
    renderer = SceneRenderer(OPEN, tmp_path, human=BODY)
    fov_y = fov_y_from_x(FOV_X, CAM.width, CAM.height)
    renderer.set_human_pose(50.0, 50.0, 0.0)
    empty = renderer.render(X_WC, CAM.width, CAM.height, fov_y).astype(int)
    for p_WH in ([2.1, 0.0], [3.0, 1.2], _at_bearing(54.0, 2.5), _at_bearing(-40.0, 5.0)):
        to_camera = X_WC[:2, 3] - p_WH
        renderer.set_human_pose(p_WH[0], p_WH[1], float(np.arctan2(to_camera[1], to_camera[0])))  # facing the camera: 0.47 m wide
        frame = renderer.render(X_WC, CAM.width, CAM.height, fov_y).astype(int)
        # columns where two or more rows change (the one-row seam at the horizon changes with any placement)
        cols = np.flatnonzero((np.abs(frame - empty).sum(axis=2) > 30).sum(axis=0) >= 2)
        box = _view(p_WH).box_px
        assert cols.size
        # the rendered extent [first column, last column + 1) px against the box, each end to 1 px
        np.testing.assert_allclose([cols.min(), cols.max() + 1.0], box[:2], atol=1.0, err_msg=str(p_WH))
