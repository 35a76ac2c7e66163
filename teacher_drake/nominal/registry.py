"""Nominal policies by name or path, the one way evaluation, demos and benchmarks build them.

Specs:

- ``expert``: privileged planner + tracker (labels for IL; ignores the human);
- ``forward``: the hardware test's joystick (0.75 m/s straight ahead);
- ``random``: uniform random commands (the learnability baseline);
- ``il`` / ``rl``: the trained policy for the scene, the first of (``policy_file``)
  ``runs/nominal/{kind}-{scene}.pt`` (one the user trained, relative to the working
  directory) and, for a built-in scene, the policy shipped with the package
  (``files.shipped_file``, checked against its manifest);
- a path to a trained policy file (``dcbf train-nominal`` output; its kind is read from it);
- ``vint:PATH`` or a path ending in ``.onnx``: a ViNT-style model (TorchScript or ONNX, see ``vint``).

``nominal_provenance`` says which file a spec resolves to and its SHA-256, for result records.
"""

from __future__ import annotations

from pathlib import Path

from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.files import KINDS, default_path, read_policy_file, shipped_file
from teacher_drake.provenance import file_sha256

BUILTIN = ("expert", "forward", "random")


def _is_vint(spec: str) -> bool:
    return spec.startswith("vint:") or spec.endswith(".onnx")


def scene_identity(scene: str | Path) -> tuple[str, bool]:
    """(scene name, whether it is the package's built-in scene of that name) for a built-in name, scene folder or file.

    Resolved as ``world.World`` resolves it (``scene.load_scene``): a folder ``lobby/`` in the working
    directory is that folder, not the built-in lobby. A name that resolves to no scene (a scene's
    name from a trial record, its folder elsewhere) is taken as the name of a scene that is not built in.
    """
    from teacher_drake.world.scene import BUILTIN_DIR, SceneError, load_scene

    try:
        data, folder = load_scene(scene)
    except SceneError:
        return Path(scene).name, False
    return data.name, Path(folder).resolve() == (BUILTIN_DIR / data.name).resolve()


def _resolve(spec: str, scene_name: str | None, builtin: bool) -> tuple[Path, str] | None:
    """(file, source) for a trained-policy spec: source 'path', 'runs' or 'shipped'; None for built-in and ViNT specs."""
    if spec in BUILTIN or _is_vint(spec):
        return None
    if spec in KINDS:
        if scene_name is None:
            raise ValueError(f"nominal {spec!r}: a bare trained-policy name needs the scene it was trained for")
        path = default_path(spec, scene_name)
        if path.is_file():
            return path, "runs"
        shipped = shipped_file(spec, scene_name) if builtin else None
        if shipped is not None:
            return shipped, "shipped"
        where = "and the package ships none for it" if builtin else "(policies are shipped for the built-in scenes only)"
        raise ValueError(f"nominal {spec!r}: no {path} {where}; train it with `dcbf train-nominal {spec} --scene {scene_name}` or give a path")
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"unknown nominal policy {spec!r}: not one of {', '.join(BUILTIN + KINDS)}, 'vint:PATH' or an existing policy file")
    return path, "path"


def policy_file(spec: str, scene: str | Path | None) -> Path | None:
    """The trained-policy file ``spec`` names for ``scene`` (built-in name, folder or scene file); None for built-in and ViNT specs.

    A bare 'il'/'rl' resolves to ``runs/nominal/{kind}-{scene}.pt`` when it exists, else, for a
    built-in scene, to the shipped file. ValueError for an unknown name, a file that is not there,
    or a shipped file that fails its manifest check.
    """
    resolved = _lookup(spec, scene)
    return resolved[0] if resolved is not None else None


def _lookup(spec: str, scene: str | Path | None) -> tuple[Path, str] | None:
    """``_resolve`` for a scene given as a name, folder or file (read only when a bare kind needs it)."""
    if spec not in KINDS or scene is None:
        return _resolve(spec, None, False)
    return _resolve(spec, *scene_identity(scene))


def nominal_provenance(spec: str, scene: str | Path | None) -> dict[str, str] | None:
    """Which file ``spec`` runs for ``scene``: ``{"file", "sha256", "source"}``, None for file-less built-ins (expert, forward, random).

    ``source`` is 'path' (given explicitly), 'runs' (``runs/nominal/``, trained by the user) or
    'shipped' (the package's pretrained file); a ViNT model is 'path'. ValueError as ``policy_file``.
    """
    if _is_vint(spec):
        path, source = Path(spec.removeprefix("vint:")), "path"
        if not path.is_file():
            raise ValueError(f"nominal {spec!r}: no such ViNT model file")
    else:
        resolved = _lookup(spec, scene)
        if resolved is None:
            return None
        path, source = resolved
    return {"file": str(path), "sha256": file_sha256(path), "source": source}


def check_nominal(spec: str, scene: str | Path | None) -> None:
    """Fail early (ValueError) when ``spec`` cannot be built for the scene: unknown name, missing or foreign file."""
    path = policy_file(spec, scene)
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
    path, _ = _resolve(spec, *_world_identity(world))
    record = read_policy_file(path)
    if record["kind"] == "il":
        from teacher_drake.nominal.il import ILPolicy

        return ILPolicy.from_record(record, str(path), limits)
    from teacher_drake.nominal.rl import RLPolicy

    return RLPolicy.from_record(record, str(path), world.config if world is not None else None)


def _world_identity(world) -> tuple[str | None, bool]:
    """(scene name, built-in?) of the world's scene: built-in when its folder is the package's folder of that name."""
    if world is None:
        return None, False
    from teacher_drake.world.scene import BUILTIN_DIR

    return world.scene.name, Path(world.folder).resolve() == (BUILTIN_DIR / world.scene.name).resolve()
