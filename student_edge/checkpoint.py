"""Student checkpoint files: weights, the model config and the dataset facts a deployment needs.

One ``torch.save`` dict (loadable with ``weights_only=True``)::

    format            1
    model_config      StudentConfig.to_dict()
    state_dict        the StudentNet weights
    meta              dataset_config_hash, history_stride, control_period_s, a_min, a_max, omega_max,
                      fov_deg, image_height, image_width, package_version, trained, ... (``dataset_meta``)
    report            training report (held-out metrics, sizes, wall time), {} if none
    train_state       optimiser / epoch / RNG state for ``dcbf train --resume``; absent in shipped files

Shipped students live in ``student_edge/pretrained/{scene}.pt`` and load by the spec ``student:SCENE``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from student_edge.model import StudentConfig, StudentNet
from teacher_drake.provenance import package_version

FORMAT = 1
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
"""Where the shipped students live: {scene}.pt and {scene}.json."""
META_KEYS = (
    "dataset_config_hash",
    "history_stride",
    "control_period_s",
    "a_min",
    "a_max",
    "omega_max",
    "fov_deg",
    "image_height",
    "image_width",
)
"""Deployment facts every checkpoint's meta carries (besides model_config, package_version, trained, report)."""


def dataset_meta_of(dataset_json: dict[str, Any], *, config_hash: str | None = None) -> dict[str, Any]:
    """The deployment facts of a dataset (its ``dataset.json`` dict) under ``META_KEYS``."""
    missing = [k for k in ("history_stride", "control_period_s", "a_min", "a_max", "omega_max", "fov_deg", "image_height", "image_width") if k not in dataset_json]
    if missing:
        raise ValueError(f"dataset.json lacks {missing}: re-collect the dataset with this version of dcbf")
    meta = {k: dataset_json[k] for k in META_KEYS if k in dataset_json}
    meta["dataset_config_hash"] = config_hash if config_hash is not None else dataset_json.get("config_hash", "")
    return meta


def save_checkpoint(
    path: str | Path,
    net: StudentNet,
    *,
    model_config: StudentConfig,
    dataset_meta: dict[str, Any],
    train_state: dict[str, Any] | None = None,
    report: dict[str, Any] | None = None,
) -> Path:
    """Write a checkpoint atomically (a crash never leaves half a file); returns the path.

    Args:
        net: the student; its weights are stored.
        model_config: the architecture ``net`` was built with.
        dataset_meta: deployment facts (``META_KEYS``; extra keys such as ``dataset_config_hashes`` are kept).
        train_state: optimiser and progress state for resuming; None for a deployable file.
        report: training report (held-out metrics etc.).
    """
    missing = [k for k in META_KEYS if k not in dataset_meta]
    if missing:
        raise ValueError(f"dataset_meta lacks {missing} (build it with dataset_meta_of)")
    if model_config != net.config:
        raise ValueError(f"model_config {model_config} differs from the net's {net.config}")
    meta = dict(dataset_meta)
    meta.update(model_config=model_config.to_dict(), package_version=package_version(), trained=report is not None or bool(meta.get("trained")))
    record: dict[str, Any] = {
        "format": FORMAT,
        "model_config": model_config.to_dict(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
        "meta": meta,
        "report": report or {},
    }
    if train_state is not None:
        record["train_state"] = train_state
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(record, tmp)
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The raw checkpoint dict; ValueError for a missing or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such student checkpoint")
    try:
        record = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a truncated or foreign file: torch raises several kinds
        raise ValueError(f"{path}: not a student checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT or "state_dict" not in record:
        raise ValueError(f"{path}: not a student checkpoint of format {FORMAT}")
    return record


def resolve_spec(spec: str | Path) -> Path:
    """A checkpoint path, or 'student:SCENE' -> student_edge/pretrained/SCENE.pt."""
    text = str(spec)
    if text.startswith("student:"):
        scene = text.split(":", 1)[1]
        path = PRETRAINED_DIR / f"{scene}.pt"
        if not path.is_file():
            shipped = sorted(p.stem for p in PRETRAINED_DIR.glob("*.pt"))
            raise ValueError(f"no shipped student for scene {scene!r} (shipped: {', '.join(shipped) or 'none'}); pass a checkpoint path instead")
        return path
    return Path(text)


def load_student(spec: str | Path) -> tuple[StudentNet, dict[str, Any]]:
    """(StudentNet in eval mode, meta) from a checkpoint path or 'student:SCENE'.

    meta: model_config (dict), dataset_config_hash, history_stride, control_period_s, a_min, a_max,
    omega_max, fov_deg, image_height, image_width, package_version, trained (bool), report (dict).
    """
    path = resolve_spec(spec)
    record = read_checkpoint(path)
    config = StudentConfig.from_dict(record["model_config"])
    net = StudentNet(config)
    net.load_state_dict(record["state_dict"])
    meta = dict(record["meta"])
    meta["model_config"] = config.to_dict()
    meta["report"] = record.get("report", {})
    meta.setdefault("trained", bool(meta["report"]))
    return net.eval(), meta


def default_meta(config: StudentConfig = StudentConfig()) -> dict[str, Any]:
    """Deployment facts of an untrained student (``--untrained``): the default world's stride, period and camera."""
    from teacher_drake.observation import HistoryConfig
    from teacher_drake.cbf.teacher import TeacherConfig

    history = HistoryConfig()
    return {
        "dataset_config_hash": "",
        "history_stride": history.stride_steps,
        "control_period_s": history.control_period_s,
        "a_min": config.a_min,
        "a_max": config.a_max,
        "omega_max": config.omega_max,
        "fov_deg": float(torch.rad2deg(torch.tensor(TeacherConfig().fov_rad, dtype=torch.float64))),
        "image_height": config.image_height,
        "image_width": config.image_width,
        "model_config": config.to_dict(),
        "package_version": package_version(),
        "trained": False,
        "report": {},
    }
