"""Safety filters by spec, the one way evaluation, collection, demos and benchmarks build them.

Specs (``dcbf eval --filter``):

- ``none``: no filter, u_nom is executed;
- ``teacher``: the privileged DP-CBF teacher (``teacher.TeacherFilter``), matched to the world's camera and limits.

Each filter is a ``teacher_drake.policy.SafetyFilter``. A spec is checked (``check_filter``)
before any episode starts, so a typo fails in the caller, not inside a Ray worker.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

NAMES = ("none", "teacher")
"""Specs that are plain names (prefixed specs such as ``onnx:PATH`` are listed in ``PREFIXES``)."""
PREFIXES: tuple[str, ...] = ()
"""Spec prefixes that take an argument after the colon."""


def teacher_config_for(world, **overrides):
    """The ``TeacherConfig`` matched to ``world``: its ray count, its camera's horizontal field of view, its limits."""
    from teacher_drake.teacher import TeacherConfig

    return TeacherConfig(n_rays=world.config.n_rays, fov_rad=float(np.deg2rad(world.camera.fov_x_deg)), limits=world.config.limits, **overrides)


def _teacher(world, _arg: str):
    from teacher_drake.teacher import TeacherFilter

    return TeacherFilter(teacher_config_for(world))


_BUILDERS: dict[str, Callable[[Any, str], Any]] = {"teacher": _teacher}
"""Name or prefix -> builder(world, argument after the colon or '')."""


def _split(spec: str) -> tuple[str, str]:
    head, sep, arg = spec.partition(":")
    if sep and head in PREFIXES:
        return head, arg
    return spec, ""


def check_filter(spec: str) -> None:
    """ValueError when ``spec`` names no filter (see the module docstring)."""
    head, arg = _split(spec)
    if head in PREFIXES and not arg:
        raise ValueError(f"safety filter {spec!r}: '{head}:' needs an argument")
    if head not in NAMES and head not in PREFIXES:
        known = ", ".join([*NAMES, *(f"{p}:..." for p in PREFIXES)])
        raise ValueError(f"unknown safety filter {spec!r} (known: {known})")


def make_filter(spec: str, world):
    """The safety filter ``spec`` names, matched to ``world`` (None for 'none')."""
    check_filter(spec)
    if spec == "none":
        return None
    head, arg = _split(spec)
    return _BUILDERS[head](world, arg)
