"""Distillation metrics: how close a student filter is to its teacher (pure numpy, no I/O).

All commands are (a m/s^2, omega rad/s). A filter *intervenes* on a candidate u when
it moves it by more than ``eps`` (Euclidean norm, default 0.05). Both action axes span
3 units over the default box (a in [-2, 1], omega in [-1.5, 1.5]), so the plain norm
weighs them equally per range.

- intervention precision / recall: of the samples the student moved, the share the
  teacher moved too / of the samples the teacher moved, the share the student moved;
- action error: mean ||u_student - u_teacher|| on teacher-intervened and on untouched
  samples separately (a filter that copies u_nom has error 0 on the untouched ones);
- visibility accuracy of the auxiliary head, and its recall per band of the human's distance
  (``visibility_by_distance``: a person 6 m away is 2.3 px wide at 80 x 40 px and 110 deg);
- boundary agreement: over a grid on the action box, per state, the IoU between the
  teacher's admissible set (every CBF row holds) and the set the student leaves untouched.

- holding still (``hold_still``): on states at rest (v < 0.05 m/s) with an obstacle ahead within 0.5 m, the
  share where the deployed a exceeds the label's by more than 0.01 m/s^2 (creep) and where the deployed yaw
  rate differs from the label's by more than 0.05 rad/s (yaw), with the means; on slow states (0.05-0.3 m/s)
  there, the braking error against the label.

A ratio whose denominator is empty is ``None`` (never NaN), with its count beside it.
"""

from __future__ import annotations

import numpy as np

from teacher_drake.limits import STOPPED_SPEED_MPS

EPS = 0.05
"""Intervention threshold on ||u_filtered - u||, in command units."""
ADMISSIBLE_TOL = 1e-6
"""A CBF row G u >= b holds when G u - b >= -ADMISSIBLE_TOL (1 + |b|), m/s^2 (the QP's own tolerance scale)."""


def moved(u_filtered: np.ndarray, u: np.ndarray, eps: float = EPS) -> np.ndarray:
    """(...) bool: ||u_filtered - u|| > eps."""
    return np.linalg.norm(np.asarray(u_filtered, dtype=np.float64) - np.asarray(u, dtype=np.float64), axis=-1) > eps


def _ratio(num: int, den: int) -> float | None:
    return float(num) / float(den) if den else None


def intervention_metrics(u: np.ndarray, u_teacher: np.ndarray, u_student: np.ndarray, eps: float = EPS) -> dict:
    """Precision, recall and the action errors of (P, 2) samples: candidates, teacher labels, student outputs."""
    u, u_teacher, u_student = (np.asarray(a, dtype=np.float64) for a in (u, u_teacher, u_student))
    if not (u.shape == u_teacher.shape == u_student.shape and u.ndim == 2 and u.shape[1] == 2):
        raise ValueError(f"need three (P, 2) arrays, got {u.shape}, {u_teacher.shape}, {u_student.shape}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(u_teacher)) and np.all(np.isfinite(u_student))):
        raise ValueError("intervention_metrics: non-finite commands (drop infeasible samples first)")
    teacher = moved(u_teacher, u, eps)
    student = moved(u_student, u, eps)
    error = np.linalg.norm(u_student - u_teacher, axis=1)
    both = int(np.sum(teacher & student))
    return {
        "samples": int(u.shape[0]),
        "teacher_interventions": int(teacher.sum()),
        "student_interventions": int(student.sum()),
        "precision": _ratio(both, int(student.sum())),
        "recall": _ratio(both, int(teacher.sum())),
        "action_error": float(error.mean()) if error.size else None,
        "action_error_intervened": float(error[teacher].mean()) if teacher.any() else None,
        "action_error_untouched": float(error[~teacher].mean()) if (~teacher).any() else None,
        "mse": float(np.mean(error**2)) if error.size else None,
    }


def visibility_accuracy(logits: np.ndarray, visible: np.ndarray) -> dict:
    """Accuracy of logit > 0 against the label, and the majority-class rate it must beat."""
    logits = np.asarray(logits, dtype=np.float64).reshape(-1)
    visible = np.asarray(visible, dtype=bool).reshape(-1)
    if logits.shape != visible.shape:
        raise ValueError(f"logits {logits.shape} and labels {visible.shape} differ in length")
    if logits.size == 0:
        return {"visibility_accuracy": None, "visibility_majority": None, "visibility_states": 0}
    majority = max(visible.mean(), 1.0 - visible.mean())
    return {
        "visibility_accuracy": float(np.mean((logits > 0.0) == visible)),
        "visibility_majority": float(majority),
        "visibility_states": int(logits.size),
    }


VISIBILITY_BANDS_M = (0.0, 1.5, 2.5, 3.5, 4.5, 6.0, 8.0)
"""Edges of the distance bands of ``visibility_by_distance``, m (the last band is everything beyond 8 m)."""


def human_distance(x: np.ndarray, human_track: np.ndarray) -> np.ndarray:
    """(N,) distance from the robot (x (N, 4): px, py, psi, v; m) to the human at frame t, m.

    ``human_track`` (N, n_humans, 4, 2) is the store's world-frame track, its last entry at t; the nearest human counts.
    """
    rel = np.asarray(human_track, dtype=np.float64)[:, :, -1, :] - np.asarray(x, dtype=np.float64)[:, None, :2]
    return np.linalg.norm(rel, axis=-1).min(axis=1)


def _distance_bands(distance: np.ndarray, bands: tuple[float, ...]):
    """(name, mask) per band of ``distance`` (m): ``"lo-hi"`` holds lo <= distance < hi, ``">last"`` the rest beyond the
    last edge; non-finite distances (no human) fall in none."""
    edges = list(bands) + [np.inf]
    for lo, hi in zip(edges[:-1], edges[1:]):
        yield (f">{lo:g}" if hi == np.inf else f"{lo:g}-{hi:g}"), np.isfinite(distance) & (distance >= lo) & (distance < hi)


def visibility_by_distance(logits: np.ndarray, visible: np.ndarray, distance_m: np.ndarray, bands: tuple[float, ...] = VISIBILITY_BANDS_M) -> dict:
    """Recall of the visibility head (logit > 0) per band of the human's distance, and the false-positive rate per band.

    Band ``"lo-hi"`` holds the states with lo <= distance < hi, m; ``">last"`` those beyond the last edge. Per band:
    ``visible`` (labelled visible), ``recall`` (of those, the share with logit > 0; None without any), ``unseen`` and
    ``false_positive_rate`` (labelled not visible, predicted visible). Non-finite distances (no human) are left out.
    """
    logits = np.asarray(logits, dtype=np.float64).reshape(-1)
    visible = np.asarray(visible, dtype=bool).reshape(-1)
    distance = np.asarray(distance_m, dtype=np.float64).reshape(-1)
    if not (logits.shape == visible.shape == distance.shape):
        raise ValueError(f"logits {logits.shape}, labels {visible.shape} and distances {distance.shape} differ in length")
    said = logits > 0.0
    out = {}
    for name, inside in _distance_bands(distance, bands):
        pos, neg = inside & visible, inside & ~visible
        out[name] = {"visible": int(pos.sum()), "recall": _ratio(int((said & pos).sum()), int(pos.sum())),
                     "unseen": int(neg.sum()), "false_positive_rate": _ratio(int((said & neg).sum()), int(neg.sum()))}
    return out


def visibility_by_sighting(logits: np.ndarray, visible: np.ndarray, distance_m: np.ndarray, seen_frames: np.ndarray,
                           bands: tuple[float, ...] = VISIBILITY_BANDS_M) -> dict:
    """Recall per distance band (as ``visibility_by_distance``) of the states labelled visible, split by how the human was
    seen: ``steady`` (in all three history frames t-2D, t-D, t) and ``transient`` (in one or two: entering or leaving
    the view, or occluded in between). ``seen_frames`` (N, 3) bool is the store's ``human_visible`` of the nearest human.

    Per band: ``visible``, ``recall`` (all visible states), ``steady_share`` (of them, seen in all three),
    ``steady_recall``, ``transient_recall`` and ``transient_miss_share`` (of the misses, the transient ones); None
    where a set is empty.
    """
    logits = np.asarray(logits, dtype=np.float64).reshape(-1)
    visible = np.asarray(visible, dtype=bool).reshape(-1)
    seen = np.asarray(seen_frames, dtype=bool)
    if seen.shape != (visible.size, 3):
        raise ValueError(f"seen_frames must be (N, 3) for N = {visible.size} states, got {seen.shape}")
    distance = np.asarray(distance_m, dtype=np.float64).reshape(-1)
    if not (logits.shape == visible.shape == distance.shape):
        raise ValueError(f"logits {logits.shape}, labels {visible.shape} and distances {distance.shape} differ in length")
    steady, missed = seen.all(axis=1), logits <= 0.0
    out = {}
    for name, inside in _distance_bands(distance, bands):
        pos = visible & inside
        n, n_steady, n_missed = int(pos.sum()), int((pos & steady).sum()), int((pos & missed).sum())
        out[name] = {"visible": n, "recall": _ratio(n - n_missed, n), "steady_share": _ratio(n_steady, n),
                     "steady_recall": _ratio(int((pos & steady & ~missed).sum()), n_steady),
                     "transient_recall": _ratio(int((pos & ~steady & ~missed).sum()), n - n_steady),
                     "transient_miss_share": _ratio(int((pos & ~steady & missed).sum()), n_missed)}
    return out


def action_grid(u_min: np.ndarray, u_max: np.ndarray, n: int = 21) -> np.ndarray:
    """(n*n, 2) grid over the box [u_min, u_max] (a varies slowest), corners included."""
    if n < 2:
        raise ValueError(f"the grid needs n >= 2 points per axis, got {n}")
    a = np.linspace(u_min[0], u_max[0], n)
    w = np.linspace(u_min[1], u_max[1], n)
    aa, ww = np.meshgrid(a, w, indexing="ij")
    return np.stack([aa.ravel(), ww.ravel()], axis=1)


def constraint_margin(G: np.ndarray, b: np.ndarray, valid: np.ndarray, u: np.ndarray) -> np.ndarray:
    """min over valid rows of G_i u - b_i = min_i (Lf h_i + Lg h_i u + alpha h_i), m/s^2.

    Args:
        G: (B, M, 2), b: (B, M), valid: (B, M) bool, the rows of B states (``Teacher.constraints``).
        u: (B, Q, 2) commands per state, or (Q, 2) shared by every state.
    Returns:
        (B, Q); +inf where a state has no valid row.
    """
    G = np.asarray(G, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    slack = _row_values(G, u) - np.asarray(b, dtype=np.float64)[:, :, None]
    slack = np.where(np.asarray(valid, dtype=bool)[:, :, None], slack, np.inf)
    return slack.min(axis=1) if slack.shape[1] else np.full((G.shape[0], u.shape[-2]), np.inf)


def admissible(G: np.ndarray, b: np.ndarray, valid: np.ndarray, u: np.ndarray, tol: float = ADMISSIBLE_TOL) -> np.ndarray:
    """(B, Q) bool: every valid CBF row holds at u (to the QP's relative tolerance)."""
    G = np.asarray(G, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    bound = b - tol * (1.0 + np.abs(np.where(np.isfinite(b), b, 0.0)))
    bound = np.where(np.asarray(valid, dtype=bool), bound, -np.inf)  # an invalid row holds everywhere
    return np.all(_row_values(G, u) >= bound[:, :, None], axis=1)


def _row_values(G: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(B, M, Q) G_i u for (B, M, 2) rows and (B, Q, 2) or shared (Q, 2) commands.

    Written out over the two action components: numpy's einsum over a contraction of length 2 ran 4x slower
    (51 against 13 ms for 64 states, 60 rows and the 441-point grid), the largest numpy cost of a training batch.
    """
    u = u[None] if u.ndim == 2 else u
    return G[:, :, 0, None] * u[:, None, :, 0] + G[:, :, 1, None] * u[:, None, :, 1]


def iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(B,) IoU of two (B, Q) boolean sets per row; 1 where both are empty (they agree)."""
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    inter = np.sum(a & b, axis=-1)
    union = np.sum(a | b, axis=-1)
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


def boundary_agreement(teacher_admissible: np.ndarray, student_untouched: np.ndarray) -> dict:
    """Mean, median and 10th percentile of the per-state IoU of (B, Q) boolean grids."""
    values = iou(teacher_admissible, student_untouched)
    if values.size == 0:
        return {"boundary_iou": None, "boundary_iou_median": None, "boundary_iou_p10": None, "boundary_states": 0}
    return {
        "boundary_iou": float(values.mean()),
        "boundary_iou_median": float(np.median(values)),
        "boundary_iou_p10": float(np.percentile(values, 10)),
        "boundary_states": int(values.size),
    }


AHEAD_RAD = np.deg2rad(20.0)
"""Ahead: ray bearings within this angle of the heading, rad."""
HOLD_RANGE = 0.5
"""An obstacle is near when a ray ahead hits within this range of the robot's centre, m (0.25 m beyond its disc)."""
REST_SPEED = STOPPED_SPEED_MPS
"""At rest below this speed, m/s (``teacher_drake.limits.STOPPED_SPEED_MPS``)."""
SLOW_SPEED = 0.3
"""Slow: at or above ``REST_SPEED`` and at most this speed, m/s."""
CREEP_A = 0.01
"""The deployed a creeps when it exceeds the label's a by more than this, m/s^2."""
YAW_OMEGA = 0.05
"""The deployed yaw rate errs when |omega - omega_label| exceeds this, rad/s."""


def nearest_ahead(ray_ranges: np.ndarray, ahead: np.ndarray) -> np.ndarray:
    """(B,) range of the nearest hit among the bearings ``ahead`` (N,) bool of (B, N) ray ranges, m (inf: none)."""
    ray_ranges = np.asarray(ray_ranges, dtype=np.float64)
    ahead = np.asarray(ahead, dtype=bool)
    if ray_ranges.ndim != 2 or ahead.shape != ray_ranges.shape[1:]:
        raise ValueError(f"need (B, N) ray ranges and an (N,) bearing mask, got {ray_ranges.shape} and {ahead.shape}")
    hits = ray_ranges[:, ahead]
    return np.min(np.where(np.isfinite(hits), hits, np.inf), axis=1, initial=np.inf)


def ahead_mask(bearings: np.ndarray, within: float = AHEAD_RAD) -> np.ndarray:
    """(N,) bool: the ray bearings (rad, relative to the heading) within ``within`` rad of it."""
    return np.abs(np.asarray(bearings, dtype=np.float64)) <= within


HOLD_STILL_KEYS = ("rest_near_states", "rest_creep_share", "rest_yaw_share", "rest_a_deployed", "rest_a_label", "rest_yaw_deployed",
                   "rest_yaw_label", "slow_near_states", "slow_brake_error", "slow_brake_abs_error")
"""The keys of ``hold_still``, in order."""


def hold_still_states(speed: np.ndarray, nearest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rest, slow) bool masks of the states ``hold_still`` scores: near an obstacle (``nearest`` < HOLD_RANGE m) and at
    rest (``speed`` < REST_SPEED m/s) / slow (REST_SPEED <= speed <= SLOW_SPEED)."""
    near = np.asarray(nearest, dtype=np.float64) < HOLD_RANGE
    speed = np.asarray(speed, dtype=np.float64)
    return near & (speed < REST_SPEED), near & (speed >= REST_SPEED) & (speed <= SLOW_SPEED)


def hold_still(speed: np.ndarray, nearest: np.ndarray, u_label: np.ndarray, u_deployed: np.ndarray) -> dict:
    """How a filter holds still near an obstacle, on B logged states.

    Args:
        speed: (B,) m/s. nearest: (B,) range of the nearest hit ahead, m (``nearest_ahead``).
        u_label: (B, 2) the teacher's labels, u_deployed: (B, 2) the commands the filter deploys (a m/s^2, omega rad/s).
    Returns:
        ``rest_near_states`` (v < REST_SPEED, nearest < HOLD_RANGE) and there ``rest_creep_share`` (a - a_label > CREEP_A),
        ``rest_yaw_share`` (|omega - omega_label| > YAW_OMEGA), ``rest_a_deployed`` / ``rest_a_label`` (mean a, m/s^2),
        ``rest_yaw_deployed`` / ``rest_yaw_label`` (mean |omega|, rad/s); ``slow_near_states`` (REST_SPEED <= v <=
        SLOW_SPEED, nearest < HOLD_RANGE) and there ``slow_brake_error`` (mean a - a_label: > 0 brakes less than the
        label) and ``slow_brake_abs_error`` (mean |a - a_label|), m/s^2. None where a set is empty.
    """
    speed, nearest = np.asarray(speed, dtype=np.float64).reshape(-1), np.asarray(nearest, dtype=np.float64).reshape(-1)
    u_label, u_deployed = np.asarray(u_label, dtype=np.float64), np.asarray(u_deployed, dtype=np.float64)
    n = speed.size
    if nearest.shape != (n,) or u_label.shape != (n, 2) or u_deployed.shape != (n, 2):
        raise ValueError(f"hold_still needs (B,) speed and nearest, (B, 2) labels and commands; got {speed.shape}, {nearest.shape}, {u_label.shape}, {u_deployed.shape}")
    if not (np.all(np.isfinite(speed)) and np.all(np.isfinite(u_label)) and np.all(np.isfinite(u_deployed))) or np.any(np.isnan(nearest)):
        raise ValueError("hold_still: non-finite speed or commands, or NaN ranges (no hit is +inf)")
    rest, slow = hold_still_states(speed, nearest)
    da = u_deployed[:, 0] - u_label[:, 0]
    dw = np.abs(u_deployed[:, 1] - u_label[:, 1])

    def mean(x, where):
        return float(x[where].mean()) if where.any() else None

    return {
        "rest_near_states": int(rest.sum()),
        "rest_creep_share": mean((da > CREEP_A).astype(np.float64), rest),
        "rest_yaw_share": mean((dw > YAW_OMEGA).astype(np.float64), rest),
        "rest_a_deployed": mean(u_deployed[:, 0], rest),
        "rest_a_label": mean(u_label[:, 0], rest),
        "rest_yaw_deployed": mean(np.abs(u_deployed[:, 1]), rest),
        "rest_yaw_label": mean(np.abs(u_label[:, 1]), rest),
        "slow_near_states": int(slow.sum()),
        "slow_brake_error": mean(da, slow),
        "slow_brake_abs_error": mean(np.abs(da), slow),
    }
