"""A tiny synthetic dataset in the store layout whose label depends on the image: brake when a red blob shows.

Every frame is grey noise; in some steps a red square appears at a random place. The
teacher rule written into the labels: when the blob is in frame t, u_safe = (a_min, omega)
(full braking, yaw rate kept), else u_safe = u. ``visible`` is "blob in frame t". The
privileged part is empty (no ray hits, no human), so the teacher's admissible set of such
a state is the whole action box.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from student_edge.evaluate import EvalConfig

A_MIN, A_MAX, OMEGA_MAX = -2.0, 1.0, 1.5
N_RAYS = 8
STRIDE = 1
TINY_MODEL = {"width": 8, "hidden": 64, "vis_hidden": 32}
"""A student small enough to train in seconds on 16x32 frames."""

FAST_EVAL = EvalConfig(boundary_states=8, grid=9)
"""Held-out metrics with a small boundary grid."""

PUBLISHED = {"fresh_candidates": 0, "logged_share": 0.0, "decisive_weight": 1.0, "rest_weight": 1.0, "aux_weight": 0.0}
"""``TrainConfig`` fields that restore the published training (stored samples, every sample alike, no auxiliary targets)."""


def blob_rule(u: np.ndarray, blob: np.ndarray) -> np.ndarray:
    """Teacher label of candidates u (..., 2) with ``blob`` (...) bool: brake fully where the blob shows."""
    out = np.array(u, dtype=np.float32, copy=True)
    out[..., 0] = np.where(blob, A_MIN, out[..., 0])
    return out


def write_blob_dataset(
    root: str | Path,
    *,
    n_episodes: int = 8,
    steps: int = 24,
    height: int = 16,
    width: int = 32,
    n_aug: int = 3,
    seed: int = 0,
    nominals: tuple[str, ...] = ("il", "expert"),
) -> Path:
    """Write DIR (dataset.json, store.zarr) through the store's own writer; returns DIR."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    T = n_episodes * steps
    frames = rng.integers(90, 160, size=(T, height, width, 3), dtype=np.uint8)
    blob = np.zeros(T, dtype=bool)
    for e in range(n_episodes):
        # blobs come in runs so that histories see them in several frames
        on = rng.random(steps) < 0.5
        blob[e * steps : (e + 1) * steps] = on
    for t in np.flatnonzero(blob):
        r = rng.integers(0, height - 5)
        c = rng.integers(0, width - 5)
        frames[t, r : r + 5, c : c + 5] = (230, 20, 20)
    history = np.zeros((T, 3), dtype=np.int64)
    for e in range(n_episodes):
        start = e * steps
        k = np.arange(steps)
        history[start : start + steps] = start + np.stack([np.maximum(k - 2 * STRIDE, 0), np.maximum(k - STRIDE, 0), k], axis=1)
    u_nom = np.stack([rng.uniform(A_MIN, A_MAX, T), rng.uniform(-OMEGA_MAX, OMEGA_MAX, T)], axis=1).astype(np.float32)
    u_safe = blob_rule(u_nom, blob)
    speed = rng.uniform(0.2, 0.8, T).astype(np.float32)  # the realisable box is the whole box here
    x = np.zeros((T, 4))
    x[:, 3] = speed

    aug_state = np.repeat(np.arange(T), n_aug)
    aug_u = np.stack([rng.uniform(A_MIN, A_MAX, aug_state.size), rng.uniform(-OMEGA_MAX, OMEGA_MAX, aug_state.size)], axis=1).astype(np.float32)
    aug_safe = blob_rule(aug_u, blob[aug_state])

    from teacher_drake.config import to_dict
    from teacher_drake.dataset.store import DatasetWriter, EpisodeData
    from teacher_drake.cbf.teacher import TeacherConfig

    teacher = TeacherConfig(n_rays=N_RAYS)
    meta = {
        "package_version": "0.1.0",
        "config": {"collect": {"scene": "synthetic", "nominals": list(nominals), "rollouts": ["nominal"], "episodes": n_episodes, "seed": seed}, "teacher": to_dict(teacher)},
        "image_height": height,
        "image_width": width,
        "history_stride": STRIDE,
        "control_period_s": teacher.control_period_s,
        "a_min": A_MIN,
        "a_max": A_MAX,
        "omega_max": OMEGA_MAX,
        "v_max": 1.0,
        "fov_deg": 110.0,
        "n_rays": N_RAYS,
        "ray_bearings": teacher.ray_bearings().tolist(),
        "nominals": list(nominals),
        "rollouts": ["nominal", "teacher"],
        "outcomes": ["success", "S", "D", "TO"],
    }
    writer = DatasetWriter.open(root, meta)
    steps_all = {
        "frames": frames,
        "speed": speed,
        "u_nom": u_nom,
        "u_safe": u_safe,
        "u_exec": u_nom,
        "feasible": np.ones(T, dtype=bool),
        "intervened": np.abs(u_safe - u_nom).max(axis=1) > 1e-9,
        "visible": blob,
        "x": x,
        "ray_ranges": np.full((T, N_RAYS), np.inf, dtype=np.float32),
        "human_track": np.zeros((T, 1, 4, 2)),
        "human_visible": np.zeros((T, 1, 3), dtype=bool),
        "human_radius": np.full((T, 1), 0.3, dtype=np.float32),
    }
    for e in range(n_episodes):
        sl = slice(e * steps, (e + 1) * steps)
        episode_steps = {k: v[sl] for k, v in steps_all.items()}
        episode_steps["history"] = history[sl] - e * steps
        writer.append_episode(EpisodeData(episode_steps, nominal=e % len(nominals), rollout=0, trial_seed=1_000_000 + e, trial_index=e, outcome=0))
    if n_aug:
        writer.start_augmentation({"per_state": n_aug + 1})
        writer.append_augmentation(T, {
            "aug/state": aug_state.astype(np.int64),
            "aug/u": aug_u,
            "aug/u_safe": aug_safe,
            "aug/feasible": np.ones(aug_state.size, dtype=bool),
            "aug/intervened": np.abs(aug_safe - aug_u).max(axis=1) > 1e-9,
            "aug/kind": np.zeros(aug_state.size, dtype=np.int8),
        })
    return root
