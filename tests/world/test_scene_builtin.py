"""The built-in scenes: each validates, renders a non-uniform image, and is reproducible from its builder."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dcbf.commands.scene import render_scene_image
from teacher_drake.world.builtin_scenes import BUILDERS
from teacher_drake.world.render import SceneRenderer, fov_y_from_x, robot_camera_pose
from teacher_drake.world.scenarios import sample_trial
from teacher_drake.world.scene import BUILTIN_DIR, builtin_scenes, load_scene
from teacher_drake.world.scene_check import validate_scene


def test_three_builtin_scenes_ship():
    assert builtin_scenes() == ["library", "lobby", "outside"]


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_builtin_validates_and_renders_non_uniform(name):
    scene, folder = validate_scene(name)
    trial = sample_trial(scene, 0, 0)
    cam = scene.camera
    img = SceneRenderer(scene, folder).render(
        robot_camera_pose(*trial.start, cam.mount_forward_m, cam.mount_height_m), cam.width, cam.height, fov_y_from_x(np.deg2rad(cam.fov_x_deg), cam.width, cam.height)
    )
    assert img.shape == (cam.height, cam.width, 3)
    assert img.std() > 10.0 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_shipped_files_match_the_builder(name):
    scene, textures = BUILDERS[name]()
    shipped, folder = load_scene(name)
    assert shipped == scene
    for file, image in textures.items():
        assert np.array_equal(cv2.imread(str(folder / file))[:, :, ::-1], image), file


def test_render_command_writes_view_and_map(tmp_path):
    out = render_scene_image("library", tmp_path / "library.png", size=(160, 80))
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] > img.shape[0] and img.std() > 10.0
    assert (BUILTIN_DIR / "library" / "scene.yaml").is_file()
