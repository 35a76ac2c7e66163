"""Counts and label statistics of a dataset (``dcbf data info``), streamed chunk by chunk."""

from __future__ import annotations

from typing import Any

import numpy as np

from teacher_drake.dataset.store import AUG_CHUNK_ROWS, OUTCOMES, Dataset, episode_source_counts, iter_chunks
from teacher_drake.limits import STOPPED_SPEED_MPS


def dataset_info(ds: Dataset) -> dict[str, Any]:
    """The JSON of ``dcbf data info``.

    Keys: ``episodes`` (all rollout types), ``transitions``, ``samples`` (labelled feasible samples,
    augmentation included; equals ``feasible`` before it), ``feasible``, ``infeasible`` (logged steps
    whose QP was infeasible), ``intervention_rate`` (share of feasible logged steps whose label differs
    from u_nom), ``visible_rate`` (share of logged steps with the human visible at t), ``at_rest_rate``
    (share of logged steps with the robot at rest: speed below ``at_rest_speed_mps``, the dataset's own
    threshold or ``limits.STOPPED_SPEED_MPS`` for datasets older than it), ``augmented``
    (states covered, samples stored, feasible, intervention rate, settings), ``per_source`` (one object
    per (nominal, rollout): episodes, transitions, outcomes, at_rest_rate), ``outcomes`` (all episodes), and the
    dataset's identity (folder, config_hash, schema_version, package_version, image size, stride).
    """
    threshold = float(ds.meta.get("at_rest_speed_mps", STOPPED_SPEED_MPS))
    moved = visible = 0
    still = np.zeros(ds.n_episodes, np.int64)
    """At-rest steps per episode."""
    for start, block in iter_chunks(ds, ("feasible", "intervened", "visible", "speed")):
        moved += int(np.count_nonzero(block["feasible"] & block["intervened"]))
        visible += int(np.count_nonzero(block["visible"]))
        rows = start + np.flatnonzero(block["speed"] < threshold)
        still += np.bincount(np.searchsorted(ds.episode_ends, rows, side="right"), minlength=ds.n_episodes)
    n, feasible = ds.n_transitions, ds.n_feasible
    episodes = ds.episodes
    per_source = episode_source_counts(ds)
    for entry in per_source:
        mine = [ep for ep in episodes if (ep["nominal"], ep["rollout"]) == (entry["nominal"], entry["rollout"])]
        entry["outcomes"] = {o: [ep["outcome"] for ep in mine].count(o) for o in OUTCOMES}
        entry["at_rest_rate"] = int(sum(still[ep["index"]] for ep in mine)) / entry["transitions"] if entry["transitions"] else 0.0
    augmented: dict[str, Any] = {"states": ds.aug_states, "samples": ds.n_aug_samples, "feasible": ds.n_samples - feasible}
    if ds.n_aug_samples:
        aug_moved = 0
        for start in range(0, ds.n_aug_samples, AUG_CHUNK_ROWS):
            rows = slice(start, min(start + AUG_CHUNK_ROWS, ds.n_aug_samples))
            aug_moved += int(np.count_nonzero(ds.read_augmented("feasible", rows) & ds.read_augmented("intervened", rows)))
        augmented["intervention_rate"] = aug_moved / augmented["feasible"] if augmented["feasible"] else 0.0
        augmented["settings"] = ds.aug_settings
    all_outcomes = [ep["outcome"] for ep in episodes]
    return {
        "folder": str(ds.folder),
        "config_hash": ds.config_hash,
        "schema_version": ds.meta["schema_version"],
        "package_version": ds.meta["package_version"],
        "scene": ds.meta["config"].get("collect", {}).get("scene"),
        "image_shape": list(ds.image_shape),
        "history_stride": ds.history_stride,
        "episodes": ds.n_episodes,
        "transitions": n,
        "samples": ds.n_samples,
        "feasible": feasible,
        "infeasible": n - feasible,
        "intervention_rate": moved / feasible if feasible else 0.0,
        "visible_rate": visible / n if n else 0.0,
        "at_rest_rate": int(still.sum()) / n if n else 0.0,
        "augmented": augmented,
        "outcomes": {o: all_outcomes.count(o) for o in OUTCOMES},
        "per_source": per_source,
    }


def info_table(info: dict[str, Any]) -> str:
    """A short human-readable summary of ``dataset_info``."""
    lines = [
        f"{info['folder']}  scene {info['scene']}  config {info['config_hash'][:12]}  schema {info['schema_version']}",
        f"episodes {info['episodes']}  transitions {info['transitions']}  samples {info['samples']}  infeasible {info['infeasible']}",
        f"intervention rate {100 * info['intervention_rate']:.1f} %  human visible {100 * info['visible_rate']:.1f} %  "
        f"robot at rest {100 * info['at_rest_rate']:.1f} % of steps",
    ]
    aug = info["augmented"]
    if aug["samples"]:
        lines.append(
            f"augmented: {aug['states']} states, {aug['samples']} samples ({aug['feasible']} feasible, "
            f"{100 * aug['intervention_rate']:.1f} % intervened)"
        )
    lines.append("| nominal | rollout | episodes | transitions | at rest (% of steps) | success | S | D | TO | at_rest |")
    lines.append("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for s in info["per_source"]:
        o = s["outcomes"]
        lines.append(
            f"| {s['nominal']} | {s['rollout']} | {s['episodes']} | {s['transitions']} | {100 * s['at_rest_rate']:.1f} "
            f"| {o['success']} | {o['S']} | {o['D']} | {o['TO']} | {o['at_rest']} |"
        )
    return "\n".join(lines)
