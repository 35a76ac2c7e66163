"""An exported filter file as a ``teacher_drake.policy.SafetyFilter``, so evaluation runs exactly what the robot runs.

The adapter hands ``student_edge.runtime.SafetyFilter`` one camera frame per control step
(``obs.robot.frames[-1]``, the frame at t) with the step's simulated time as its stamp; the
runtime builds the t-2D, t-D, t history itself, as on the robot (the test checks it equals
the world's own ``obs.robot.frames``). Specs (``dcbf.evaluation.filters``):

- ``onnx:PATH``: any file written by ``dcbf export``;
- ``student``: the shipped student for the scene under evaluation
  (``student_edge/pretrained/{scene}.pt``), exported once to a cached, checked ONNX file
  (``$DCBF_CACHE_DIR`` or ``~/.cache/dcbf``, keyed by the checkpoint's sha256, the package
  version and the file format's ``SCHEMA_VERSION``).

The file must match the world: history stride, control period, horizontal field of view,
image aspect ratio, action box and top speed (a ValueError names every mismatch). The
file's ``head`` is not the world's business: every head has the same inputs and output.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np

from student_edge.runtime import ASPECT_TOLERANCE, SCHEMA_VERSION, FilterSpec, SafetyFilter

INTERVENE_TOL = 1e-4
"""The filter intervened when max |u_safe - u_nom| exceeds this, m/s^2 or rad/s (above the graph's float32 rounding)."""


def check_world_match(spec: FilterSpec, world, source: str) -> None:
    """ValueError unless the filter ``spec`` was made for ``world``'s stride, period, camera and limits (v_max included)."""
    cfg, cam, lim = world.config, world.camera, world.config.limits
    checks = {
        "history_stride": (spec.history_stride, cfg.history.stride_steps),
        "control_period_s": (spec.control_period_s, cfg.history.control_period_s),
        "fov_deg": (spec.fov_deg, cam.fov_x_deg),
        "a_min": (spec.a_min, lim.a_min),
        "a_max": (spec.a_max, lim.a_max),
        "omega_max": (spec.omega_max, lim.omega_max),
        "v_max": (spec.v_max, lim.v_max),
        "image aspect (width/height)": (spec.image_width / spec.image_height, cam.width / cam.height),
    }
    bad = [f"{key}: file {f:g}, world {w:g}" for key, (f, w) in checks.items() if abs(f - w) > (ASPECT_TOLERANCE if "aspect" in key else 1e-6) * max(1.0, abs(w))]
    if bad:
        raise ValueError(f"safety filter {source} was exported for another world ({'; '.join(bad)}); export one for this world's dataset")


class OnnxWorldFilter:
    """``SafetyFilter`` protocol over ``student_edge.runtime.SafetyFilter``.

    Args:
        path: the ONNX filter file.
        world: the ``teacher_drake.world.simulation.World`` it will run in (checked with ``check_world_match``); None skips the check.
        name: the filter's name in results (default ``onnx:PATH``).
        providers: onnxruntime execution providers (default CPU).
    """

    def __init__(self, path: str | Path, world=None, *, name: str | None = None, providers=None) -> None:
        self.name = name or f"onnx:{path}"
        self.runtime = SafetyFilter(path, providers)
        if world is not None:
            check_world_match(self.runtime.spec, world, self.name)
        self._step = 0

    def reset(self, trial: Any) -> None:
        """New episode: empty history, time from 0."""
        self.runtime.reset()
        self._step = 0

    def filter(self, obs, u_nom: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """(2,) command and info: ``intervened``, ``feasible`` (False only on a fail-safe), ``fail_safe`` (its reason or None)."""
        u_nom = np.asarray(u_nom, float).reshape(2)
        stamp = self._step * self.runtime.spec.control_period_s
        self._step += 1
        u = self.runtime.step(obs.robot.frames[-1], obs.robot.speed, u_nom, stamp_s=stamp)
        reason = self.runtime.last_fail_safe
        intervened = bool(np.max(np.abs(u - u_nom)) > INTERVENE_TOL) if np.isfinite(u_nom).all() else True
        return u, {"intervened": intervened, "feasible": reason is None, "fail_safe": reason}


def _cache_dir() -> Path:
    return Path(os.environ.get("DCBF_CACHE_DIR", Path.home() / ".cache" / "dcbf")) / "students"


def shipped_student_onnx(scene: str) -> Path:
    """The checked ONNX export of the shipped student for ``scene``, exported on first use and cached."""
    from student_edge.checkpoint import resolve_spec
    from teacher_drake.provenance import package_version

    spec = f"student:{scene}"
    checkpoint = resolve_spec(spec)  # ValueError naming the shipped scenes when there is none for this one
    digest = hashlib.sha256(checkpoint.read_bytes()).hexdigest()[:16]
    target = _cache_dir() / f"{scene}-{digest}-{package_version()}-schema{SCHEMA_VERSION}.onnx"  # a file of an older format is not reused
    if not target.is_file():
        from export.writer import export_student

        export_student(spec, target)  # checked; written atomically, so parallel workers cannot see half a file
    return target


def student_filter(world) -> OnnxWorldFilter:
    """The ``student`` spec: the shipped student for ``world``'s scene through the robot runtime."""
    return OnnxWorldFilter(shipped_student_onnx(world.scene.name), world, name="student")
