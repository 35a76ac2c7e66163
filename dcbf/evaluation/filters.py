"""Safety filters by spec, the one way evaluation, collection, demos and benchmarks build them.

Specs (``dcbf eval --filter``):

- ``none``: no filter, u_nom is executed;
- ``teacher``: the privileged DP-CBF teacher (``teacher.TeacherFilter``), matched to the world's camera and limits.
- ``teacher-nomargin``: the same teacher without the human's uncertainty margin (beta = 0; the margin ablation).
- ``teacher:FIELD=VALUE+FIELD=VALUE``: the teacher with ``TeacherConfig`` overrides (``+`` between them, since specs
  are comma-separated), e.g. ``teacher:static_clearance=0.1`` (the clearance beyond contact, m, issue 36); the
  filter is named by its spec in every table.
- ``safer-splat``, ``nerf-cbf``: the visual-CBF baselines (``teacher_drake.baselines``), matched to the world's
  scene, camera, limits and control period.
- ``onnx:PATH``: any file written by ``dcbf export``, run through the robot runtime
  (``student_edge.runtime.SafetyFilter``, one camera frame per step; ``dcbf.evaluation.onnx_filter``);
- ``student``: the shipped student for the scene under evaluation, exported once to a cached ONNX file and
  run through the same runtime.

Each filter is a ``teacher_drake.policy.SafetyFilter``. A spec is checked (``check_filter``)
before any episode starts, so a typo fails in the caller, not inside a Ray worker.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from teacher_drake.cbf.teacher import teacher_config_for

NAMES = ("none", "teacher", "teacher-nomargin", "safer-splat", "nerf-cbf", "student")
"""Specs that are plain names (prefixed specs such as ``onnx:PATH`` are listed in ``PREFIXES``)."""
PREFIXES: tuple[str, ...] = ("onnx", "teacher")
"""Spec prefixes that take an argument after the colon."""


def teacher_overrides(arg: str) -> dict[str, float]:
    """'static_clearance=0.1+beta=0' -> {'static_clearance': 0.1, 'beta': 0.0} (ValueError naming a bad entry)."""
    from teacher_drake.dataset.relabel import parse_overrides

    return parse_overrides(arg.replace("+", ","))


def _teacher(world, arg: str):
    from teacher_drake.cbf.teacher import TeacherFilter

    teacher = TeacherFilter(teacher_config_for(world, **teacher_overrides(arg)))
    if arg:
        teacher.name = f"teacher:{arg}"
    return teacher


def _teacher_nomargin(world, _arg: str):
    teacher = _teacher(world, "beta=0")
    teacher.name = "teacher-nomargin"
    return teacher


def _safer_splat(world, _arg: str):
    from teacher_drake.baselines.safer_splat import for_world

    return for_world(world)


def _nerf_cbf(world, _arg: str):
    from teacher_drake.baselines.nerf_cbf import for_world

    return for_world(world)


def _onnx(world, arg: str):
    from dcbf.evaluation.onnx_filter import OnnxWorldFilter

    return OnnxWorldFilter(arg, world)


def _student(world, _arg: str):
    from dcbf.evaluation.onnx_filter import student_filter

    return student_filter(world)


_BUILDERS: dict[str, Callable[[Any, str], Any]] = {
    "teacher": _teacher,
    "teacher-nomargin": _teacher_nomargin,
    "safer-splat": _safer_splat,
    "nerf-cbf": _nerf_cbf,
    "onnx": _onnx,
    "student": _student,
}
"""Name or prefix -> builder(world, argument after the colon or '')."""


def _split(spec: str) -> tuple[str, str]:
    head, sep, arg = spec.partition(":")
    if sep and head in PREFIXES:
        return head, arg
    return spec, ""


def check_filter(spec: str) -> None:
    """ValueError when ``spec`` names no filter (see the module docstring)."""
    head, arg = _split(spec)
    if head in PREFIXES and not arg and head not in NAMES:
        raise ValueError(f"safety filter {spec!r}: '{head}:' needs an argument")
    if head == "teacher" and spec != "teacher":
        try:
            overrides = teacher_overrides(arg)
        except ValueError as err:
            raise ValueError(f"safety filter {spec!r}: {err}") from None
        if not overrides:
            raise ValueError(f"safety filter {spec!r}: 'teacher:' needs FIELD=VALUE overrides")
    if head not in NAMES and head not in PREFIXES:
        known = ", ".join([*NAMES, *(f"{p}:..." for p in PREFIXES)])
        raise ValueError(f"unknown safety filter {spec!r} (known: {known})")


def check_filter_for_scene(spec: str, scene_name: str) -> None:
    """``check_filter``, plus what can be checked before a world exists: the student shipped for
    ``scene_name`` and an ``onnx:`` file exist (ValueError naming the remedy otherwise)."""
    check_filter(spec)
    head, arg = _split(spec)
    if head == "student":
        from student_edge.checkpoint import resolve_spec

        resolve_spec(f"student:{scene_name}")
    elif head == "onnx":
        from pathlib import Path

        if not Path(arg).is_file():
            raise ValueError(f"safety filter {spec!r}: no such file; write one with `dcbf export CKPT --out {arg}`")


def make_filter(spec: str, world):
    """The safety filter ``spec`` names, matched to ``world`` (None for 'none')."""
    check_filter(spec)
    if spec == "none":
        return None
    head, arg = _split(spec)
    return _BUILDERS[head](world, arg)


def filter_file(spec: str, scene_name: str):
    """The file the filter ``spec`` runs in ``scene_name``: the shipped student's checkpoint, an ``onnx:`` file, or None."""
    check_filter(spec)
    head, arg = _split(spec)
    if head == "student":
        from student_edge.checkpoint import resolve_spec

        return resolve_spec(f"student:{scene_name}")
    if head == "onnx":
        from pathlib import Path

        return Path(arg)
    return None


class _Registry:
    """This module's functions as a ``teacher_drake.policy.FilterSource`` (picklable, so Ray workers get it)."""

    def check_for_scene(self, spec: str, scene_name: str) -> None:
        check_filter_for_scene(spec, scene_name)

    def make(self, spec: str, world):
        return make_filter(spec, world)

    def file(self, spec: str, scene_name: str):
        return filter_file(spec, scene_name)


REGISTRY = _Registry()
"""The filter registry as a ``FilterSource``: what collection's student rollouts are handed."""

