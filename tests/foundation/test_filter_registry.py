"""The filter registry: every spec resolves or fails before any episode runs, with a remedy."""

import pytest

from dcbf.evaluation.closed_loop import evaluate
from dcbf.evaluation.filters import check_filter, check_filter_for_scene, make_filter


def test_unknown_and_incomplete_specs_are_refused():
    with pytest.raises(ValueError, match="unknown safety filter 'pupil'"):
        check_filter("pupil")
    with pytest.raises(ValueError, match="'onnx:' needs an argument"):
        check_filter("onnx:")


def test_missing_files_fail_in_the_caller_not_in_a_worker(tmp_path):
    missing = tmp_path / "nope.onnx"
    with pytest.raises(ValueError, match="no such file; write one with `dcbf export"):
        evaluate("lobby", ["forward"], [f"onnx:{missing}"], trials=1, num_workers=2, quiet=True)
    with pytest.raises(ValueError, match="no shipped student for scene 'atrium'"):
        check_filter_for_scene("student", "atrium")
    for scene in ("outside", "lobby", "library"):  # the package ships one per built-in scene
        check_filter_for_scene("student", scene)


def test_teacher_without_margin_differs_only_in_beta():
    from teacher_drake.world.simulation import World, WorldConfig

    lobby_world = World("lobby", WorldConfig(render=False))
    with_margin, without = make_filter("teacher", lobby_world), make_filter("teacher-nomargin", lobby_world)
    assert with_margin.teacher.config.beta == 1.0 and without.teacher.config.beta == 0.0
    assert without.name == "teacher-nomargin"
    assert with_margin.teacher.config.__class__(**{**with_margin.teacher.config.__dict__, "beta": 0.0}) == without.teacher.config


def test_teacher_overrides_spec_sets_the_fields_and_names_the_filter():
    from teacher_drake.world.simulation import World, WorldConfig

    lobby_world = World("lobby", WorldConfig(render=False))
    plain = make_filter("teacher", lobby_world)
    thick = make_filter("teacher:static_clearance=0.1+human_clearance=0.2", lobby_world)
    assert plain.name == "teacher" and thick.name == "teacher:static_clearance=0.1+human_clearance=0.2"
    assert (thick.teacher.config.static_clearance, thick.teacher.config.human_clearance) == (0.1, 0.2)
    assert plain.teacher.config.__class__(**{**plain.teacher.config.__dict__, "static_clearance": 0.1, "human_clearance": 0.2}) == thick.teacher.config
    with pytest.raises(ValueError, match="'teacher:' needs FIELD=VALUE"):
        check_filter("teacher:")
    with pytest.raises(ValueError, match="safety filter 'teacher:clearance=1'.*TeacherConfig field"):
        check_filter("teacher:clearance=1")
