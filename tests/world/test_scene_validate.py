"""`dcbf scene validate`: clear errors for a bad scene file."""

from __future__ import annotations

import pytest

from dcbf import cli
from teacher_drake.world.scene import Floor, Obstacle, Scene, SceneError, save_scene
from teacher_drake.world.scene_check import scene_problems, validate_scene

ROOM = ((0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0))


def _save(tmp_path, **kwargs):
    save_scene(Scene(name="t", boundary=ROOM, **kwargs), tmp_path)
    return tmp_path


def test_valid_scene_passes(tmp_path, capsys):
    _save(tmp_path, obstacles=(Obstacle("pole", "cylinder", 1.0, center=(3.0, 2.0), radius=0.2),))
    validate_scene(tmp_path)
    assert cli.main(["scene", "validate", str(tmp_path)]) == 0
    assert "is valid" in capsys.readouterr().out


def test_missing_mesh_is_named(tmp_path):
    _save(tmp_path, obstacles=(Obstacle("statue", "box", 1.0, center=(3.0, 2.0), size=(0.5, 0.5), mesh="statue.obj"),))
    with pytest.raises(SceneError, match="statue.obj.*not found"):
        validate_scene(tmp_path)
    assert cli.main(["scene", "validate", str(tmp_path)]) == 1


def test_mesh_without_normals_or_texture_is_named(tmp_path):
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "m.mtl").write_text("newmtl a\nmap_Kd missing.png\n")
    problems = scene_problems(Scene(name="t", boundary=ROOM, floor=Floor(mesh="m.obj")), tmp_path)
    assert any("no normals" in p for p in problems) and any("missing.png" in p for p in problems)


def test_empty_free_space_is_an_error(tmp_path):
    _save(tmp_path, obstacles=(Obstacle("slab", "box", 1.0, center=(3.0, 2.0), size=(6.0, 4.0)),))
    with pytest.raises(SceneError, match="free space is empty"):
        validate_scene(tmp_path)


def test_unknown_key_is_an_error(tmp_path):
    _save(tmp_path)
    text = (tmp_path / "scene.yaml").read_text().replace("description:", "colour: red\ndescription:")
    (tmp_path / "scene.yaml").write_text(text)
    with pytest.raises(SceneError, match="colour"):
        validate_scene(tmp_path)


def test_bad_geometry_is_listed_all_at_once(tmp_path):
    scene = Scene(
        name="t",
        boundary=tuple(reversed(ROOM)),
        obstacles=(
            Obstacle("a", "cone", 1.0),
            Obstacle("b", "prism", 1.0, vertices=((0.0, 0.0), (0.0, 1.0), (1.0, 0.0))),
            Obstacle("b", "cylinder", -1.0, radius=0.0),
        ),
    )
    problems = scene_problems(scene, tmp_path)
    for needle in ("counter-clockwise with positive area", "'cone'", "convex counter-clockwise", "more than once", "height must be", "radius must be"):
        assert any(needle in p for p in problems), needle
