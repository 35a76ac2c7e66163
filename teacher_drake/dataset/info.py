"""Counts and label statistics of a dataset (``dcbf data info``), streamed chunk by chunk."""

from __future__ import annotations

from typing import Any

import numpy as np

from teacher_drake.dataset.store import AUG_CHUNK_ROWS, OUTCOMES, Dataset, episode_source_counts, iter_chunks
from teacher_drake.limits import STOPPED_SPEED_MPS


REST_RUN_STEPS = 30
"""Default cap on the total weight of one at-rest run, in steps (3 s at T = 0.1 s; ``TrainConfig.rest_run_steps``):
a step of a run of L > REST_RUN_STEPS consecutive at-rest steps weighs REST_RUN_STEPS / L."""


def rest_run_lengths(speed: np.ndarray, episode_ends: np.ndarray, threshold: float = STOPPED_SPEED_MPS) -> np.ndarray:
    """(P,) length, in steps, of the run of consecutive at-rest steps (speed < ``threshold`` m/s) each of P logged steps
    belongs to (0 for a step that moves); runs end at episode ends (``episode_ends``: (E,) exclusive row ends, last = P)."""
    speed = np.asarray(speed, dtype=np.float64).reshape(-1)
    ends = np.asarray(episode_ends, dtype=np.int64).reshape(-1)
    if ends.size and (ends[-1] != speed.size or np.any(np.diff(ends) < 0) or ends[0] < 0):
        raise ValueError(f"episode_ends must rise to the step count {speed.size}, got ends up to {ends[-1] if ends.size else None}")
    still = speed < threshold
    start = np.zeros(speed.size, dtype=bool)  # a run starts at an at-rest step after a moving step or an episode start
    start[0:1] = True
    start[1:] = ~still[:-1]
    start[ends[:-1][ends[:-1] < speed.size]] = True
    start &= still
    run_id = np.cumsum(start) - 1
    lengths = np.bincount(run_id[still], minlength=int(start.sum()))
    out = np.zeros(speed.size, dtype=np.int64)
    out[still] = lengths[run_id[still]]
    return out


def dataset_info(ds: Dataset) -> dict[str, Any]:
    """The JSON of ``dcbf data info``.

    Keys: ``episodes`` (all rollout types), ``transitions``, ``samples`` (labelled feasible samples,
    augmentation included; equals ``feasible`` before it), ``feasible``, ``infeasible`` (logged steps
    whose QP was infeasible), ``intervention_rate`` (share of feasible logged steps whose label differs
    from u_nom), ``visible_rate`` (share of logged steps with the human visible at t), ``at_rest_rate``
    (share of logged steps with the robot at rest: speed below ``at_rest_speed_mps``, the dataset's own
    threshold or ``limits.STOPPED_SPEED_MPS`` for datasets older than it), ``at_rest_runs`` (runs of consecutive
    at-rest steps), ``at_rest_longest_run`` (steps), ``at_rest_weight`` (their total weight in steps when a run of
    L > ``REST_RUN_STEPS`` steps counts REST_RUN_STEPS, as training caps it) and ``at_rest_weight_share`` (that
    weight over the moving steps plus it; the student's per-state weights come on top), ``augmented``
    (states covered, samples stored, feasible, intervention rate, settings), ``per_source`` (one object
    per (nominal, rollout): episodes, transitions, outcomes, at_rest_rate), ``outcomes`` (all episodes), and the
    dataset's identity (folder, config_hash, schema_version, package_version, image size, stride).
    """
    threshold = float(ds.meta.get("at_rest_speed_mps", STOPPED_SPEED_MPS))
    moved = visible = 0
    still = np.zeros(ds.n_episodes, np.int64)
    """At-rest steps per episode."""
    speed = np.zeros(ds.n_transitions, np.float32)
    for start, block in iter_chunks(ds, ("feasible", "intervened", "visible", "speed")):
        speed[start:start + len(block["speed"])] = block["speed"]
        moved += int(np.count_nonzero(block["feasible"] & block["intervened"]))
        visible += int(np.count_nonzero(block["visible"]))
        rows = start + np.flatnonzero(block["speed"] < threshold)
        still += np.bincount(np.searchsorted(ds.episode_ends, rows, side="right"), minlength=ds.n_episodes)
    n, feasible = ds.n_transitions, ds.n_feasible
    runs = rest_run_lengths(speed, ds.episode_ends, threshold)
    run_weight = float(np.sum(np.where(runs > REST_RUN_STEPS, REST_RUN_STEPS / np.maximum(runs, 1), 1.0)[runs > 0]))
    n_runs = int(round(float(np.sum(1.0 / runs[runs > 0]))))  # each run of L steps adds L x 1/L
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
        "at_rest_runs": n_runs,
        "at_rest_longest_run": int(runs.max(initial=0)),
        "at_rest_weight": run_weight,
        "at_rest_weight_share": run_weight / (n - int(np.count_nonzero(runs)) + run_weight) if n else 0.0,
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
        f"at rest: {info['at_rest_runs']} runs, the longest {info['at_rest_longest_run']} steps; total weight {info['at_rest_weight']:.1f} steps "
        f"({100 * info['at_rest_weight_share']:.1f} % of all, runs capped at {REST_RUN_STEPS} steps)",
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
