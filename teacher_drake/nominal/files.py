"""Trained nominal policies as files: weights plus the config that made them, one torch file each.

A file is ``torch.save`` of a plain dict (loadable with ``weights_only=True``):
``format`` (``FORMAT``), ``kind`` ('il' or 'rl'), ``scene`` (the scene it was
trained in), ``config`` (the training config as a plain dict, so a run can be
repeated), ``image_shape`` ((H, W) of the camera frames it expects, px) and
``weights`` (a torch ``state_dict``), and ``training`` (a plain dict of what
the run measured, e.g. RL's validation history and the step it kept; may be empty).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

FORMAT = "dcbf-nominal-2"
"""Format 2 added ``training`` and made RL actions speed references. Format-1 IL files still load
(with an empty ``training``); format-1 RL files are refused, since their actions meant accelerations."""
_FORMAT_1 = "dcbf-nominal-1"
KINDS = ("il", "rl")
DEFAULT_DIR = Path("runs/nominal")
"""Where ``dcbf train-nominal`` writes by default and where a bare kind name is looked up (relative to the working directory)."""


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
    record["training"] = dict(training or {})
    torch.save(record, path)
    return path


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
