"""Nominal policies by name or path, the one way evaluation, demos and benchmarks build them.

Specs:

- ``expert``: privileged planner + tracker (labels for IL; ignores the human);
- ``forward``: the hardware test's joystick (0.75 m/s straight ahead);
- ``random``: uniform random commands (the learnability baseline);
- ``il`` / ``rl``: the trained policy for the scene at ``runs/nominal/{kind}-{scene}.pt``;
- a path to a trained policy file (``dcbf train-nominal`` output; its kind is read from it);
- ``vint:PATH`` or a path ending in ``.onnx``: a ViNT-style model (TorchScript or ONNX, see ``vint``).
"""

from __future__ import annotations

from pathlib import Path

from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.files import KINDS, default_path, read_policy_file

BUILTIN = ("expert", "forward", "random")


def _is_vint(spec: str) -> bool:
    return spec.startswith("vint:") or spec.endswith(".onnx")


def policy_file(spec: str, scene_name: str | None) -> Path | None:
    """The trained-policy file ``spec`` names (None for built-in and ViNT specs).

    A bare 'il'/'rl' resolves to ``files.default_path(kind, scene_name)``. ValueError for an
    unknown name or a file that is not there.
    """
    if spec in BUILTIN or _is_vint(spec):
        return None
    if spec in KINDS:
        if scene_name is None:
            raise ValueError(f"nominal {spec!r}: a bare trained-policy name needs the scene it was trained for")
        path = default_path(spec, scene_name)
        if not path.is_file():
            raise ValueError(f"nominal {spec!r}: no {path}; train it with `dcbf train-nominal {spec} --scene {scene_name}` or give a path")
        return path
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"unknown nominal policy {spec!r}: not one of {', '.join(BUILTIN + KINDS)}, 'vint:PATH' or an existing policy file")
    return path


def check_nominal(spec: str, scene_name: str | None) -> None:
    """Fail early (ValueError) when ``spec`` cannot be built for the scene: unknown name, missing or foreign file."""
    path = policy_file(spec, scene_name)
    if path is not None:
        read_policy_file(path)
    elif _is_vint(spec) and not Path(spec.removeprefix("vint:")).is_file():
        raise ValueError(f"nominal {spec!r}: no such ViNT model file")


def load_nominal(spec: str, world=None):
    """Build the nominal policy named by ``spec`` (see the module docstring).

    Args:
        spec: the policy's name or path.
        world: the ``world.World`` it will drive, if known: it supplies the robot limits, the scene
            (the expert's map, the file a bare 'il'/'rl' resolves to, ViNT's goal images), the camera
            and the physics steps per control step (an RL policy holds its command in physics steps).
            Without it: default limits, scenes loaded by the trial's scene name.

    Raises ValueError for an unknown name or a missing or foreign file.
    """
    limits = world.config.limits if world is not None else RobotLimits()
    if spec == "expert":
        from teacher_drake.nominal.expert import ExpertPolicy

        return ExpertPolicy(limits=limits, scene=world.scene if world is not None else None)
    if spec == "forward":
        from teacher_drake.nominal.base import ForwardPolicy

        return ForwardPolicy(limits=limits)
    if spec == "random":
        from teacher_drake.nominal.base import RandomPolicy

        return RandomPolicy(limits=limits)
    if _is_vint(spec):
        from teacher_drake.nominal.vint import SceneGoalRenderer, VintPolicy

        renderer = SceneGoalRenderer(world.scene, world.folder, world.camera) if world is not None else SceneGoalRenderer()
        return VintPolicy(spec.removeprefix("vint:"), renderer, limits=limits)
    path = policy_file(spec, world.scene.name if world is not None else None)
    record = read_policy_file(path)
    if record["kind"] == "il":
        from teacher_drake.nominal.il import ILPolicy

        return ILPolicy.from_record(record, str(path), limits)
    from teacher_drake.nominal.rl import RLPolicy

    return RLPolicy.from_record(record, str(path), world.config if world is not None else None)
