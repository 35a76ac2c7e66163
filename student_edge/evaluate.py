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
from dataclasses import dataclass, replace

import numpy as np
import torch

from student_edge import metrics
from student_edge.data import StateBlock, frame_keys, load_states
from student_edge.labels import StateRows, fallback_labels, teacher_rows_for

FILTERS = ("student", "passthrough", "teacher")
IOU_WEIGHT = 0.1
"""Weight of (1 - boundary IoU) in the epoch selection score beside the logged commands' MSE (``selection_score``):
the MSE of a trained student is ~0.05-0.1, so an IoU gap of 0.05 counts as an MSE gap of 0.005."""
CREEP_WEIGHT = 0.5
"""Weight of the at-rest creep share near an obstacle (``metrics.hold_still``: the deployed a above the label's by
more than 0.01 m/s^2) in the selection score: a 10-point drop counts as an MSE gap of 0.05, about the whole spread of
the logged MSE between a run's epochs. Creep at rest is what puts a student into the wall in closed loop, and the
MSE cannot see it (issue 36): two epochs of one stride-4 lobby run, 4 and 6, creep in 10 % and 0.8 % of 773
held-out rest states and hit walls in 58 % and 5 % of 60 `forward` validation trials, while the MSE chose epoch 4
(0.078 against 0.102) at 0.05."""
YAW_WEIGHT = 0.05
"""Weight of the at-rest yaw share near an obstacle (|omega - omega_label| > 0.05 rad/s) in the selection score: a
10-point drop counts as an MSE gap of 0.005, as an IoU gap of 0.05 does."""


def selection_score(held_out: dict) -> float:
    """What the best epoch minimises: the mean squared error on the held-out logged commands (the only commands the
    closed loop asks about) + IOU_WEIGHT (1 - boundary IoU) + CREEP_WEIGHT at-rest creep share + YAW_WEIGHT at-rest
    yaw share near an obstacle (each 0 where no held-out state is at rest near one)."""
    iou = held_out.get("boundary_iou")
    creep, yaw = (held_out.get(k) or 0.0 for k in ("logged_rest_creep_share", "logged_rest_yaw_share"))
    return float(held_out["logged_mse"]) + IOU_WEIGHT * (1.0 - (iou if iou is not None else 0.0)) + CREEP_WEIGHT * creep + YAW_WEIGHT * yaw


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


@dataclass(frozen=True)
class _Rows:
    """The teacher's rows of B states under ``Constraints``' names (what ``Teacher.relabel``, ``fallback_labels`` and
    ``teacher_admissible`` read), from the cached ``labels.StateRows``."""

    G: np.ndarray
    """(B, M, 2)."""
    b: np.ndarray
    """(B, M), -inf where masked."""
    valid: np.ndarray
    """(B, M) bool."""
    u_min: np.ndarray
    """(B, 2) realisable box lower corner."""
    u_max: np.ndarray
    """(B, 2) upper corner."""

    @classmethod
    def of(cls, rows: StateRows) -> _Rows:
        return cls(rows.G, rows.b, np.isfinite(rows.b), rows.u_lo, rows.u_hi)

    def take(self, sel: np.ndarray) -> _Rows:
        """The rows of states ``sel``."""
        return _Rows(self.G[sel], self.b[sel], self.valid[sel], self.u_min[sel], self.u_max[sel])


@dataclass
class _Chunk:
    """Up to ``EvalConfig.chunk_states`` held-out states of one dataset and what scoring them needs besides the filter."""

    dataset: int
    rows: np.ndarray
    """(B,) sorted transition rows."""
    block: StateBlock
    """The states and their stored samples (frames dropped unless the ``HeldOut`` keeps them)."""
    frames: np.ndarray | None
    """uint8 (F, H, W, 3) the chunk's distinct frames (None: read again when scored)."""
    frame_index: np.ndarray
    """(B, 3) position in ``frames`` of each state's frames t-2D, t-D, t."""
    teacher_rows: _Rows
    distance: np.ndarray
    """(B,) the nearest human's distance, m."""
    logged_u: np.ndarray
    logged_label: np.ndarray
    keep: np.ndarray
    """(B,) bool: the state's logged command is scored (``infeasible='drop'`` leaves out infeasible states)."""
    nearest: np.ndarray
    """(B,) range of the nearest hit ahead, m."""
    grid_sel: np.ndarray
    """Positions of the chunk's boundary-grid states."""
    teacher_admissible: np.ndarray
    """(len(grid_sel), Q) bool the teacher's admissible grid at those states."""


class HeldOut:
    """Held-out states and every quantity of them that does not depend on the filter scored, computed once.

    The teacher's rows come from ``tables`` (the run's ``labels.TeacherRows``, one per dataset; computed here when
    None), so a training run asks ``Teacher.constraints`` once per held-out state, however many epochs score them and
    whichever filter is scored. ``keep_frames`` keeps the distinct frames in memory (the fixed per-epoch subsample);
    otherwise ``score`` reads them again (the full set, scored once).
    """

    def __init__(self, datasets: Sequence, rows: Sequence[np.ndarray], config: EvalConfig = EvalConfig(), infeasible: str = "fallback",
                 *, tables: Sequence | None = None, keep_frames: bool = False):
        self.datasets, self.config, self.infeasible = list(datasets), config, infeasible
        self.rows = [np.sort(np.asarray(r, dtype=np.int64)) for r in rows]
        self.teachers: list = []
        self.chunks: list[_Chunk] = []
        for d, (ds, ds_rows) in enumerate(zip(self.datasets, self.rows)):
            table = tables[d] if tables is not None else teacher_rows_for(ds)
            self.teachers.append(table.teacher)
            if ds_rows.size == 0:
                continue
            ahead = metrics.ahead_mask(np.asarray(ds.meta["ray_bearings"], dtype=np.float64))
            n_grid = min(config.boundary_states, ds_rows.size)
            grid_rows = ds_rows[np.linspace(0, ds_rows.size - 1, n_grid).round().astype(np.int64)] if n_grid else ds_rows[:0]
            grid = self.grid(d)
            for k in range(0, ds_rows.size, config.chunk_states):
                chunk = ds_rows[k : k + config.chunk_states]
                block = load_states(ds, chunk, augment=True, dataset_index=d)
                keys = frame_keys(block)
                _, first, index = np.unique(keys.reshape(-1), return_index=True, return_inverse=True)
                frames = block.frames.reshape(-1, *block.frames.shape[2:])[first] if keep_frames else None
                teacher_rows = _Rows.of(table.get(chunk))
                lu, ll, keep = _logged_labels(ds, table.teacher, teacher_rows, chunk, infeasible)
                sel = np.flatnonzero(np.isin(chunk, grid_rows))
                self.chunks.append(_Chunk(
                    d, chunk, replace(block, frames=block.frames[:0]), frames, index.reshape(keys.shape), teacher_rows,
                    metrics.human_distance(ds.read("x", chunk), ds.read("human_track", chunk)), lu, ll, keep,
                    metrics.nearest_ahead(ds.read("ray_ranges", chunk), ahead), sel, teacher_admissible(teacher_rows.take(sel), grid),
                ))

    @property
    def n_states(self) -> int:
        return int(sum(r.size for r in self.rows))

    def grid(self, d: int) -> np.ndarray:
        """(Q, 2) the boundary grid over dataset ``d``'s teacher's static box."""
        cfg = self.teachers[d].config
        return metrics.action_grid(np.asarray(cfg.u_min), np.asarray(cfg.u_max), self.config.grid)

    def _features(self, net, c: _Chunk, device: str) -> torch.Tensor:
        """(B, 3 * feature_dim) each distinct frame of the chunk encoded once: the kept distinct frames, or the frames
        read again through ``StudentNet.encode_shared``."""
        if c.frames is None:
            frames = self.datasets[c.dataset].history_frames(c.rows)
            return net.encode_shared(torch.from_numpy(frames).to(device), torch.from_numpy(frame_keys(c.block)).to(device))
        feats = net.encoder(net.preprocess(torch.from_numpy(np.ascontiguousarray(c.frames)).to(device)))
        return feats[torch.from_numpy(c.frame_index.reshape(-1)).to(device)].reshape(len(c.rows), -1)

    def score(self, filter_name: str = "student", net=None, device: str = "cpu") -> dict:
        """The metrics of one filter on these states (the dict ``evaluate`` returns)."""
        if filter_name not in FILTERS:
            raise ValueError(f"unknown filter {filter_name!r} (choose from {', '.join(FILTERS)})")
        if filter_name == "student" and net is None:
            raise ValueError("evaluate(filter_name='student') needs net")
        if not self.chunks:
            raise ValueError("no held-out states to evaluate")
        if net is not None:
            net.eval()
        pred_all, logit_all, logged_pred, s_unt = [], [], [], []
        for c in self.chunks:
            b = c.block
            if filter_name == "student":
                with torch.no_grad():
                    feats = self._features(net, c, device)
                    speed = torch.from_numpy(b.speed).to(device)[:, None]
                    pos = torch.from_numpy(b.sample_state).to(device)
                    pred_all.append(net.act(feats[pos], speed[pos], torch.from_numpy(b.u).to(device)).cpu().numpy())
                    logit_all.append(net.visibility_logit(feats).cpu().numpy())
                    logged_pred.append(net.act(feats, speed, torch.from_numpy(c.logged_u).to(device)).cpu().numpy()[c.keep])
                    if c.grid_sel.size:
                        grid = self.grid(c.dataset)
                        sel = torch.from_numpy(c.grid_sel).to(device)
                        u = net.act(feats[sel][:, None], speed[sel][:, :, None], torch.from_numpy(grid.astype(np.float32)).to(device)[None])
                        s_unt.append(~metrics.moved(u.cpu().numpy(), grid[None], self.config.eps))
            elif filter_name == "passthrough":
                pred_all.append(b.u.copy())
                logged_pred.append(c.logged_u[c.keep])
                s_unt.append(np.ones((c.grid_sel.size, self.grid(c.dataset).shape[0]), dtype=bool))
            else:
                teacher = self.teachers[c.dataset]
                res = teacher.relabel(c.teacher_rows, b.u.astype(np.float64), state_index=b.sample_state)
                pred_all.append(np.where(res.feasible[:, None], res.u_safe, np.asarray(teacher.config.u_min)[None]).astype(np.float32))
                logged_pred.append(c.logged_label[c.keep])  # the teacher: its own label (and fallback)
                s_unt.append(_teacher_grid_untouched(teacher, c.teacher_rows.take(c.grid_sel), self.grid(c.dataset), self.config.eps))
        cat = lambda name: np.concatenate([getattr(c, name) for c in self.chunks])  # noqa: E731
        u, label = np.concatenate([c.block.u for c in self.chunks]), np.concatenate([c.block.u_safe for c in self.chunks])
        keep = cat("keep")
        pred = np.concatenate(pred_all)
        out = {"filter": filter_name, "states": self.n_states}
        out.update(metrics.intervention_metrics(u, label, pred, self.config.eps))
        logged_label = cat("logged_label")[keep]
        logged = metrics.intervention_metrics(cat("logged_u")[keep], logged_label, np.concatenate(logged_pred), self.config.eps)
        out.update({f"logged_{k}": v for k, v in logged.items()})
        speed = np.concatenate([c.block.speed for c in self.chunks])[keep]
        hold = metrics.hold_still(speed, cat("nearest")[keep], logged_label, np.concatenate(logged_pred))
        out.update({f"logged_{k}": v for k, v in hold.items()})
        if logit_all:
            logits = np.concatenate(logit_all)
            visible = np.concatenate([c.block.visible for c in self.chunks])
            out.update(metrics.visibility_accuracy(logits, visible))
            for band, row in metrics.visibility_by_distance(logits, visible, cat("distance")).items():
                out[f"visibility_recall_{band}m"] = row["recall"]
                out[f"visibility_fpr_{band}m"] = row["false_positive_rate"]
            bce = float(torch.nn.functional.binary_cross_entropy_with_logits(torch.from_numpy(logits).double(), torch.from_numpy(visible).double()))
            out["loss"] = float(np.mean(np.sum((pred - label) ** 2, axis=1))) + self.config.vis_weight * bce
        if any(c.grid_sel.size for c in self.chunks):
            out.update(metrics.boundary_agreement(cat("teacher_admissible"), np.concatenate(s_unt)))
        return out


def hold_still_rows(ds, rows: np.ndarray) -> np.ndarray:
    """The ``rows`` of dataset ``ds`` (sorted) that ``metrics.hold_still`` scores: logged speed at most
    ``metrics.SLOW_SPEED`` with the nearest hit ahead within ``metrics.HOLD_RANGE`` (at rest or slow near an obstacle).

    These states come in long runs of one episode (a robot sits in front of a wall for hundreds of steps), so a
    subsample drawn in short runs sees few of those episodes and its creep share swings with which ones: on the
    library's stride-4 run 1.4 % on the 4,104-state subsample against 5.1 % on all 52,946 held-out states, for the same
    weights. Training scores the hold-still metrics on all of them every epoch (``TrainConfig.hold_every_epoch``).
    """
    rows = np.sort(np.asarray(rows, dtype=np.int64))
    if rows.size == 0:
        return rows
    ahead = metrics.ahead_mask(np.asarray(ds.meta["ray_bearings"], dtype=np.float64))
    rest, slow = metrics.hold_still_states(ds.read("speed", rows), metrics.nearest_ahead(ds.read("ray_ranges", rows), ahead))
    return rows[rest | slow]


def with_hold_still(scored: dict, hold: dict) -> dict:
    """``scored`` with its hold-still metrics (``metrics.HOLD_STILL_KEYS``, as ``logged_*``) replaced by those of ``hold``
    (the same filter scored on ``hold_still_rows``: every state they count), and ``hold_states`` = its state count."""
    keys = [f"logged_{k}" for k in metrics.HOLD_STILL_KEYS]
    return {**scored, **{k: hold[k] for k in keys}, "hold_states": hold["states"]}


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
    student only), boundary IoU. To score several filters or epochs on the same states, build a ``HeldOut`` once and
    call its ``score``.
    """
    if filter_name not in FILTERS:
        raise ValueError(f"unknown filter {filter_name!r} (choose from {', '.join(FILTERS)})")
    if filter_name == "student" and net is None:
        raise ValueError("evaluate(filter_name='student') needs net")
    return HeldOut(datasets, rows, config, infeasible).score(filter_name, net, device)


def _logged_labels(ds, teacher, teacher_rows: _Rows, rows: np.ndarray, infeasible: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B, 2) logged commands, (B, 2) their labels (the fallback for an infeasible state), (B,) bool kept."""
    u = np.asarray(ds.read("u_nom", rows), dtype=np.float32)
    feasible = np.asarray(ds.read("feasible", rows), dtype=bool)
    label = np.asarray(ds.read("u_safe", rows), dtype=np.float32).copy()
    if infeasible == "drop":
        return u, label, feasible
    if not feasible.all():
        bad = np.flatnonzero(~feasible)
        label[bad] = fallback_labels(teacher, teacher_rows.take(bad), u[bad].astype(np.float64), np.zeros(bad.size, bool))
    return u, label, np.ones(rows.size, dtype=bool)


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

