"""SceneRenderer: textured visuals, OBJ meshes, the camera frame convention, pose helpers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from teacher_drake.world import textures
from teacher_drake.world.human_body import HumanBody
from teacher_drake.world.render import SceneRenderer, fov_y_from_x, look_at, robot_camera_pose
from teacher_drake.world.scene import Floor, Obstacle, Scene, SceneError

BOUNDARY = ((-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0))


def _png(folder, name, image):
    cv2.imwrite(str(folder / name), image[:, :, ::-1])
    return name


def _quad_obj(folder, texture: str) -> str:
    """A 1 m textured quad facing -x_W at x = 2.9 (in front of the wall at x = 3), with normals."""
    (folder / "quad.mtl").write_text(f"newmtl q\nKd 1 1 1\nmap_Kd {texture}\n")
    (folder / "quad.obj").write_text(
        "mtllib quad.mtl\nusemtl q\n"
        "v 2.9 0.5 0.5\nv 2.9 -0.5 0.5\nv 2.9 -0.5 1.5\nv 2.9 0.5 1.5\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn -1 0 0\n"
        "f 1/1/1 2/2/1 3/3/1 4/4/1\n"
    )
    return "quad.obj"


def test_camera_convention_right_is_plus_x(tmp_path):
    """A red box to the camera's right (-y_W for a camera looking along +x_W) lands in the image's right half."""
    scene = Scene(
        name="t",
        boundary=BOUNDARY,
        obstacles=(Obstacle("red", "box", 2.0, center=(3.0, -1.0), size=(0.5, 0.5), color=(1.0, 0.0, 0.0)),),
        floor=Floor(color=(0.3, 0.3, 0.3)),
    )
    img = SceneRenderer(scene, tmp_path).render(look_at([0.0, 0.0, 1.0], [3.0, 0.0, 1.0]), 64, 48, np.deg2rad(60.0))
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    red = (img[:, :, 0] > 120) & (img[:, :, 1] < 60)
    cols = np.nonzero(red)[1]
    assert cols.size > 0 and cols.min() > 32
    rows = np.nonzero(red)[0]
    # Camera at 1 m looks level: the box (0..2 m) spans both halves; the floor is in the bottom half only.
    assert rows.min() < 24 < rows.max()
    assert np.all(img[0, 0] == img[0, 1])  # background above the horizon


def test_textures_and_mesh_render(tmp_path):
    """Generated textured visuals vary; a textured OBJ quad shows its texture (a black/white marker)."""
    wall = _png(tmp_path, "brick.png", textures.bricks(0, (0.7, 0.3, 0.2)))
    floor = _png(tmp_path, "floor.png", textures.tiles(1, (0.7, 0.7, 0.65)))
    marker = np.full((60, 60, 3), 255, np.uint8)
    marker[:, :30] = 0
    _png(tmp_path, "marker.png", marker)
    scene = Scene(
        name="t",
        boundary=BOUNDARY,
        obstacles=(
            Obstacle("wall", "box", 2.0, center=(3.1, 0.0), size=(0.2, 6.0), texture=wall),
            Obstacle("marker", "box", 1.0, center=(2.95, 0.0), size=(0.02, 1.0), mesh=_quad_obj(tmp_path, "marker.png")),
        ),
        floor=Floor(texture=floor),
    )
    renderer = SceneRenderer(scene, tmp_path)
    img = renderer.render(look_at([0.0, 0.0, 1.0], [3.0, 0.0, 1.0]), 160, 120, np.deg2rad(40.0))
    gray = img.mean(axis=2)
    # The quad spans x_C in [-0.5, 0.5] m at 2.9 m: its texture's u=0 (black) edge is at +y_W, the image's left.
    assert gray[60, 65] < 40 and gray[60, 95] > 150
    assert img[10:50, 10:30].std() > 10  # bricks are not uniform
    with pytest.raises(ValueError, match="4x4"):
        renderer.render(np.eye(3), 10, 10, 1.0)


def test_missing_texture_is_a_clear_error(tmp_path):
    scene = Scene(name="t", boundary=BOUNDARY, obstacles=(Obstacle("w", "box", 1.0, size=(1.0, 1.0), texture="nope.png"),))
    with pytest.raises(SceneError, match="nope.png"):
        SceneRenderer(scene, tmp_path)


def test_human_is_visible_where_placed(tmp_path):
    scene = Scene(name="t", boundary=BOUNDARY, floor=Floor(color=(0.3, 0.3, 0.3)))
    renderer = SceneRenderer(scene, tmp_path, human=HumanBody(shirt=(1.0, 0.0, 0.0)))
    X_WC = robot_camera_pose(0.0, 0.0, 0.0, 0.1, 0.4)
    fov_y = fov_y_from_x(np.deg2rad(110.0), 80, 40)
    empty = renderer.render(X_WC, 80, 40, fov_y)
    renderer.set_human_pose(2.0, 0.0, np.pi)
    seen = renderer.render(X_WC, 80, 40, fov_y)
    changed = np.abs(seen.astype(int) - empty.astype(int)).sum(axis=2) > 30
    cols = np.nonzero(changed)[1]
    assert changed.sum() > 20 and 30 <= cols.mean() <= 50


def test_pose_helpers_are_rotations():
    for X in (look_at([1.0, 2.0, 1.4], [3.0, -1.0, 0.5]), robot_camera_pose(1.0, 2.0, 0.7, 0.1, 0.4, 0.2)):
        R = X[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    X = robot_camera_pose(1.0, 2.0, np.pi / 2, 0.1, 0.4)
    assert np.allclose(X[:3, 3], [1.0, 2.1, 0.4])
    assert np.allclose(X[:3, 2], [0.0, 1.0, 0.0]) and np.allclose(X[:3, 0], [1.0, 0.0, 0.0])
    assert np.isclose(fov_y_from_x(np.pi / 2, 100, 100), np.pi / 2)


def test_floor_mesh_and_bad_obj(tmp_path):
    """A reconstructed floor (textured OBJ) replaces the generated one; an OBJ Drake cannot load is a SceneError."""
    _png(tmp_path, "green.png", np.tile(np.array([[[0, 200, 0]]], np.uint8), (8, 8, 1)))
    (tmp_path / "floor.mtl").write_text("newmtl f\nKd 1 1 1\nmap_Kd green.png\n")
    (tmp_path / "floor.obj").write_text(
        "mtllib floor.mtl\nusemtl f\nv -5 -5 0\nv 5 -5 0\nv 5 5 0\nv -5 5 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1 4/4/1\n"
    )
    scene = Scene(name="t", boundary=BOUNDARY, floor=Floor(mesh="floor.obj"))
    img = SceneRenderer(scene, tmp_path).render(look_at([0.0, 0.0, 1.4], [2.0, 0.0, 0.0]), 32, 24, 1.0)
    assert img[20, 16, 1] > 100 and img[20, 16, 0] < 60
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(SceneError, match="bad.obj"):
        SceneRenderer(Scene(name="t", boundary=BOUNDARY, floor=Floor(mesh="bad.obj")), tmp_path)


def test_body_meshes_and_obj_text_are_those_of_the_plain_numpy_code():
    # side_walls' norms and to_obj's formatting skip numpy's per-call overhead; the text Drake loads must not change.
    from teacher_drake.world.human_body import HumanBody, body_parts
    from teacher_drake.world.visual_mesh import side_walls, to_obj

    rng = np.random.default_rng(5)
    for part in body_parts(HumanBody.sample(rng)):
        m = part.mesh
        reference = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in m.vertices] + [f"vt {u:.6f} {v:.6f}" for u, v in m.uvs]
        reference += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in m.normals] + ["f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in f) for f in m.faces]
        assert to_obj(m, "a.mtl", "a") == "\n".join(["mtllib a.mtl", "usemtl a", *reference]) + "\n"
    poly = np.array([[0.3, 0.0], [0.0, 0.2], [-0.3, 0.0], [0.0, -0.2]])
    walls = side_walls(poly, 0.0, 1.0, 0.25, smooth_center=np.zeros(2))
    radial = walls.vertices[:, :2] / np.linalg.norm(walls.vertices[:, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(walls.normals[:, :2], radial, rtol=0, atol=1e-15)
