"""What made a stage's output (``made_by`` in each stage's JSON): the stage's version, its settings and what made the
stage outputs it read.

A stage skips only when its output's ``made_by`` equals the one it would write now. So a changed setting, a newer stage
version or a recomputed earlier stage recomputes the stage and, through the ``made_by`` nested in theirs, every stage
after it: a rerun never mixes a new SfM model with the depth maps or obstacles of an old one.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path


def made_by(version: int, conf, inputs: dict[str, dict | Path | None], exclude: tuple[str, ...] = ()) -> dict:
    """The ``made_by`` record of a stage: ``version``, ``conf`` (a dataclass; less the fields in ``exclude``, which do
    not change the output) and, per named input, the ``made_by`` of the stage output at that path (:func:`of`) or the
    given dict (a video's identity)."""
    config = {k: v for k, v in json.loads(json.dumps(asdict(conf))).items() if k not in exclude}
    return {"stage_version": version, "config": config, **{name: value if isinstance(value, dict) or value is None else of(value) for name, value in inputs.items()}}


def of(path: Path) -> dict | None:
    """The ``made_by`` recorded in the stage output ``path`` (a JSON file); None when the file or the record is missing
    (an input made by hand, or by a version before records)."""
    path = Path(path)
    if not path.is_file():
        return None
    return json.loads(path.read_text()).get("made_by")


def video_identity(video: Path) -> dict:
    """What identifies a video among reruns: its file name and size in bytes."""
    video = Path(video)
    return {"name": video.name, "bytes": video.stat().st_size if video.is_file() else None}
