"""Distillation metrics: how close a student filter is to its teacher (pure numpy, no I/O).

All commands are (a m/s^2, omega rad/s). A filter *intervenes* on a candidate u when
it moves it by more than ``eps`` (Euclidean norm, default 0.05). Both action axes span
3 units over the default box (a in [-2, 1], omega in [-1.5, 1.5]), so the plain norm
weighs them equally per range.

- intervention precision / recall: of the samples the student moved, the share the
  teacher moved too / of the samples the teacher moved, the share the student moved;
- action error: mean ||u_student - u_teacher|| on teacher-intervened and on untouched
  samples separately (a filter that copies u_nom has error 0 on the untouched ones);
- visibility accuracy of the auxiliary head;
- boundary agreement: over a grid on the action box, per state, the IoU between the
  teacher's admissible set (every CBF row holds) and the set the student leaves untouched.

A ratio whose denominator is empty is ``None`` (never NaN), with its count beside it.
"""

from __future__ import annotations

import numpy as np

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
    if u.ndim == 2:
        u = np.broadcast_to(u, (G.shape[0],) + u.shape)
    slack = np.einsum("bmk,bqk->bqm", G, u) - np.asarray(b, dtype=np.float64)[:, None, :]
    slack = np.where(np.asarray(valid, dtype=bool)[:, None, :], slack, np.inf)
    return slack.min(axis=2) if slack.shape[2] else np.full(u.shape[:2], np.inf)


def admissible(G: np.ndarray, b: np.ndarray, valid: np.ndarray, u: np.ndarray, tol: float = ADMISSIBLE_TOL) -> np.ndarray:
    """(B, Q) bool: every valid CBF row holds at u (to the QP's relative tolerance)."""
    G = np.asarray(G, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    if u.ndim == 2:
        u = np.broadcast_to(u, (G.shape[0],) + u.shape)
    b = np.asarray(b, dtype=np.float64)
    slack = np.einsum("bmk,bqk->bqm", G, u) - b[:, None, :]
    ok = slack >= -tol * (1.0 + np.abs(np.where(np.isfinite(b), b, 0.0)))[:, None, :]
    return np.all(ok | ~np.asarray(valid, dtype=bool)[:, None, :], axis=2)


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
