"""The held-out report of a student checkpoint on a dataset (``dcbf student report``), beside its baselines."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from student_edge.data import split_episodes
from student_edge.evaluate import EvalConfig, evaluate


def held_out_rows(meta: dict, ds) -> tuple[np.ndarray, str]:
    """(rows, how): the episodes the checkpoint's training held out of ``ds`` when it trained on it, else all."""
    hashes = meta.get("dataset_config_hashes") or [meta.get("dataset_config_hash")]
    train_config = meta.get("report", {}).get("train_config")

    def split_of(d: int) -> list[int]:  # the split is a function of each episode's trial (data.split_episodes)
        # students trained before issue 23's fix seeded dataset d with split_seed + 1000 d (its place in the list)
        offset = 0 if meta.get("split_by_trial") else 1000 * d
        return split_episodes(ds.episodes, float(train_config["val_fraction"]), int(train_config["split_seed"]) + offset)[1]

    recollected = _same_folder(ds.folder, meta.get("datasets") or []) if train_config else None
    if ds.config_hash in hashes and (meta.get("val_episodes") or train_config):
        d = hashes.index(ds.config_hash)
        val = [e for e in meta["val_episodes"][d] if e < ds.n_episodes] if meta.get("val_episodes") else split_of(d)
        how = f"the {len(val)} episodes its training held out"
    elif recollected is not None:
        # collected again since (another config hash): the episodes on the trials its training held out are
        # still ones it never saw
        val = split_of(recollected)
        how = f"the {len(val)} episodes on the trials its training held out (the dataset was collected again since it trained)"
    else:
        val = list(range(ds.n_episodes))
        how = f"all {len(val)} episodes (the student was not trained on this dataset)"
    if not val:
        raise ValueError(f"no held-out episode of {getattr(ds, 'folder', 'the dataset')} to evaluate on")
    rows = np.concatenate([np.arange(ds.episode_slice(e).start, ds.episode_slice(e).stop) for e in val])
    return rows, how


def _same_folder(folder, paths) -> int | None:
    """Index of ``folder`` among the training dataset ``paths`` (resolved), None if absent."""
    target = Path(folder).resolve()
    for d, path in enumerate(paths):
        if Path(path).resolve() == target:
            return d
    return None


def held_out_report(spec: str, dataset: str, *, filters: Sequence[str] = ("student", "passthrough", "teacher"), boundary_states: int = 128, grid: int = 21) -> list[dict]:
    """One metrics dict per filter on the held-out states of ``dataset`` (see ``evaluate.evaluate``)."""
    from teacher_drake.dataset.store import open_dataset

    from student_edge.checkpoint import load_student

    net, meta = load_student(spec)
    ds = open_dataset(dataset)
    if tuple(ds.image_shape) != (meta["image_height"], meta["image_width"]):
        raise ValueError(f"{dataset} has {ds.image_shape[0]}x{ds.image_shape[1]} px frames, the student reads {meta['image_height']}x{meta['image_width']}")
    if ds.history_stride != meta["history_stride"]:
        raise ValueError(f"{dataset} has history stride {ds.history_stride}, the student was trained with {meta['history_stride']}")
    rows, how = held_out_rows(meta, ds)
    config = EvalConfig(boundary_states=boundary_states, grid=grid)
    out = []
    for name in filters:
        result = evaluate([ds], [rows], filter_name=name, net=net if name == "student" else None, config=config)
        result["held_out"] = how
        out.append(result)
    return out


COLUMNS = (
    ("filter", "filter", "{}"),
    ("precision", "precision", "{:.3f}"),
    ("recall", "recall", "{:.3f}"),
    ("action_error_intervened", "err. intervened", "{:.3f}"),
    ("action_error_untouched", "err. untouched", "{:.3f}"),
    ("visibility_accuracy", "vis. acc.", "{:.3f}"),
    ("boundary_iou", "boundary IoU", "{:.3f}"),
    ("logged_rest_creep_share", "rest creep", "{:.3f}"),
    ("logged_rest_yaw_share", "rest yaw", "{:.3f}"),
    ("logged_rest_a_deployed", "rest a", "{:+.3f}"),
    ("logged_rest_a_label", "rest a label", "{:+.3f}"),
    ("logged_slow_brake_error", "slow brake err.", "{:+.3f}"),
)


def markdown(rows: Sequence[dict]) -> str:
    """A markdown table of ``held_out_report`` rows (n/a where a metric does not apply)."""
    head = "| " + " | ".join(c[1] for c in COLUMNS) + " |"
    rule = "|" + "|".join("---" if i == 0 else "---:" for i in range(len(COLUMNS))) + "|"
    lines = [head, rule]
    for r in rows:
        cells = ["n/a" if r.get(k) is None else fmt.format(r[k]) for k, _, fmt in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    if rows:
        lines.append(f"\n{rows[0]['states']} held-out states ({rows[0].get('held_out', '')}), {rows[0]['samples']} samples; eps = 0.05; errors are mean ||u - u_teacher||.")
        lines.append(f"Holding still, on the logged commands with an obstacle ahead within 0.5 m: {rows[0]['logged_rest_near_states']} states at rest "
                     f"(v < 0.05 m/s; creep: deployed a > label + 0.01 m/s^2, yaw: |omega - label| > 0.05 rad/s; a: mean deployed and labelled a, m/s^2) "
                     f"and {rows[0]['logged_slow_near_states']} slow ones (0.05-0.3 m/s; brake err.: mean deployed a - label, m/s^2, > 0 brakes less).")
    return "\n".join(lines)


def ship(run: str | Path, scene: str, dataset: str | Path, *, boundary_states: int = 128, folder: str | Path | None = None) -> tuple[Path, Path]:
    """Copy ``run/student.pt`` to ``folder/{scene}.pt`` (weights, config, meta, report) and write
    ``folder/{scene}.json``: the training report plus the held-out table (student, pass-through, teacher), and the run's
    learning curves to ``folder/{scene}.curves.csv`` (``curves.ship_curves``; named in the JSON as ``curves``).
    ``folder`` defaults to ``student_edge/pretrained`` (what ``student:SCENE`` loads)."""
    import json
    import shutil

    from student_edge.checkpoint import PRETRAINED_DIR, load_student
    from student_edge.curves import ship_curves

    source = Path(run) / "student.pt"
    _, meta = load_student(source)
    rows = held_out_report(str(source), str(dataset), boundary_states=boundary_states)
    folder = Path(folder) if folder is not None else PRETRAINED_DIR
    folder.mkdir(parents=True, exist_ok=True)
    pt = folder / f"{scene}.pt"
    shutil.copyfile(source, pt)
    report = {k: v for k, v in meta["report"].items() if k != "held_out"}
    summary = {
        "scene": scene,
        "model_config": meta["model_config"],
        "dataset_config_hash": meta["dataset_config_hash"],
        "file_bytes": pt.stat().st_size,
        **report,
        "held_out": {r["filter"]: r for r in rows},
    }
    curves = ship_curves(run, folder, scene)
    if curves is not None:
        summary["curves"] = curves.name
    js = folder / f"{scene}.json"
    js.write_text(json.dumps(summary, indent=1) + "\n")
    return pt, js
