"""Train the RGB-only student on teacher-labelled datasets (``dcbf train``), top to bottom.

1. Config: ``TrainConfig`` (one field per knob, with its unit).
2. Data: every dataset's episodes split into training and held-out episodes
   (``data.split_episodes``: whole episodes, per nominal/rollout group, seeded by the trial, so the
   split does not depend on the order the datasets are listed in), the training episodes optionally
   filtered by source and subsampled (``data_fraction``, for the data-size ablation; the held-out
   episodes stay the same). Batches hold runs of consecutive states (``run_states``), so states share
   frames and each distinct frame is encoded once.
3. Targets (``student_edge.labels``): the teacher's rows of every training state computed once and
   cached; the logged u_nom and ``fresh_candidates`` new candidates per state every epoch labelled by
   the batched QP (or the stored samples), infeasible states labelled with the teacher's fallback
   (``infeasible='drop'``: discarded), the admissible grid for the set loss, sample and state weights,
   the privileged auxiliary targets.
4. Model: ``StudentNet`` sized from the datasets (camera size, action box, period; ``model['head']``).
   Loss: sum_p w_p ||u^_p - u_safe_p||^2 / sum_p w_p (the logged command carries ``logged_share`` of its
   state's weight; decisive states ``decisive_weight``, states at rest ``rest_weight``) + vis_weight *
   BCE(c^, c) (0.05 as published; c: the human seen in any of the three frames, the rule the teacher keeps
   its row by) + set_weight * the set loss (safe-set head) + aux_weight * the auxiliary MSEs + image_weight *
   the image-column BCE (``labels.human_columns``; 0 by default). The mlp head fits its unclipped output,
   except on an axis where the label lies on the realisable box's edge (a = -v/T at rest): there its output
   clipped towards that edge, the command that deploys (``deployed_at_edge``); the safe-set head fits its exact
   projection (inside the box: what deploys). Long at-rest runs are capped in total weight (``rest_run_steps``).
   Both action axes span 3 units over the default box (a in [-2, 1] m/s^2, omega in [-1.5, 1.5]
   rad/s), so the unscaled squared error already weighs them equally per range. Adam, cosine
   learning-rate decay to 10 %.
5. Each epoch: held-out metrics (``evaluate.HeldOut``, built once per run) on a fixed seeded subsample of the
   held-out states (``val_subsample``, the same every epoch; the hold-still metrics on every held-out state at rest or
   slow near an obstacle, ``hold_every_epoch``), the learning-curve CSV (``metrics.csv``,
   ``student_edge.curves``) and TensorBoard (``tb/``) logs, ``last.pt`` (with the optimiser state, for ``--resume``;
   rewritten mid-epoch too, every ``checkpoint_s``, at a buffer boundary) and ``best.pt`` (lowest
   ``evaluate.selection_score``: the held-out logged commands' MSE, the boundary IoU and the at-rest creep and yaw
   shares near an obstacle, ``metrics.hold_still``). Training stops after ``patience`` epochs without a lower score
   (never before ``min_epochs``), or at ``epochs``. At the end the best weights are scored on every held-out state and saved as ``student.pt`` with
   the training report (``report.json`` too; ``stopped`` says why and when training ended).

Determinism: the split, the initial weights and the order of every epoch derive from the
seed (epoch order from (seed, epoch)), so a run resumed after epoch k, or mid-epoch from a buffer boundary, repeats
the run that was never stopped. Multi-process: under ``torchrun`` (``WORLD_SIZE`` > 1) each process takes
every WORLD_SIZE-th block of an epoch, gradients are averaged by DDP (gloo on CPU, NCCL on
CUDA), and rank 0 evaluates and writes.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from student_edge import data as sdata
from student_edge import metrics
from student_edge.checkpoint import dataset_meta_of, read_checkpoint, resolve_spec, save_checkpoint
from student_edge.curves import HELD_OUT_KEYS, CurveLog, best_epoch_check, read_rows
from student_edge.evaluate import EvalConfig, HeldOut, hold_still_rows, selection_score, with_hold_still
from student_edge import labels
from student_edge.model import SafeSet, StudentConfig, StudentNet
from student_edge.prefetch import Prefetch
from student_edge.safe_set import set_loss
from teacher_drake.dataset.info import REST_RUN_STEPS

_log = logging.getLogger("dcbf.train")


@dataclass(frozen=True)
class TrainConfig:
    """``dcbf train`` settings."""

    epochs: int = 10
    """Most passes over the training episodes (the budget; ``patience`` may stop the run before)."""
    patience: int = 2
    """Stop when ``evaluate.selection_score`` on the held-out subsample has not improved for this many epochs in a row;
    0 = train all ``epochs``."""
    min_epochs: int = 4
    """Epochs trained before ``patience`` may stop the run (the best epoch is still chosen over all of them): a student of
    one or two epochs brakes almost everywhere, so it creeps at rest in few states and its selection score can stay
    unbeaten for two noisy epochs (a stride-4 lobby run stopped after epoch 3 with epoch 1 as its best)."""
    val_subsample: int = 4096
    """Held-out states scored after every epoch: a fixed seeded subsample (``data.held_out_subsample``, by ``split_seed``,
    in runs of ``run_states``), the same every epoch; the best epoch's weights are scored on the full held-out set at
    the end. 0 = the full set every epoch."""
    hold_every_epoch: bool = True
    """With a subsample, score the hold-still metrics (``metrics.hold_still``: creep and yaw at rest, braking when slow,
    near an obstacle; in the selection score) every epoch on every held-out state they count
    (``evaluate.hold_still_rows``) instead of the subsample's few: those states sit in long runs of a few episodes, and
    the subsample's creep share can be a third of the full set's for the same weights."""
    full_every: int = 0
    """With a subsample, also score every held-out state after every ``full_every``-th epoch (0: only the best epoch, at
    the end). The rows (``row`` = 'full') go into the curves CSV beside the subsample's and ``report.json``
    ``best_epoch_check`` says whether the two sets choose the same epoch (``curves.best_epoch_check``); the choice
    itself stays on the subsample. Costs one full held-out pass per such epoch."""
    checkpoint_s: float = 120.0
    """Mid-epoch checkpoints: ``last.pt`` is rewritten at the first buffer boundary after this many seconds since the
    last one (with the optimiser, the epoch's position and partial sums, so ``--resume`` continues the epoch exactly);
    single process only."""
    batch_states: int = 64
    """States per batch (each with all of its samples)."""
    lr: float = 1e-3
    """Adam learning rate at the start; cosine decay to 10 % of it by the last epoch."""
    weight_decay: float = 0.0
    """Adam (decoupled, AdamW) weight decay."""
    vis_weight: float = 0.05
    """Weight of the visibility BCE in the loss (0.05 as published)."""
    val_fraction: float = 0.15
    """Share of each (nominal, rollout) group's episodes held out for validation."""
    split_seed: int = 0
    """Seed of the train/held-out split and of ``data_fraction`` (separate from ``seed`` so runs with
    different seeds are scored on the same held-out episodes)."""
    data_fraction: float = 1.0
    """Share of the training episodes used (nested subsets: the data-size ablation)."""
    sources: str = ""
    """Training episodes to keep, 'NOMINAL[:ROLLOUT],...' (per-nominal vs mixed ablation); '' = all."""
    augment: bool = True
    """Train on the augmented candidates too (False: the logged u_nom of each state only)."""
    seed: int = 0
    """Seed of the initial weights and the batch order."""
    block_rows: int = 128
    """Consecutive rows read at once from a store."""
    buffer_blocks: int = 8
    """Blocks whose states are shuffled together."""
    run_states: int = 16
    """States are shuffled in runs of this many consecutive ones, so the states of a batch share frames and each
    distinct frame is encoded once (``StudentNet.encode_shared``); 1 = single states (published)."""
    threads: int = 0
    """torch CPU threads (0: torch's default)."""
    compile: bool = False
    """Train through ``torch.compile`` of the frame encoder (inductor; dynamic shapes, since the count of distinct frames
    varies from batch to batch): fused kernels for the step's forward and backward, after a one-off compilation of
    about a minute. On CPU it needs a C++ compiler (g++ or clang++) on PATH. The held-out pass stays eager. Only the
    order of float sums changes, so a run may be resumed with it switched (``RESUMABLE_CHANGES``)."""
    frame_cache_mb: float = 8192.0
    """MiB of decoded frames held in memory (``data.frame_cache``: whole datasets, in order, while they fit): after the
    first read an epoch gathers its frames from RAM instead of decompressing the store again (270 k lobby frames at
    80 x 40 px: 2.5 GiB). 0 = every read from the store."""
    prefetch: int = 2
    """Batches made ahead on a background thread (frames read from the store, targets, tensors) while the step trains
    (``student_edge.prefetch``); 0 = each made in line before its step. The same batches and draws either way."""
    device: str = "cpu"
    """'cpu' or 'cuda'."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """Held-out metrics."""
    model: dict = field(default_factory=dict)
    """StudentConfig overrides (width, hidden, ...); the camera size and action box come from the data."""
    relabel: dict = field(default_factory=dict)
    """TeacherConfig overrides to relabel every dataset with before training (``dataset.relabel``), e.g.
    {'beta': 0.0} for the margin ablation's student; {} = the stored labels."""
    init: str = ""
    """Initial weights: a checkpoint path or 'student:SCENE' whose architecture matches (fine-tuning, DAgger
    rounds); '' = fresh weights from ``seed``."""
    fresh_candidates: int = 7
    """New candidate commands per state drawn every epoch (as ``dcbf augment`` draws them) and labelled with the
    batched QP on the state's cached teacher rows (``student_edge.labels``); 0 = the stored augmented samples
    and labels (published; the only choice for a dataset whose labels are not its teacher's)."""
    infeasible: str = "fallback"
    """'fallback': a QP-infeasible state is trained on, labelled with the teacher's executed fallback (and
    "nothing admissible" for the set loss); 'drop': such states carry no action or set target (published)."""
    logged_share: float = 0.5
    """Share of a state's action weight on its logged u_nom (the rest split over its other candidates): 0.5 =
    the logged command weighs as much as all the augmented ones together; 0 = every sample alike (published)."""
    decisive_weight: float = 4.0
    """Weight of a decisive state (moving and braking hard or near an obstacle ahead, or steered hard by the teacher:
    ``labels.state_weights``); 1 with ``rest_weight`` 1 = states weighed by frequency (published)."""
    rest_weight: float = 0.25
    """Weight of a state at rest (v < 0.05 m/s) that is not decisive."""
    rest_run_steps: int = REST_RUN_STEPS
    """Cap on an at-rest run's total weight, in states: a state of a run of L > this consecutive at-rest steps weighs
    this / L of its weight (30 = 3 s at T = 0.1 s, what collection's old at-rest ending kept); 0 = no cap."""
    edge_loss: bool = True
    """The mlp head's loss sees the deployed command where the label lies on the realisable box's edge
    (``deployed_at_edge``); False = the raw output everywhere, as before issue 36 (ablation)."""
    set_weight: float = 1.0
    """Weight of the safe-set head's set loss (mean BCE over the admissible grid, ``safe_set.set_loss``); 0 = the
    projection loss alone (ablation). Ignored by the mlp head."""
    set_grid: int = 21
    """Points per axis of the set loss's grid over the action box (the boundary-IoU grid)."""
    aux_weight: float = 0.5
    """Weight of the privileged auxiliary targets (log ray range per bearing, the human's position and velocity in
    the robot frame when visible; MSE each); 0 = no auxiliary heads (published)."""
    image_weight: float = 0.0
    """Weight of the image-space auxiliary target: BCE, per history frame and image column, of "the human's box
    covers this column", covered and free cells weighing half each (``labels.human_columns`` of the stored ``human_box``; needs datasets of schema version >= 2);
    0 = no image head."""

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_states", "block_rows", "buffer_blocks", "run_states"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not (math.isfinite(self.frame_cache_mb) and self.frame_cache_mb >= 0.0):
            raise ValueError(f"TrainConfig.frame_cache_mb must be a finite number >= 0 (0 = off), got {self.frame_cache_mb!r}")
        if not (isinstance(self.prefetch, int) and self.prefetch >= 0):
            raise ValueError(f"TrainConfig.prefetch must be an integer >= 0 (0 = in line), got {self.prefetch!r}")
        if self.patience < 0 or self.min_epochs < 0 or self.val_subsample < 0 or self.full_every < 0 or self.checkpoint_s < 0:
            raise ValueError(f"TrainConfig needs patience, min_epochs, val_subsample, full_every and checkpoint_s >= 0: {self}")
        if not (isinstance(self.rest_run_steps, int) and self.rest_run_steps >= 0):
            raise ValueError(f"TrainConfig.rest_run_steps must be an integer >= 0 (0 = no cap), got {self.rest_run_steps!r}")
        if not self.lr > 0.0 or self.weight_decay < 0.0 or self.vis_weight < 0.0:
            raise ValueError(f"TrainConfig needs lr > 0, weight_decay >= 0, vis_weight >= 0: {self}")
        if self.fresh_candidates < 0 or self.set_grid < 2 or not 0.0 <= self.logged_share < 1.0:
            raise ValueError(f"TrainConfig needs fresh_candidates >= 0, set_grid >= 2, 0 <= logged_share < 1: {self}")
        if min(self.decisive_weight, self.rest_weight) <= 0.0 or min(self.set_weight, self.aux_weight, self.image_weight) < 0.0:
            raise ValueError(f"TrainConfig needs decisive_weight, rest_weight > 0 and set_weight, aux_weight, image_weight >= 0: {self}")
        if self.infeasible not in ("fallback", "drop"):
            raise ValueError(f"--infeasible must be fallback or drop, got {self.infeasible!r}")
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"--device must be cpu or cuda, got {self.device!r}")
        fixed = {"image_height", "image_width", "a_min", "a_max", "omega_max", "v_max", "control_period_s", "aux_rays", "aux_human", "aux_image"}
        known = {f.name for f in fields(StudentConfig)} - fixed
        bad = sorted(set(self.model) - known)
        if bad:
            raise ValueError(f"model override(s) {bad} not allowed (choose from {', '.join(sorted(known))}; the camera size and box come from the dataset)")

    def patience_spent(self, without_gain: int, epochs_done: int) -> bool:
        """The stopping rule: ``patience`` (> 0) epochs in a row without a better score, ``min_epochs`` trained."""
        return 0 < self.patience <= without_gain and epochs_done >= self.min_epochs

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---------------------------------------------------------------- data


@dataclass
class Split:
    """Training and held-out episodes and rows of every dataset."""

    train_episodes: list[list[int]]
    val_episodes: list[list[int]]

    def rows(self, datasets, which: str) -> list[np.ndarray]:
        """Sorted transition rows of the 'train' or 'val' episodes of each dataset."""
        eps = self.train_episodes if which == "train" else self.val_episodes
        out = []
        for ds, episodes in zip(datasets, eps):
            parts = [np.arange(ds.episode_slice(e).start, ds.episode_slice(e).stop) for e in episodes]
            out.append(np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64))
        return out


def open_datasets(paths) -> list:
    """Open every dataset; they must agree on the camera size, history stride, period and action box."""
    from teacher_drake.dataset.store import open_dataset

    datasets = [open_dataset(p) for p in paths]
    if not datasets:
        raise ValueError("dcbf train needs at least one DATASET folder")
    keys = ("image_height", "image_width", "history_stride", "control_period_s", "a_min", "a_max", "omega_max", "v_max", "fov_deg")
    first = {k: datasets[0].meta.get(k) for k in keys}
    for path, ds in zip(paths[1:], datasets[1:]):
        other = {k: ds.meta.get(k) for k in keys}
        if other != first:
            diff = {k: (first[k], other[k]) for k in keys if first[k] != other[k]}
            raise ValueError(f"{path} differs from {paths[0]} in {diff}: train on datasets of one camera and robot")
    return datasets


def make_split(datasets, config: TrainConfig) -> Split:
    """Held-out episodes per dataset, then the source filter and ``data_fraction`` on the training ones."""
    select = sdata.SourceFilter.parse(config.sources)
    train_all, val_all = [], []
    for d, ds in enumerate(datasets):
        # One seed for every dataset: an episode's draw is keyed by its trial, so the split of a dataset does not
        # depend on where it stands in the list of datasets.
        train, val = sdata.split_episodes(ds.episodes, config.val_fraction, config.split_seed)
        by_index = {int(e["index"]): e for e in ds.episodes}
        train = [e for e in train if select.keeps(by_index[e])]
        if train and config.data_fraction < 1.0:
            train = sdata.subsample_episodes(train, config.data_fraction, config.split_seed)
        train_all.append(train)
        val_all.append(val)
    if not any(train_all):
        raise ValueError(f"--sources {config.sources!r} keeps no training episode (episodes have nominals {_nominals(datasets)})")
    return Split(train_all, val_all)


def _nominals(datasets) -> list[str]:
    return sorted({f"{e['nominal']}:{e['rollout']}" for ds in datasets for e in ds.episodes})


def student_config_for(datasets, overrides: dict, aux: bool = False, image: bool = False) -> StudentConfig:
    """The student's config: the camera size, box, speed and period of the data (and, with ``aux``, one log-range
    output per ray bearing and the human head; with ``image``, the image-column head), plus ``overrides``."""
    m = datasets[0].meta
    if aux:
        overrides = {**overrides, "aux_rays": int(m["n_rays"]), "aux_human": True}
    if image:
        old = [str(ds.folder) for ds in datasets if ds.schema_version < 2]
        if old:
            raise ValueError(f"image_weight > 0 needs the human's image box, which datasets of schema version 1 lack: {old}; collect them again")
        overrides = {**overrides, "aux_image": True}
    h, w = datasets[0].image_shape
    return StudentConfig(
        image_height=int(h),
        image_width=int(w),
        a_min=float(m["a_min"]),
        a_max=float(m["a_max"]),
        omega_max=float(m["omega_max"]),
        v_max=float(m["v_max"]),
        control_period_s=float(m["control_period_s"]),
        **overrides,
    )


# ---------------------------------------------------------------- model step


class TrainStep(torch.nn.Module):
    """One forward of a batch: each distinct frame encoded once, the action head on every sample (the safe-set head
    once per state, its projection per sample), the visibility and auxiliary heads per state (what DDP wraps)."""

    def __init__(self, net: StudentNet, compile: bool = False):
        super().__init__()
        self.net = net
        # not a submodule: the compiled wrapper shares net.encoder's parameters and must not enter the state dict
        object.__setattr__(self, "encoder", torch.compile(net.encoder, dynamic=True) if compile else net.encoder)

    def forward(self, frames, speed, u, sample_state, frame_key):
        feats = self.net.encode_shared(frames, frame_key, encoder=self.encoder)
        if self.net.config.head == "safe-set":
            pred = self.net.safe_set(feats, speed)
            per_sample = SafeSet(pred.normal[sample_state], pred.offset[sample_state], pred.omega_fallback[sample_state])
            u_out = self.net.project(per_sample, speed[sample_state], u)
        else:
            pred = None
            u_out = self.net.act(feats[sample_state], speed[sample_state], u, clip=False)
        return u_out, self.net.visibility_logit(feats), pred, self.net.aux_outputs(feats)


def loss_of(u_raw, u_safe, logits, visible, vis_weight: float):
    """(total, action MSE, BCE): mean over samples of ||u^ - u_safe||^2 + vis_weight * mean BCE over states (as published)."""
    action = ((u_raw - u_safe) ** 2).sum(dim=1).mean() if u_raw.shape[0] else u_raw.sum() * 0.0
    bce = F.binary_cross_entropy_with_logits(logits, visible)
    return action + vis_weight * bce, action, bce


EDGE_TOL = 1e-4
"""A label lies on an edge of the realisable box when within this of it (command units: m/s^2 or rad/s); the QP's
labels sit on it to ~1e-9, their float32 copies to ~1e-7."""


def deployed_at_edge(u_raw: torch.Tensor, u_label: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, tol: float = EDGE_TOL) -> torch.Tensor:
    """(P, 2) what the action loss compares with the label (P, 2): per axis, where the label lies on the lower edge of
    the realisable box [lo, hi] (P, 2) (a = -v/T at rest, a_min, -omega_max) the raw output clipped up to that edge,
    max(u_raw, lo); where it lies on the upper edge, min(u_raw, hi); the raw output elsewhere.

    The deployed graph clips the raw output to the box (``StudentNet.clip_to_box``). Where the label is on an edge,
    an output beyond it deploys as the label itself: it costs what its clipped command costs (0), an output inside
    costs its distance, so the fit no longer pays for noise that the clip removes and its deployed commands stop
    erring to the inside (at rest: creeping forward). Clipping only towards the label's edge keeps a gradient for an
    output beyond the opposite edge. Inside the box the raw output is fitted (it bounds the deployed error and keeps a
    gradient where an overshoot would be clipped flat).
    """
    at_lo = (u_label - lo).abs() <= tol
    at_hi = (hi - u_label).abs() <= tol
    return torch.where(at_lo, torch.maximum(u_raw, lo), torch.where(at_hi, torch.minimum(u_raw, hi), u_raw))


def _weighted_mean(values, weights):
    return (values * weights).sum() / weights.sum().clamp(min=1e-12)


def training_loss(outputs, t: dict, grid_z: torch.Tensor, config: TrainConfig) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """(total, terms) of one batch: weighted action error + vis_weight BCE + set_weight set loss + aux_weight aux MSEs.

    action: sum_p w_p ||u^_p - u_safe_p||^2 / sum_p w_p (``labels.batch_targets`` weights; all 1 = the published mean);
    set: sum_s w_s set_loss_s / sum_s w_s (safe-set head); aux: mean squared log-range error per bearing and the
    human's squared position/velocity error where it is in view; image (image_weight): BCE of the
    human-covers-this-column logits, the mean over covered cells (frame, column) and the mean over free cells
    weighing half each.
    """
    u_out, logits, pred, aux = outputs
    if pred is None and config.edge_loss:  # the mlp head's raw output: fit what deploys where the label sits on the box's edge
        u_out = deployed_at_edge(u_out, t["u_safe"], t["u_lo"], t["u_hi"])
    err = ((u_out - t["u_safe"]) ** 2).sum(dim=1)
    terms = {"action": _weighted_mean(err, t["sample_weight"]), "vis_bce": F.binary_cross_entropy_with_logits(logits, t["visible"])}
    total = terms["action"] + config.vis_weight * terms["vis_bce"]
    if pred is not None and config.set_weight > 0.0:
        per_state = set_loss(pred.normal, pred.offset, grid_z, t["grid_admissible"], t["grid_mask"])
        terms["set"] = _weighted_mean(per_state, t["state_weight"])
        total = total + config.set_weight * terms["set"]
    if "columns" in aux:
        # balanced: covered and free cells weigh half each (a person 2-3 px wide at 6 m covers 3 % of a frame's columns)
        cell = F.binary_cross_entropy_with_logits(aux["columns"], t["human_columns"], reduction="none")
        covered = t["human_columns"]
        terms["aux_image"] = 0.5 * (_weighted_mean(cell, covered) + _weighted_mean(cell, 1.0 - covered))
        total = total + config.image_weight * terms["aux_image"]
    if "log_range" in aux:
        terms["aux_range"] = ((aux["log_range"] - t["log_range"]) ** 2).mean()
        seen = t["human_seen"].to(err.dtype)
        terms["aux_human"] = _weighted_mean(((aux["human"] - t["human"]) ** 2).sum(dim=1), seen) if bool(seen.any()) else aux["human"].sum() * 0.0
        total = total + config.aux_weight * (terms["aux_range"] + terms["aux_human"])
    return total, terms


def _to(block: sdata.StateBlock, targets: dict, device: str):
    """(frames, speed, u, sample_state, frame keys) inputs and the target tensors of a batch, on ``device``."""
    t = {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in targets.items()}
    t["visible"] = torch.from_numpy(block.visible.astype(np.float32)).to(device)
    t["human_columns"] = torch.from_numpy(labels.human_columns(block.human_box, block.frames.shape[3])).to(device)
    keys = torch.from_numpy(sdata.frame_keys(block)).to(device)
    inputs = (torch.from_numpy(block.frames).to(device), torch.from_numpy(block.speed).to(device)[:, None], t["u"], t["sample_state"], keys)
    return inputs, t


def _lr_at(config: TrainConfig, progress_frac: float) -> float:
    return config.lr * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress_frac))))


# ---------------------------------------------------------------- distributed


@dataclass(frozen=True)
class Dist:
    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def _dist_from_env(device: str) -> Dist:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist()
    import torch.distributed as tdist

    if not tdist.is_initialized():
        tdist.init_process_group(backend="nccl" if device == "cuda" else "gloo")
    return Dist(tdist.get_rank(), tdist.get_world_size())


# ---------------------------------------------------------------- the run


def _load_init(net: StudentNet, student_config: StudentConfig, spec: str) -> str:
    """Start ``net`` from the weights of checkpoint ``spec``; returns the file's SHA-256 (the report names the
    weights by it: 'student:SCENE' means another file once a new student ships). ValueError when its
    architecture or box differs."""
    from teacher_drake.provenance import file_sha256

    path = resolve_spec(spec)
    record = read_checkpoint(path)
    saved, wanted = record["model_config"], student_config.to_dict()
    training_only = ("aux_rays", "aux_human", "aux_image")  # auxiliary heads: training-only, started fresh where the file has none
    diff = {k: (saved.get(k), v) for k, v in wanted.items() if saved.get(k) != v and k not in training_only}
    if diff:
        raise ValueError(f"--init {spec}: its model differs from the one these datasets need (saved, needed): {diff}")
    aux = ("range_head.", "human_head.", "image_head.")
    state = {k: v for k, v in record["state_dict"].items() if not k.startswith(aux) or k in net.state_dict()}
    missing, _ = net.load_state_dict(state, strict=False)
    if any(not k.startswith(aux) for k in missing):
        raise ValueError(f"--init {spec}: the file lacks weights {[k for k in missing if not k.startswith(aux)]}")
    return file_sha256(path)


def train(
    dataset_paths,
    out: str | Path,
    config: TrainConfig = TrainConfig(),
    *,
    resume: bool = False,
    quiet: bool = False,
    stop_after_epoch: int | None = None,
    stop_at: tuple[int, int] | None = None,
    max_minutes: float | None = None,
) -> Path:
    """Train a student; returns ``out/student.pt``. See the module docstring for what ``out`` holds.

    ``stop_after_epoch`` ends the run after that epoch as a crash would (``last.pt`` written, no
    ``student.pt``), for a time-boxed run continued later with ``resume=True``; it returns ``last.pt``.
    ``stop_at`` = (epoch, buffer), both counted from 0, ends it the same way mid-epoch, right after the mid-epoch
    checkpoint written before that buffer of that epoch. ``max_minutes`` finishes the run early (``student.pt`` from
    the best epoch so far) when another epoch at the mean pace so far would end past this wall time of this
    invocation; the report records ``epochs_done`` and ``stopped``.
    """
    from teacher_drake.progress import progress

    out = Path(out)
    if config.device == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: no CUDA device visible to torch (install a CUDA build of torch, or use --device cpu)")
    if config.compile and config.device == "cpu" and not any(shutil.which(cc) for cc in ("g++", "clang++", "c++")):
        raise ValueError("--compile: torch.compile's CPU backend needs a C++ compiler (g++ or clang++) on PATH; none found (install one, or train without --compile)")
    if config.threads:
        torch.set_num_threads(config.threads)
    dist = _dist_from_env(config.device)
    device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}" if config.device == "cuda" else "cpu"

    dataset_paths = [str(p) for p in dataset_paths]
    datasets = open_datasets(dataset_paths)
    if config.relabel:
        from teacher_drake.dataset.relabel import Relabelled

        datasets = [Relabelled(ds, config.relabel) for ds in datasets]
    datasets = sdata.frame_cache(datasets, config.frame_cache_mb, quiet=quiet or not dist.main)
    split = make_split(datasets, config)
    hashes = [ds.config_hash for ds in datasets]
    student_config = student_config_for(datasets, config.model, aux=config.aux_weight > 0.0, image=config.image_weight > 0.0)
    train_rows = split.rows(datasets, "train")
    val_rows = split.rows(datasets, "val")
    val_sub = sdata.held_out_subsample(val_rows, config.val_subsample, config.run_states, config.split_seed)
    subsampled = sum(r.size for r in val_sub) < sum(r.size for r in val_rows)
    blocks = [b for d, ds in enumerate(datasets) for b in sdata.episode_blocks(ds, split.train_episodes[d], config.block_rows, d)]
    if len(blocks) < dist.world:
        raise ValueError(f"{len(blocks)} training blocks for {dist.world} processes: lower --block-rows or use fewer processes")

    torch.manual_seed(config.seed)
    net = StudentNet(student_config).to(device)
    init_sha256 = _load_init(net, student_config, config.init) if config.init and not resume else None
    optimiser = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay, fused=True)
    start_epoch, history, best_loss, wall_before = 0, [], math.inf, 0.0
    without_gain, best_epoch, stopped, position = 0, None, None, None
    last_path = out / "last.pt"
    if last_path.exists() and not resume:
        raise ValueError(f"{out} already holds a run (last.pt): pass --resume to continue it or choose another --out")
    if resume:
        if not last_path.exists():
            raise ValueError(f"--resume: {last_path} does not exist (nothing to resume)")
        record = read_checkpoint(last_path)
        state = record["train_state"]
        saved = {**TrainConfig().to_dict(), **json.loads(state["config_json"])}  # a field the file predates: its default
        mismatch = {k: (saved[k], v) for k, v in config.to_dict().items() if k not in RESUMABLE_CHANGES and saved.get(k) != v}
        if mismatch or state["dataset_hashes"] != hashes:
            raise ValueError(f"--resume: {out} was trained with other settings or data: {mismatch or 'dataset hashes differ'}")
        net.load_state_dict(record["state_dict"])
        optimiser.load_state_dict(state["optimiser"])
        start_epoch, best_loss, wall_before = int(state["epoch"]), float(state["best_loss"]), float(state["wall_s"])
        init_sha256 = state.get("init_sha256")
        history = json.loads(state["history_json"])
        without_gain, best_epoch, stopped = int(state.get("without_gain", 0)), state.get("best_epoch"), state.get("stopped")
        position = json.loads(state["mid_epoch_json"]) if state.get("mid_epoch_json") else None
        if stopped == "max_minutes" or (stopped == "patience" and not config.patience_spent(without_gain, start_epoch)):
            stopped = None  # a new budget, or a patience the run has not yet run out of: training goes on

    step_fn = TrainStep(net, compile=config.compile)
    if dist.world > 1:
        step_fn = torch.nn.parallel.DistributedDataParallel(step_fn, device_ids=None if config.device == "cpu" else [torch.device(device).index])

    dataset_meta = dataset_meta_of(datasets[0].meta, config_hash=hashes[0] if len(hashes) == 1 else _combined_hash(hashes))
    dataset_meta.update(dataset_config_hashes=hashes, datasets=dataset_paths, val_episodes=split.val_episodes, split_by_trial=True)
    sizes = _sizes(datasets, split, train_rows, val_rows, config)
    sizes["val_subsample_states"] = int(sum(r.size for r in val_sub))
    if dist.main:
        out.mkdir(parents=True, exist_ok=True)
    writer = CurveLog(out) if dist.main else None
    if dist.main:
        (out / "config.json").write_text(json.dumps({"train": config.to_dict(), "model": student_config.to_dict(), "datasets": dataset_paths, "dataset_hashes": hashes, "split": {"train_episodes": split.train_episodes, "val_episodes": split.val_episodes}}, indent=1))
        _log.info("training on %d states (%d samples), validating on %d states of %d held-out episodes (%d every epoch)", sizes["train_states"], sizes["train_samples"],
                  sizes["val_states"], sizes["val_episodes"], sizes["val_subsample_states"])

    tables = [labels.teacher_rows_for(ds) for ds in datasets]
    for d, table in enumerate(tables):  # every state this rank trains or validates on
        table.fill(np.concatenate([train_rows[d], val_rows[d]]), quiet=quiet or not dist.main)
    held_out = HeldOut(datasets, val_sub, config.eval, config.infeasible, tables=tables, keep_frames=subsampled) if dist.main else None
    hold_rows = [hold_still_rows(ds, r) for ds, r in zip(datasets, val_rows)] if dist.main and subsampled and config.hold_every_epoch else []
    hold_held_out = (HeldOut(datasets, hold_rows, replace(config.eval, boundary_states=0), config.infeasible, tables=tables, keep_frames=True)
                     if any(r.size for r in hold_rows) else None)
    full_held_out = None  # every held-out state: built at its first use (a full check or the end)

    def full_score() -> dict:
        nonlocal full_held_out
        if full_held_out is None:
            full_held_out = HeldOut(datasets, val_rows, config.eval, config.infeasible, tables=tables)
        return full_held_out.score("student", net, device)
    u_box_min, u_box_max = np.asarray(student_config.u_min), np.asarray(student_config.u_max)
    grid = metrics.action_grid(u_box_min, u_box_max, config.set_grid)
    grid_z = torch.from_numpy(((grid - 0.5 * (u_box_min + u_box_max)) / (0.5 * (u_box_max - u_box_min))).astype(np.float32)).to(device)
    set_grid = grid if student_config.head == "safe-set" and config.set_weight > 0.0 else None  # only the set loss reads its targets
    fresh = config.fresh_candidates if config.augment else 0
    stored_augment = config.augment and fresh == 0

    def train_state(epochs_done: int, wall_s: float, mid_epoch: dict | None) -> dict:
        return {
            "epoch": epochs_done,
            "optimiser": optimiser.state_dict(),
            "best_loss": best_loss,
            "best_epoch": best_epoch,
            "without_gain": without_gain,
            "stopped": stopped,
            "wall_s": wall_s,
            "config_json": json.dumps(config.to_dict()),
            "dataset_hashes": hashes,
            "history_json": json.dumps(history),
            "init_sha256": init_sha256,
            "mid_epoch_json": json.dumps(mid_epoch) if mid_epoch is not None else "",
        }

    t_start = time.perf_counter()
    for epoch in range(start_epoch, config.epochs):
        if stopped is not None:
            break
        net.train()
        rng = np.random.default_rng([config.seed, epoch])
        candidate_rng = np.random.default_rng([config.seed, epoch, dist.rank, 2])
        mine = _my_blocks(blocks, rng, dist)
        limit = _common_steps(mine, config, dist)
        total = limit if limit is not None else _estimated_steps(mine, config)
        part = position if position is not None and position["epoch"] == epoch else {"buffer": 0, "batches": 0, "sums": [0.0] * 3, "states": 0, "samples": 0, "epoch_s": 0.0}
        position = None
        if part["buffer"]:
            candidate_rng.bit_generator.state = part["candidate_rng"]
        sums, n_states, n_samples, k = np.array(part["sums"]), int(part["states"]), int(part["samples"]), int(part["batches"])
        buffers = sdata.stream(datasets, mine, buffer_blocks=config.buffer_blocks, rng=rng, augment=stored_augment, run_states=config.run_states,
                               start_buffer=int(part["buffer"]))
        batches = ((j, b) for j, buf in enumerate(buffers, start=int(part["buffer"])) for b in buf.batches(config.batch_states))

        def made(batches):
            """(buffer, states, samples, inputs, targets, the candidate draws' state before the buffer's first batch)."""
            current = None
            for j, batch in batches:
                rng_state = candidate_rng.bit_generator.state if j != current else None  # where a resumed buffer restarts them
                current = j
                targets = labels.batch_targets(
                    batch, tables, set_grid, candidate_rng, fresh=fresh, infeasible=config.infeasible,
                    logged_share=config.logged_share, decisive_weight=config.decisive_weight, rest_weight=config.rest_weight,
                    u_min=u_box_min, u_max=u_box_max, rest_run_steps=config.rest_run_steps,
                )
                yield (j, len(batch), int(targets["u"].shape[0]), rng_state, *_to(batch, targets, device))

        t0 = time.perf_counter() - float(part["epoch_s"])
        saved_at, current = time.perf_counter(), int(part["buffer"])
        prev = f" (last loss {history[-1]['train_loss']:.4f}, {history[-1]['states_per_s']:.0f} states/s)" if history else ""
        with Prefetch(made(batches), depth=config.prefetch) as ahead:
            for j, states, samples, rng_state, inputs, t in progress(ahead, total=total, desc=f"epoch {epoch + 1}/{config.epochs}{prev}",
                                                                     quiet=quiet or not dist.main, initial=k):
                if limit is not None and k >= limit:  # every rank runs the same number of steps (DDP)
                    break
                if j != current and dist.world == 1:  # a buffer boundary: where a mid-epoch checkpoint can resume exactly
                    current = j
                    if time.perf_counter() - saved_at >= config.checkpoint_s or stop_at == (epoch, j):
                        mid = {"epoch": epoch, "buffer": j, "batches": k, "sums": sums.tolist(), "states": n_states, "samples": n_samples,
                               "epoch_s": time.perf_counter() - t0, "candidate_rng": rng_state}
                        save_checkpoint(last_path, net, model_config=student_config, dataset_meta=dataset_meta,
                                        train_state=train_state(epoch, wall_before + time.perf_counter() - t_start, mid))
                        saved_at = time.perf_counter()
                        if stop_at == (epoch, j):
                            writer.close()
                            return last_path
                for group in optimiser.param_groups:
                    group["lr"] = _lr_at(config, (epoch + min(1.0, k / max(1, total))) / config.epochs)
                loss, terms = training_loss(step_fn(*inputs), t, grid_z, config)
                optimiser.zero_grad(set_to_none=True)
                loss.backward()
                optimiser.step()
                sums += [float(loss.detach()) * states, float(terms["action"].detach()) * states, float(terms["vis_bce"].detach()) * states]
                n_states += states
                n_samples += samples
                k += 1
        dt = time.perf_counter() - t0
        if dist.world > 1:
            import torch.distributed as tdist

            agg = torch.tensor([*sums, n_states, n_samples], dtype=torch.float64)
            tdist.all_reduce(agg)
            sums, n_states, n_samples = agg[:3].numpy(), int(agg[3]), int(agg[4])
        gain_stop = 0.0
        if dist.main:
            val = held_out.score("student", net, device)
            if hold_held_out is not None:
                val = with_hold_still(val, hold_held_out.score("student", net, device))
            score = selection_score(val)
            if score < best_loss:
                best_loss, best_epoch, without_gain = score, epoch + 1, 0
                save_checkpoint(out / "best.pt", net, model_config=student_config, dataset_meta=dataset_meta, report={"epoch": epoch + 1, "held_out": val})
            else:
                without_gain += 1
            gain_stop = float(config.patience_spent(without_gain, epoch + 1))
            row = {
                "epoch": epoch + 1,
                "row": "epoch",
                "held_out_set": "subsample" if subsampled else "full",
                "held_out_states": val["states"],
                "train_loss": sums[0] / max(1, n_states),
                "train_action_mse": sums[1] / max(1, n_states),
                "train_vis_bce": sums[2] / max(1, n_states),
                "states_per_s": n_states / dt,
                "samples_per_s": n_samples / dt,
                "wall_s": wall_before + time.perf_counter() - t_start,
                "lr": optimiser.param_groups[0]["lr"],
                **_held_out_columns(val, score),
                "epochs_without_gain": without_gain,
                "best_epoch": best_epoch,
            }
            history.append(row)
            _log.info(
                "epoch %d/%d: train loss %.4f, held-out loss %.4f, precision %s, recall %s, boundary IoU %s | %.0f states/s, %.0f samples/s",
                epoch + 1, config.epochs, row["train_loss"], val["loss"], _fmt(val.get("precision")), _fmt(val.get("recall")),
                _fmt(val.get("boundary_iou")), row["states_per_s"], row["samples_per_s"],
            )
        stop = torch.tensor([gain_stop, 0.0])
        if max_minutes is not None:
            elapsed = time.perf_counter() - t_start
            stop[1] = float(elapsed + elapsed / (epoch + 1 - start_epoch) > 60.0 * max_minutes)  # the next epoch would overrun
        if dist.world > 1:
            import torch.distributed as tdist

            tdist.all_reduce(stop, op=tdist.ReduceOp.MAX)  # every rank stops after the same epoch
        if stop[0].item():
            stopped = "patience"
            _log.info("no gain on the held-out selection score for %d epochs: stopping after epoch %d (best %s)", config.patience, epoch + 1, best_epoch)
        elif epoch + 1 >= config.epochs:
            stopped = "epochs"
        elif stop[1].item():
            stopped = "max_minutes"
            _log.info("time limit of %.1f min reached after epoch %d of %d", max_minutes, epoch + 1, config.epochs)
        if dist.main:
            row["stopped"] = stopped or ""
            writer.write(row)
            if subsampled and config.full_every and (epoch + 1) % config.full_every == 0:
                full = full_score()
                writer.write({"epoch": epoch + 1, "row": "full", "held_out_set": "full", "held_out_states": full["states"], "wall_s": row["wall_s"],
                              **_held_out_columns(full, selection_score(full)), "best_epoch": best_epoch})
            save_checkpoint(last_path, net, model_config=student_config, dataset_meta=dataset_meta, train_state=train_state(epoch + 1, row["wall_s"], None))
        if dist.world > 1:
            import torch.distributed as tdist

            tdist.barrier()
        if stop_after_epoch is not None and epoch + 1 >= stop_after_epoch and stopped is None:
            if writer is not None:
                writer.close()
            return last_path
    final = out / "student.pt"
    if dist.main:
        best = read_checkpoint(out / "best.pt")
        net.load_state_dict(best["state_dict"])
        held = best["report"]["held_out"]
        if subsampled:  # the chosen epoch on every held-out state
            held = full_score()
            writer.write({"epoch": best["report"]["epoch"], "row": "final", "held_out_set": "full", "held_out_states": held["states"],
                          "wall_s": wall_before + time.perf_counter() - t_start, **_held_out_columns(held, selection_score(held)), "best_epoch": best["report"]["epoch"],
                          "stopped": stopped or ""})
        report = {
            "datasets": dataset_paths,
            "dataset_config_hashes": hashes,
            **sizes,
            "epochs": config.epochs,
            "epochs_done": len(history),
            "best_epoch": best["report"]["epoch"],
            "stopped": {"reason": stopped, "after_epoch": len(history), "patience": config.patience, "max_epochs": config.epochs},
            "wall_s": history[-1]["wall_s"] if history else wall_before,
            "states_per_s": float(np.mean([h["states_per_s"] for h in history])) if history else None,
            "samples_per_s": float(np.mean([h["samples_per_s"] for h in history])) if history else None,
            "world_size": dist.world,
            "train_config": config.to_dict(),
            "init_sha256": init_sha256,
            "held_out": held,
            "held_out_subsample": best["report"]["held_out"] if subsampled else None,
            "best_epoch_check": best_epoch_check(read_rows(writer.path)) if subsampled and config.full_every else None,
        }
        save_checkpoint(final, net, model_config=student_config, dataset_meta=dataset_meta, report=report)
        (out / "report.json").write_text(json.dumps(report, indent=1))
        writer.close()
    if dist.world > 1:
        import torch.distributed as tdist

        tdist.barrier()
    return final


RESUMABLE_CHANGES = ("epochs", "threads", "compile", "frame_cache_mb", "prefetch", "patience", "min_epochs", "full_every", "checkpoint_s")
"""TrainConfig fields a resumed run may change (the budget, the stopping rule, the machine); any other is refused."""


def _held_out_columns(held_out: dict, score: float) -> dict:
    """The ``curves.HELD_OUT_KEYS`` of held-out metrics as CSV columns (``val_*``), with their selection score."""
    values = {**held_out, "selection_score": score}
    return {f"val_{k}": values.get(k) for k in HELD_OUT_KEYS}


def _combined_hash(hashes: list[str]) -> str:
    import hashlib

    return hashlib.sha256("+".join(hashes).encode()).hexdigest()


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def _sizes(datasets, split: Split, train_rows, val_rows, config: TrainConfig) -> dict:
    """Episode, state and sample counts of the training (per epoch) and held-out (stored samples) parts."""
    def n_samples(rows_list, augment):
        total = 0
        for ds, rows in zip(datasets, rows_list):
            for k in range(0, rows.size, 4096):
                chunk = rows[k : k + 4096]
                total += len(ds.samples(chunk)["state"]) if augment else int(ds.read("feasible", chunk).sum())
        return total

    if config.augment and config.fresh_candidates:  # every kept state carries its logged command and the fresh candidates
        kept = sum(int(ds.read("feasible", rows).sum()) if config.infeasible == "drop" else rows.size for ds, rows in zip(datasets, train_rows))
        train_samples = kept * (1 + config.fresh_candidates)
    else:
        train_samples = n_samples(train_rows, config.augment)
    return {
        "train_episodes": int(sum(len(e) for e in split.train_episodes)),
        "val_episodes": int(sum(len(e) for e in split.val_episodes)),
        "train_states": int(sum(r.size for r in train_rows)),
        "val_states": int(sum(r.size for r in val_rows)),
        "train_samples": train_samples,
        "val_samples": n_samples(val_rows, True),
    }


def _my_blocks(blocks, rng: np.random.Generator, dist: Dist):
    """This rank's blocks of an epoch in the epoch's order (the stream reshuffles them with the same rng)."""
    if dist.world == 1:
        return blocks
    order = np.random.default_rng(rng.integers(2**63)).permutation(len(blocks))
    return [blocks[i] for i in order[dist.rank :: dist.world]]


def _estimated_steps(blocks, config: TrainConfig) -> int:
    """About how many batches an epoch over ``blocks`` gives (for the progress bar and the schedule)."""
    rows = sum(stop - start for _, start, stop in blocks)
    n_buffers = math.ceil(len(blocks) / config.buffer_blocks)
    return max(1, math.ceil(rows / config.batch_states) + n_buffers // 2)


def _common_steps(blocks, config: TrainConfig, dist: Dist) -> int | None:
    """Under DDP the batches every rank runs this epoch: the minimum over ranks of floor(rows / batch)
    (a lower bound on what each rank's stream gives); None for a single process."""
    if dist.world == 1:
        return None
    import torch.distributed as tdist

    rows = sum(stop - start for _, start, stop in blocks)
    t = torch.tensor([max(1, rows // config.batch_states)], dtype=torch.int64)
    tdist.all_reduce(t, op=tdist.ReduceOp.MIN)
    return int(t)
