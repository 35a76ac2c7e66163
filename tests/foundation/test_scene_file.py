"""The scene file format: strict loading, clear errors, exact round trips."""

from __future__ import annotations

import pytest

from teacher_drake.world.scene import Obstacle, Scene, SceneError, load_scene, save_scene


def _scene() -> Scene:
    return Scene(
        name="t",
        boundary=((0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)),
        obstacles=(Obstacle(name="pole", shape="cylinder", height=1.0, center=(2.0, 1.5), radius=0.2),),
    )


def test_round_trip(tmp_path):
    save_scene(_scene(), tmp_path)
    loaded, folder = load_scene(tmp_path)
    assert loaded == _scene()
    assert folder == tmp_path
    assert load_scene(tmp_path / "scene.yaml")[0] == _scene()


def test_unknown_key_names_the_key(tmp_path):
    save_scene(_scene(), tmp_path)
    text = (tmp_path / "scene.yaml").read_text().replace("radius: 0.2", "raduis: 0.2")
    (tmp_path / "scene.yaml").write_text(text)
    with pytest.raises(SceneError, match="raduis"):
        load_scene(tmp_path)


def test_missing_scene_is_a_clear_error(tmp_path):
    with pytest.raises(SceneError, match="not a scene folder"):
        load_scene(tmp_path / "nowhere")
    with pytest.raises(SceneError, match="has no scene.yaml"):
        load_scene(tmp_path)
