"""Tiny synthetic datasets in the store layout whose labels depend on the image.

``write_blob_dataset``: brake when a red blob shows (a rule written into the labels, not the teacher's);
``write_wall_dataset``: a wall and a human drawn into the frames, labelled by the real teacher.

Every frame is grey noise; in some steps a red square appears at a random place. The
teacher rule written into the labels: when the blob is in frame t, u_safe = (a_min, omega)
(full braking, yaw rate kept), else u_safe = u. ``human_visible`` is "blob in the frame" per history
frame (so the visibility label is "blob in any of the three frames") and ``human_box`` the blob's square.
The rest of the privileged part is empty (no ray hits, no human), so the teacher's admissible set of such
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
    box = np.full((T, 1, 4), np.nan, dtype=np.float32)
    for e in range(n_episodes):
        # blobs come in runs of 6 frames on, 6 off (random phase), so that histories see them in several frames and
        # "in any of the three frames" (the visibility label) holds in 2/3 of the states, not in 7/8 as for coin flips
        on = (np.arange(steps) + rng.integers(0, 12)) % 12 < 6
        blob[e * steps : (e + 1) * steps] = on
    for t in np.flatnonzero(blob):
        r = rng.integers(0, height - 5)
        c = rng.integers(0, width - 5)
        frames[t, r : r + 5, c : c + 5] = (230, 20, 20)
        box[t, 0] = (c, c + 5, r, r + 5)
    history = _histories(n_episodes, steps)
    u_nom = np.stack([rng.uniform(A_MIN, A_MAX, T), rng.uniform(-OMEGA_MAX, OMEGA_MAX, T)], axis=1).astype(np.float32)
    u_safe = blob_rule(u_nom, blob)
    speed = rng.uniform(0.2, 0.8, T).astype(np.float32)  # the realisable box is the whole box here
    x = np.zeros((T, 4))
    x[:, 3] = speed

    aug_state = np.repeat(np.arange(T), n_aug)
    aug_u = np.stack([rng.uniform(A_MIN, A_MAX, aug_state.size), rng.uniform(-OMEGA_MAX, OMEGA_MAX, aug_state.size)], axis=1).astype(np.float32)
    aug_safe = blob_rule(aug_u, blob[aug_state])
    steps_all = {
        "frames": frames,
        "speed": speed,
        "u_nom": u_nom,
        "u_safe": u_safe,
        "u_exec": u_nom,
        "feasible": np.ones(T, dtype=bool),
        "intervened": np.abs(u_safe - u_nom).max(axis=1) > 1e-9,
        "visible": blob[history].any(axis=1),
        "x": x,
        "ray_ranges": np.full((T, N_RAYS), np.inf, dtype=np.float32),
        "human_track": np.tile(np.array([50.0, 0.0]), (T, 1, 4, 1)),  # the "human" the blob stands for, far away
        "human_visible": blob[history][:, None],
        "human_radius": np.full((T, 1), 0.3, dtype=np.float32),
        "human_box": box,
    }
    aug = {"aug/state": aug_state.astype(np.int64), "aug/u": aug_u, "aug/u_safe": aug_safe, "aug/feasible": np.ones(aug_state.size, dtype=bool),
           "aug/intervened": np.abs(aug_safe - aug_u).max(axis=1) > 1e-9, "aug/kind": np.zeros(aug_state.size, dtype=np.int8)}
    _write_store(root, steps_all, aug if n_aug else None, n_aug, history, n_episodes, steps, height, width, seed, nominals)
    return root


def _histories(n_episodes: int, steps: int) -> np.ndarray:
    history = np.zeros((n_episodes * steps, 3), dtype=np.int64)
    for e in range(n_episodes):
        start = e * steps
        k = np.arange(steps)
        history[start : start + steps] = start + np.stack([np.maximum(k - 2 * STRIDE, 0), np.maximum(k - STRIDE, 0), k], axis=1)
    return history


def _write_store(root: Path, steps_all: dict, aug: dict | None, n_aug: int, history: np.ndarray, n_episodes: int, steps: int,
                 height: int, width: int, seed: int, nominals: tuple[str, ...]) -> None:
    """Write the per-step arrays (and augmentation) through the store's own writer, ``steps`` rows per episode."""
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
    for e in range(n_episodes):
        sl = slice(e * steps, (e + 1) * steps)
        episode_steps = {k: v[sl] for k, v in steps_all.items()}
        episode_steps["history"] = history[sl] - e * steps
        writer.append_episode(EpisodeData(episode_steps, nominal=e % len(nominals), rollout=0, trial_seed=1_000_000 + seed * 1000 + e, trial_index=e, outcome=0))
    if aug is not None:
        writer.start_augmentation({"per_state": n_aug + 1})
        writer.append_augmentation(n_episodes * steps, aug)


def write_wall_dataset(root: str | Path, *, n_episodes: int = 10, steps: int = 24, height: int = 16, width: int = 32, n_aug: int = 3, seed: int = 0,
                       nominals: tuple[str, ...] = ("il", "expert")) -> Path:
    """A dataset labelled by the real teacher: a flat wall ahead and an approaching human, drawn into the frames.

    Per step: with probability 0.6 a wall at distance d in [0.3, 1.2] m fills every ray (range d / cos(bearing)) and a
    red band of height ~ (1.3 - d) fills the bottom of frame t; with probability 0.4 the human stands straight ahead
    at 0.6-2 m walking towards the robot at 0-1.5 m/s, a blue square in the frame; the robot (at the origin, heading
    +x) moves at v in [0, 1] m/s, at rest in a fifth of the steps. Labels, feasibility (about a fifth of the states
    is QP-infeasible) and the augmented samples come from ``Teacher`` (``TeacherConfig(n_rays=8)``); rollouts are
    nominal (u_exec = u_nom).
    """
    from teacher_drake.cbf.teacher import PrivilegedBatch, Teacher, TeacherConfig

    rng = np.random.default_rng(seed)
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    T = n_episodes * steps
    teacher = Teacher(TeacherConfig(n_rays=N_RAYS))
    bearings = teacher.config.ray_bearings()
    frames = rng.integers(90, 160, size=(T, height, width, 3), dtype=np.uint8)
    wall = rng.random(T) < 0.6
    d = rng.uniform(0.3, 1.2, T)
    ranges = np.where(wall[:, None], d[:, None] / np.cos(bearings)[None], np.inf)
    human = rng.random(T) < 0.4
    h_dist, h_speed = rng.uniform(0.6, 2.0, T), rng.uniform(0.0, 1.5, T)
    track = np.zeros((T, 1, 4, 2))
    for k in range(4):
        track[:, 0, k, 0] = np.where(human, h_dist + h_speed * teacher.config.control_period_s * STRIDE * (3 - k), 50.0)
    box = np.full((T, 1, 4), np.nan, dtype=np.float32)
    for t in range(T):
        if wall[t]:
            frames[t, height - max(1, int(round(height * (1.3 - d[t])))) :, :] = (230, 20, 20)
        if human[t]:
            size = max(2, int(round(8 / h_dist[t])))
            frames[t, 2 : 2 + size, width // 2 - size // 2 : width // 2 - size // 2 + size] = (20, 20, 230)
            box[t, 0] = (width // 2 - size // 2, width // 2 - size // 2 + size, 2, 2 + size)
    speed = np.where(rng.random(T) < 0.2, 0.0, rng.uniform(0.0, 1.0, T)).astype(np.float32)
    x = np.zeros((T, 4))
    x[:, 3] = speed
    visible = np.repeat(human[:, None], 3, axis=1)
    batch = PrivilegedBatch(x=x, ray_bearings=np.broadcast_to(bearings, (T, N_RAYS)), ray_ranges=ranges, human_track=track[:, 0], human_visible=visible,
                            stride_s=np.full(T, STRIDE * teacher.config.control_period_s), human_radius=np.full(T, 0.3))
    rows = teacher.constraints(batch)
    u_nom = np.stack([rng.uniform(A_MIN, A_MAX, T), rng.uniform(-OMEGA_MAX, OMEGA_MAX, T)], axis=1).astype(np.float32)
    logged = teacher.relabel(rows, u_nom.astype(np.float64)[:, None])
    aug_u = np.stack([rng.uniform(A_MIN, A_MAX, (T, n_aug)), rng.uniform(-OMEGA_MAX, OMEGA_MAX, (T, n_aug))], axis=2).astype(np.float32)
    aug_l = teacher.relabel(rows, aug_u.astype(np.float64))
    steps_all = {
        "frames": frames,
        "speed": speed,
        "u_nom": u_nom,
        "u_safe": logged.u_safe[:, 0].astype(np.float32),
        "u_exec": u_nom,
        "feasible": logged.feasible[:, 0],
        "intervened": logged.intervened[:, 0],
        "visible": human,
        "x": x,
        "ray_ranges": ranges.astype(np.float32),
        "human_track": track,
        "human_visible": visible[:, None],
        "human_radius": np.full((T, 1), 0.3, dtype=np.float32),
        "human_box": box,
    }
    aug = {"aug/state": np.repeat(np.arange(T), n_aug).astype(np.int64), "aug/u": aug_u.reshape(-1, 2), "aug/u_safe": aug_l.u_safe.reshape(-1, 2).astype(np.float32),
           "aug/feasible": aug_l.feasible.reshape(-1), "aug/intervened": aug_l.intervened.reshape(-1), "aug/kind": np.ones(T * n_aug, dtype=np.int8)}
    _write_store(root, steps_all, aug if n_aug else None, n_aug, _histories(n_episodes, steps), n_episodes, steps, height, width, seed, nominals)
    return root
