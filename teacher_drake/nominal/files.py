"""Trained nominal policies as files: weights plus the config that made them, one torch file each.

A file is ``torch.save`` of a plain dict (loadable with ``weights_only=True``):
``format`` (``FORMAT``), ``kind`` ('il' or 'rl'), ``scene`` (the scene it was
trained in), ``config`` (the training config as a plain dict, so a run can be
repeated), ``image_shape`` ((H, W) of the camera frames it expects, px) and
``weights`` (a torch ``state_dict``), and ``training`` (a plain dict of what
the run measured, e.g. RL's validation history and the step it kept, ``wall_s`` when
``dcbf train-nominal`` trained it, ``package_version``; may be empty). An RL file's
``weights`` hold the SAC actor and its features extractor (``actor_weights``);
older RL files with the whole SB3 policy (critics too) load as well.

Shipped policies: ``PRETRAINED_DIR`` (``teacher_drake/nominal/pretrained/``) holds one
file per (kind, built-in scene), ``{kind}-{scene}.pt``, and ``manifest.json``:

    {"format": MANIFEST_FORMAT,
     "files": {"il-lobby.pt": {"kind", "scene", "format", "sha256", "bytes",
                               "training": {"budget", "budget_unit", "seed", "validation",
                                            "kept_step", "wall_s", "package_version", "command"}}}}

``shipped_file`` hands out a shipped file only when its bytes hash to the manifest's
sha256 and the manifest's format is the one this package reads; ``ship_policy_file``
(``dcbf train-nominal ... --ship``) writes a file and its manifest entry.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from teacher_drake.provenance import file_sha256, package_version

FORMAT = "dcbf-nominal-2"
"""Format 2 added ``training`` and made RL actions speed references. Format-1 IL files still load
(with an empty ``training``); format-1 RL files are refused, since their actions meant accelerations."""
_FORMAT_1 = "dcbf-nominal-1"
KINDS = ("il", "rl")
DEFAULT_DIR = Path("runs/nominal")
"""Where ``dcbf train-nominal`` writes by default and where a bare kind name is looked up (relative to the working directory)."""
PRETRAINED_DIR = Path(__file__).parent / "pretrained"
"""The policies shipped with the package, with their ``MANIFEST``."""
MANIFEST = "manifest.json"
MANIFEST_FORMAT = "dcbf-pretrained-1"
BUDGET_UNITS = {"il": "expert episodes (each DAgger round half as many)", "rl": "agent steps at 5 Hz"}


def default_path(kind: str, scene: str) -> Path:
    """``runs/nominal/{kind}-{scene}.pt``: the file a bare name ('il', 'rl') resolves to for a scene."""
    if kind not in KINDS:
        raise ValueError(f"unknown trained policy kind {kind!r} (known: {', '.join(KINDS)})")
    return DEFAULT_DIR / f"{kind}-{Path(scene).name}.pt"


def save_policy_file(
    path: str | Path, *, kind: str, scene: str, config: dict[str, Any], image_shape: tuple[int, int], weights: dict, training: dict[str, Any] | None = None
) -> Path:
    """Write a trained policy; returns the path (parent folders are created). ``training``: plain values only."""
    import torch

    if kind not in KINDS:
        raise ValueError(f"unknown trained policy kind {kind!r} (known: {', '.join(KINDS)})")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {"format": FORMAT, "kind": kind, "scene": scene, "config": config, "image_shape": list(image_shape), "weights": weights}
    record["training"] = {"package_version": package_version(), **(training or {})}
    torch.save(record, path)
    return path


def update_training(path: str | Path, **values: Any) -> Path:
    """Add plain ``values`` to the ``training`` entry of the policy file at ``path`` (rewritten in place)."""
    import torch

    record = read_policy_file(path)
    record["training"] = {**record["training"], **values}
    torch.save(record, path)
    return Path(path)


ACTOR_PREFIX = "actor."
"""Keys of the SAC actor (its features extractor included) in the SB3 policy's ``state_dict``."""


def actor_weights(state_dict: dict) -> dict:
    """The part of an SB3 SAC policy's ``state_dict`` the deterministic policy needs: the actor and its features extractor.

    The critics and target critics (about three quarters of the tensors) only serve training;
    a policy file holds this part alone. Older files with the whole policy load too.
    """
    return {key: value for key, value in state_dict.items() if key.startswith(ACTOR_PREFIX)}


def read_policy_file(path: str | Path) -> dict[str, Any]:
    """Read a file written by ``save_policy_file``; ValueError when it is missing or of another format."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such policy file")
    try:
        record = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch.load raises anything from RuntimeError to struct.error on a foreign file
        raise ValueError(f"{path}: not a trained nominal policy file ({err.__class__.__name__})") from None
    if not isinstance(record, dict) or record.get("format") not in (FORMAT, _FORMAT_1) or record.get("kind") not in KINDS:
        raise ValueError(f"{path}: not a {FORMAT} policy file")
    if record["format"] == _FORMAT_1:
        if record["kind"] == "rl":
            raise ValueError(f"{path}: an RL policy of format {_FORMAT_1}, whose actions were accelerations; retrain it: dcbf train-nominal rl --scene S")
        record = {**record, "format": FORMAT, "training": {}}
    return record


def _directory(directory: str | Path | None) -> Path:
    return Path(directory) if directory is not None else PRETRAINED_DIR


def read_manifest(directory: str | Path | None = None) -> dict[str, Any]:
    """The manifest of the shipped policies in ``directory`` (default ``PRETRAINED_DIR``).

    No manifest there: no shipped policies (an empty ``files``). ValueError for a manifest that is
    not JSON or not of ``MANIFEST_FORMAT``.
    """
    path = _directory(directory) / MANIFEST
    if not path.is_file():
        return {"format": MANIFEST_FORMAT, "files": {}}
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a JSON manifest ({err}); reinstall the package") from None
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT or not isinstance(manifest.get("files"), dict):
        raise ValueError(f"{path}: not a {MANIFEST_FORMAT} manifest; reinstall the package")
    return manifest


def shipped_name(kind: str, scene: str) -> str:
    """``{kind}-{scene}.pt``: a shipped file's name in ``PRETRAINED_DIR`` and in the manifest."""
    return default_path(kind, scene).name


def shipped_file(kind: str, scene: str, directory: str | Path | None = None) -> Path | None:
    """The shipped policy of ``kind`` for the built-in ``scene``, checked against the manifest; None when none is shipped.

    ValueError (naming the file and the remedy) when the manifest lists the file but it is missing,
    its SHA-256 differs from the manifest's, or the manifest's format is not the one this package reads.
    """
    folder = _directory(directory)
    name = shipped_name(kind, scene)
    entry = read_manifest(folder)["files"].get(name)
    if entry is None:
        return None
    path = folder / name
    remedy = f"reinstall the package, or reship it: dcbf train-nominal {kind} --scene {scene} --ship-only"
    if not path.is_file():
        raise ValueError(f"{path}: listed in {folder / MANIFEST} but missing; {remedy}")
    if entry.get("format") != FORMAT:
        raise ValueError(f"{path}: the manifest records format {entry.get('format')!r}, this package reads {FORMAT!r}; {remedy}")
    digest = file_sha256(path)
    if digest != entry.get("sha256"):
        raise ValueError(f"{path}: SHA-256 {digest[:12]}... does not match the manifest's {str(entry.get('sha256'))[:12]}... (modified or corrupted); {remedy}")
    return path


def training_record(record: dict[str, Any], *, wall_s: float | None = None) -> dict[str, Any]:
    """The manifest's ``training`` entry of a policy record: budget, seed, validation history, kept step, wall time, version.

    ``wall_s`` (s) is used when the file has none (it was not trained by ``dcbf train-nominal``);
    ValueError when neither has it. IL keeps its last network, so its validation history is empty.
    """
    training, config = record["training"], record["config"]
    wall = training.get("wall_s", wall_s)
    if wall is None:
        raise ValueError("the policy file records no training wall time (it was not trained by `dcbf train-nominal`); give it with --wall-s")
    return {
        "budget": config["expert_episodes"] if record["kind"] == "il" else config["timesteps"],
        "budget_unit": BUDGET_UNITS[record["kind"]],
        "seed": config["seed"],
        "validation": list(training.get("validation", [])),
        "kept_step": training.get("step"),
        "wall_s": float(wall),
        "package_version": training.get("package_version", package_version()),
    }


def ship_policy_file(source: str | Path, directory: str | Path | None = None, *, wall_s: float | None = None, command: str | None = None) -> Path:
    """Copy the policy file ``source`` into ``directory`` (default ``PRETRAINED_DIR``) and record it in the manifest.

    An RL file is written with its actor and features extractor only (``actor_weights``). The
    entry holds the written file's SHA-256, size, format and ``training_record`` (``wall_s`` as
    there; ``command``: the command line that reproduces the run, when known). Returns the written path.
    ValueError for an unreadable source or one whose scene is not a built-in scene.
    """
    import torch

    from teacher_drake.world.scene import builtin_scenes

    record = read_policy_file(source)
    scene = record["scene"]
    if scene not in builtin_scenes():
        raise ValueError(f"{source}: trained for scene {scene!r}; only policies of the built-in scenes ({', '.join(builtin_scenes())}) are shipped")
    entry_training = {**training_record(record, wall_s=wall_s), "command": command}
    weights = record["weights"]
    if record["kind"] == "rl":
        weights = actor_weights(weights)
    folder = _directory(directory)
    folder.mkdir(parents=True, exist_ok=True)
    manifest = read_manifest(folder)
    name = shipped_name(record["kind"], scene)
    path = folder / name
    as_written = len(weights) == len(record["weights"]) and torch.load(source, map_location="cpu", weights_only=True)["format"] == FORMAT
    if not as_written:  # critics to drop, or a format-1 file to upgrade
        torch.save({**record, "weights": weights}, path)
    elif Path(source).resolve() != path.resolve():
        shutil.copyfile(source, path)  # the very bytes trained, so the hash also names that run's file
    manifest["files"][name] = {
        "kind": record["kind"],
        "scene": scene,
        "format": record["format"],
        "sha256": file_sha256(path),
        "bytes": path.stat().st_size,
        "training": entry_training,
    }
    manifest["files"] = dict(sorted(manifest["files"].items()))
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    return path
