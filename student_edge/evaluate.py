"""Held-out evaluation of a filter against its teacher on dataset episodes (data + teacher + ``metrics``).

Three filters can be scored on the same held-out states, so a table compares them:

- ``student``: a ``StudentNet``;
- ``passthrough``: u_safe^ = u (no filter; the baseline any student must beat);
- ``teacher``: the teacher itself, relabelling each candidate from the dataset's privileged
  part through ``teacher_drake.cbf.teacher.Teacher``. Its errors against the stored labels are
  ~0 only when the teacher config matches the one that labelled the dataset, so this row is
  also a consistency check of the dataset.

Sample-level metrics use the dataset's teacher labels; the boundary agreement evaluates
the teacher's CBF rows (``Teacher.constraints``) on a grid over the action box.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from student_edge import metrics
from student_edge.data import StateBlock, load_states
from student_edge.labels import fallback_labels, teacher_of

FILTERS = ("student", "passthrough", "teacher")
IOU_WEIGHT = 0.1
"""Weight of (1 - boundary IoU) in the epoch selection score beside the logged commands' MSE (``selection_score``):
the MSE of a trained student is ~0.05-0.1, so an IoU gap of 0.05 counts as an MSE gap of 0.005."""
HOLD_WEIGHT = 0.05
"""Weight of the at-rest creep and yaw shares near an obstacle (``metrics.hold_still``) in the selection score: a
10-point drop in either counts as an MSE gap of 0.005, as an IoU gap of 0.05 does (the shipped lobby student
creeps in a third of those states, and an MSE average over every state cannot see it)."""


def selection_score(held_out: dict) -> float:
    """What the best epoch minimises: the mean squared error on the held-out logged commands (the only commands the
    closed loop asks about) + IOU_WEIGHT (1 - boundary IoU) + HOLD_WEIGHT (at-rest creep share + yaw share near an
    obstacle; 0 where no held-out state is at rest near one)."""
    iou = held_out.get("boundary_iou")
    hold = sum(held_out.get(k) or 0.0 for k in ("logged_rest_creep_share", "logged_rest_yaw_share"))
    return float(held_out["logged_mse"]) + IOU_WEIGHT * (1.0 - (iou if iou is not None else 0.0)) + HOLD_WEIGHT * hold


@dataclass(frozen=True)
class EvalConfig:
    """What the held-out evaluation computes."""

    eps: float = metrics.EPS
    """Intervention threshold on ||u_filtered - u||."""
    grid: int = 21
    """Boundary grid points per action axis."""
    boundary_states: int = 128
    """Held-out states (evenly spaced over the rows) scored on the grid."""
    chunk_states: int = 256
    """States read and scored at once."""
    vis_weight: float = 0.05
    """Weight of the visibility BCE in the reported loss."""


def _student_outputs(net, block: StateBlock, device: str) -> tuple[np.ndarray, np.ndarray]:
    with torch.no_grad():
        feats = net.encode(torch.from_numpy(block.frames).to(device))
        pos = torch.from_numpy(block.sample_state).to(device)
        speed = torch.from_numpy(block.speed).to(device)[:, None]
        u = net.act(feats[pos], speed[pos], torch.from_numpy(block.u).to(device))
        logits = net.visibility_logit(feats)
    return u.cpu().numpy(), logits.cpu().numpy()


def _student_logged(net, block: StateBlock, u_logged: np.ndarray, device: str) -> np.ndarray:
    """(B, 2) the student's output for each state's logged command."""
    with torch.no_grad():
        feats = net.encode(torch.from_numpy(block.frames).to(device))
        speed = torch.from_numpy(block.speed).to(device)[:, None]
        return net.act(feats, speed, torch.from_numpy(u_logged).to(device)).cpu().numpy()


def _logged_labels(ds, teacher, rows: np.ndarray, infeasible: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B, 2) logged commands, (B, 2) their labels (the fallback for an infeasible state), (B,) bool kept."""
    u = np.asarray(ds.read("u_nom", rows), dtype=np.float32)
    feasible = np.asarray(ds.read("feasible", rows), dtype=bool)
    label = np.asarray(ds.read("u_safe", rows), dtype=np.float32).copy()
    if infeasible == "drop":
        return u, label, feasible
    if not feasible.all():
        bad = np.flatnonzero(~feasible)
        label[bad] = fallback_labels(teacher, teacher.constraints(ds.privileged(rows[bad])), u[bad].astype(np.float64), np.zeros(bad.size, bool))
    return u, label, np.ones(rows.size, dtype=bool)


def _student_grid_untouched(net, block: StateBlock, grid: np.ndarray, eps: float, device: str) -> np.ndarray:
    with torch.no_grad():
        feats = net.encode(torch.from_numpy(block.frames).to(device))
        g = torch.from_numpy(grid.astype(np.float32)).to(device)[None]
        speed = torch.from_numpy(block.speed).to(device)[:, None, None]
        u = net.act(feats[:, None], speed, g)
    return metrics.moved(u.cpu().numpy(), grid[None], eps) == False  # noqa: E712 (elementwise)


def _teacher_grid_untouched(teacher, constraints, grid: np.ndarray, eps: float) -> np.ndarray:
    n = constraints.G.shape[0]
    res = teacher.relabel(constraints, np.broadcast_to(grid, (n,) + grid.shape).copy())
    return res.feasible & ~metrics.moved(np.where(res.feasible[..., None], res.u_safe, np.inf), grid[None], eps)


def teacher_admissible(constraints, grid: np.ndarray) -> np.ndarray:
    """(B, Q) bool: every CBF row holds at the grid command and it lies in the state's realisable box."""
    ok = metrics.admissible(constraints.G, constraints.b, constraints.valid, grid)
    lo = getattr(constraints, "u_min", None)
    if lo is not None:
        hi = constraints.u_max
        tol = 1e-9
        ok &= np.all((grid[None] >= lo[:, None, :] - tol) & (grid[None] <= hi[:, None, :] + tol), axis=2)
    return ok


def evaluate(
    datasets: Sequence,
    rows: Sequence[np.ndarray],
    *,
    filter_name: str = "student",
    net=None,
    config: EvalConfig = EvalConfig(),
    device: str = "cpu",
    infeasible: str = "fallback",
) -> dict:
    """Metrics of one filter on the given transition ``rows`` of each dataset (held-out episodes).

    Returns a flat dict: sample counts, ``loss`` (student only), intervention precision/recall, action
    errors (all samples: the logged and the stored augmented ones), the same on the logged commands alone
    (``logged_*``: the teacher's label, or for a QP-infeasible state its executed fallback; ``infeasible='drop'``
    leaves those states out), how the deployed command holds still near an obstacle on the logged commands
    (``logged_rest_*``, ``logged_slow_*``: ``metrics.hold_still``), visibility accuracy and its recall per band of the
    human's distance with the false-positive rate there (``visibility_recall_LO-HIm``, ``visibility_fpr_LO-HIm``,
    student only), boundary IoU.
    """
    if filter_name not in FILTERS:
        raise ValueError(f"unknown filter {filter_name!r} (choose from {', '.join(FILTERS)})")
    if filter_name == "student" and net is None:
        raise ValueError("evaluate(filter_name='student') needs net")
    if net is not None:
        net.eval()
    u_all, label_all, pred_all, logit_all, vis_all, dist_all = [], [], [], [], [], []
    logged_u, logged_label, logged_pred, logged_speed, logged_nearest = [], [], [], [], []
    t_adm, s_unt = [], []
    for d, (ds, ds_rows) in enumerate(zip(datasets, rows)):
        ds_rows = np.sort(np.asarray(ds_rows, dtype=np.int64))
        if ds_rows.size == 0:
            continue
        teacher = getattr(ds, "teacher", None) or teacher_of(ds)
        ahead = metrics.ahead_mask(np.asarray(ds.meta["ray_bearings"], dtype=np.float64))
        n_grid = min(config.boundary_states, ds_rows.size)
        grid_rows = set(ds_rows[np.linspace(0, ds_rows.size - 1, n_grid).round().astype(np.int64)].tolist()) if n_grid else set()
        for k in range(0, ds_rows.size, config.chunk_states):
            chunk = ds_rows[k : k + config.chunk_states]
            block = load_states(ds, chunk, augment=True, dataset_index=d)
            u_all.append(block.u)
            label_all.append(block.u_safe)
            vis_all.append(block.visible)
            dist_all.append(metrics.human_distance(ds.read("x", chunk), ds.read("human_track", chunk)))
            constraints = teacher.constraints(ds.privileged(chunk)) if filter_name == "teacher" else None
            if filter_name == "student":
                pred, logits = _student_outputs(net, block, device)
                logit_all.append(logits)
            elif filter_name == "passthrough":
                pred = block.u.copy()
            else:
                res = teacher.relabel(constraints, block.u.astype(np.float64), state_index=block.sample_state)
                pred = np.where(res.feasible[:, None], res.u_safe, np.asarray(teacher.config.u_min)[None]).astype(np.float32)
            pred_all.append(pred)
            lu, ll, keep = _logged_labels(ds, teacher, chunk, infeasible)
            logged_u.append(lu[keep])
            logged_label.append(ll[keep])
            logged_speed.append(block.speed[keep])
            logged_nearest.append(metrics.nearest_ahead(ds.read("ray_ranges", chunk), ahead)[keep])
            if filter_name == "student":
                logged_pred.append(_student_logged(net, block, lu, device)[keep])
            else:
                logged_pred.append((lu if filter_name == "passthrough" else ll)[keep])  # the teacher: its own label (and fallback)
            sel = np.flatnonzero(np.isin(chunk, list(grid_rows)))
            if sel.size:
                grid = metrics.action_grid(np.asarray(teacher.config.u_min), np.asarray(teacher.config.u_max), config.grid)
                sub = _subset_constraints(constraints, sel) if constraints is not None else teacher.constraints(ds.privileged(chunk[sel]))
                t_adm.append(teacher_admissible(sub, grid))
                if filter_name == "student":
                    s_unt.append(_student_grid_untouched(net, block.take(sel), grid, config.eps, device))
                elif filter_name == "passthrough":
                    s_unt.append(np.ones((sel.size, grid.shape[0]), dtype=bool))
                else:
                    s_unt.append(_teacher_grid_untouched(teacher, sub, grid, config.eps))
    if not u_all:
        raise ValueError("no held-out states to evaluate")
    u = np.concatenate(u_all)
    label = np.concatenate(label_all)
    pred = np.concatenate(pred_all)
    out = {"filter": filter_name, "states": int(sum(len(v) for v in vis_all))}
    out.update(metrics.intervention_metrics(u, label, pred, config.eps))
    logged = metrics.intervention_metrics(np.concatenate(logged_u), np.concatenate(logged_label), np.concatenate(logged_pred), config.eps)
    out.update({f"logged_{k}": v for k, v in logged.items()})
    hold = metrics.hold_still(np.concatenate(logged_speed), np.concatenate(logged_nearest), np.concatenate(logged_label), np.concatenate(logged_pred))
    out.update({f"logged_{k}": v for k, v in hold.items()})
    if logit_all:
        logits = np.concatenate(logit_all)
        visible = np.concatenate(vis_all)
        out.update(metrics.visibility_accuracy(logits, visible))
        for band, row in metrics.visibility_by_distance(logits, visible, np.concatenate(dist_all)).items():
            out[f"visibility_recall_{band}m"] = row["recall"]
            out[f"visibility_fpr_{band}m"] = row["false_positive_rate"]
        bce = float(torch.nn.functional.binary_cross_entropy_with_logits(torch.from_numpy(logits).double(), torch.from_numpy(visible).double()))
        out["loss"] = float(np.mean(np.sum((pred - label) ** 2, axis=1))) + config.vis_weight * bce
    if t_adm:
        out.update(metrics.boundary_agreement(np.concatenate(t_adm), np.concatenate(s_unt)))
    return out


def _subset_constraints(constraints, sel: np.ndarray):
    """The rows of states ``sel`` of a ``Constraints`` (a dataclass of (B, ...) arrays)."""
    from dataclasses import fields, replace

    return replace(constraints, **{f.name: getattr(constraints, f.name)[sel] for f in fields(constraints)})
