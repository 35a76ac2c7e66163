"""Offline augmentation: more candidate commands per logged state, labelled by the teacher, no simulation.

For every logged state (transition row) K - 1 candidates are drawn next to the logged u_nom, so each
state carries K samples (default K = 8: 1.5 M transitions -> 12 M samples, the published ratio):

- ``gaussian``: u_nom + N(0, diag(std^2)), clipped to the action box;
- ``uniform``: uniform over the action box [a_min, a_max] x [-omega_max, omega_max];
- ``cut``: where a CBF row cuts the action box (some box corners satisfy G_i u >= b_i, some do
  not), a sample inside that row's half-plane intersected with the box: the row is picked
  uniformly among the cutting rows, candidates are drawn uniformly over the box until one lies
  in the half-plane (``REJECTION_TRIES`` tries); if none does, the last try is projected onto
  the intersection (the one-row CBF-QP, exact). These samples sit on the safe side of the
  boundary, where a label says "leave the command alone"; states with no cutting row draw
  ``uniform`` instead.

With n = K - 1: n // 3 ``cut``, (n - n // 3 + 1) // 2 ``gaussian``, the rest ``uniform``
(K = 8: 3 gaussian, 2 uniform, 2 cut). Labels come from the batched teacher path:
``Teacher.constraints`` once per state, ``Teacher.relabel`` for all its candidates, so a label is
exactly ``Teacher.filter`` of the same (state, command). Infeasible samples are stored, flagged,
and are no training samples.

Determinism and idempotence: the draws of state t depend only on (seed, t) (random numbers are
generated per aligned block of ``BLOCK_STATES`` rows from ``SeedSequence([seed, block])``), so a
rerun with the same settings resumes where the last committed block ended and ends with exactly
the samples of an uninterrupted run, also after ``dcbf collect`` added episodes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from teacher_drake.dataset.store import DatasetError, DatasetWriter, open_dataset
from teacher_drake.progress import progress

KINDS = ("gaussian", "uniform", "cut")
"""How a candidate was drawn (``aug/kind`` indexes this)."""
BLOCK_STATES = 8192
"""States labelled and committed together; also the unit of the random streams."""
REJECTION_TRIES = 16
"""Uniform tries per ``cut`` sample before projecting onto the intersection."""


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation settings (recorded in the store; a rerun with other settings replaces the augmentation)."""

    per_state: int = 8
    """K: samples per logged state, the logged u_nom included (K - 1 are drawn)."""
    seed: int = 0
    """Seed of the candidate draws."""
    std_a: float = 0.5
    """Std of the Gaussian draws in a, m/s^2."""
    std_omega: float = 0.5
    """Std of the Gaussian draws in omega, rad/s."""

    def __post_init__(self) -> None:
        if self.per_state < 1:
            raise ValueError(f"per_state must be >= 1 (the logged command counts), got {self.per_state}")
        if not (self.std_a > 0.0 and self.std_omega > 0.0):
            raise ValueError(f"std_a and std_omega must be > 0, got {self.std_a}, {self.std_omega}")

    @property
    def counts(self) -> tuple[int, int, int]:
        """(gaussian, uniform, cut) draws per state."""
        n = self.per_state - 1
        cut = n // 3
        gaussian = (n - cut + 1) // 2
        return gaussian, n - cut - gaussian, cut

    def settings(self) -> dict[str, Any]:
        return {"per_state": self.per_state, "seed": self.seed, "std_a": self.std_a, "std_omega": self.std_omega, "kinds": list(KINDS), "block_states": BLOCK_STATES, "rejection_tries": REJECTION_TRIES}


@dataclass(frozen=True)
class AugmentReport:
    folder: Path
    states: int
    """States covered (all transitions)."""
    new_states: int
    """States augmented by this run."""
    samples: int
    """Augmented samples stored (feasible or not)."""
    new_samples: int
    feasible: int
    """Feasible augmented samples."""
    time_s: float

    @property
    def samples_per_s(self) -> float:
        return self.new_samples / self.time_s if self.time_s > 0 else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "folder": str(self.folder), "states": self.states, "new_states": self.new_states, "samples": self.samples,
            "new_samples": self.new_samples, "feasible": self.feasible, "time_s": self.time_s, "samples_per_s": self.samples_per_s,
        }


def box_cuts(G: np.ndarray, b: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """(B, M) bool: row i of state k cuts the box (its boundary line separates box corners)."""
    corners = np.array([[u_min[0], u_min[1]], [u_min[0], u_max[1]], [u_max[0], u_min[1]], [u_max[0], u_max[1]]])
    with np.errstate(invalid="ignore"):
        slack = np.einsum("bmk,ck->bmc", G, corners) - b[..., None]
    live = np.isfinite(b)
    return live & (slack.max(axis=-1) > 0.0) & (slack.min(axis=-1) < 0.0)


def draw_candidates(
    u_nom: np.ndarray, G: np.ndarray, b: np.ndarray, config: AugmentConfig, u_min: np.ndarray, u_max: np.ndarray, streams: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Candidates (B, K-1, 2) and their kinds (B, K-1) for B states from their random ``streams`` (``block_streams``).

    Args:
        u_nom: (B, 2) logged commands. G, b: (B, M, 2), (B, M) the states' CBF rows (``Constraints``).
        u_min, u_max: (2,) the action box.
    """
    from teacher_drake.cbf.qp import solve_cbf_qp

    n_g, n_u, n_c = config.counts
    n_b = u_nom.shape[0]
    std = np.array([config.std_a, config.std_omega])
    span = u_max - u_min
    gauss = np.clip(u_nom[:, None, :] + streams["normal"] * std, u_min, u_max)
    uniform = u_min + streams["uniform"] * span
    kinds = [np.zeros((n_b, n_g), np.int8), np.ones((n_b, n_u), np.int8)]
    parts = [gauss, uniform]
    if n_c:
        cuts = box_cuts(G, b, u_min, u_max)
        n_cut = cuts.sum(axis=1)
        has = n_cut > 0
        # The pick-th cutting row of each state (pick uniform in [0, n_cut)).
        pick = np.minimum((streams["row"] * np.maximum(n_cut, 1)[:, None]).astype(np.int64), np.maximum(n_cut, 1)[:, None] - 1)
        order = np.argsort(~cuts, axis=1, kind="stable")  # cutting rows first, in row order
        row = np.take_along_axis(order, pick, axis=1)  # (B, n_c)
        g = np.take_along_axis(G, row[..., None], axis=1)  # (B, n_c, 2)
        rhs = np.take_along_axis(b, row, axis=1)  # (B, n_c)
        tries = u_min + streams["tries"] * span  # (B, n_c, R, 2)
        with np.errstate(invalid="ignore"):
            inside = np.einsum("bck,bcrk->bcr", g, tries) >= rhs[..., None]
        first = np.argmax(inside, axis=-1)
        found = inside.any(axis=-1)
        cut = np.take_along_axis(tries, first[..., None, None].repeat(2, axis=-1), axis=2)[:, :, 0]
        need = has[:, None] & ~found
        if need.any():
            k, c = np.nonzero(need)
            proj = solve_cbf_qp(tries[k, c, -1], g[k, c][:, None], rhs[k, c][:, None], u_min, u_max)
            cut[k[proj.ok], c[proj.ok]] = proj.u[proj.ok]
        # States with no cutting row: a uniform draw (the first try) instead.
        cut = np.where(has[:, None, None], cut, tries[:, :, 0])
        parts.append(cut)
        kinds.append(np.where(has[:, None], np.int8(2), np.int8(1)).repeat(n_c, axis=1))
    return np.concatenate(parts, axis=1), np.concatenate(kinds, axis=1)


def block_streams(config: AugmentConfig, block: int) -> dict[str, np.ndarray]:
    """The random numbers of the aligned block ``block`` (states block*BLOCK_STATES ...), state-major."""
    n_g, n_u, n_c = config.counts
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, block]))
    n = BLOCK_STATES
    return {
        "normal": rng.standard_normal((n, n_g, 2)),
        "uniform": rng.random((n, n_u, 2)),
        "row": rng.random((n, n_c)),
        "tries": rng.random((n, n_c, REJECTION_TRIES, 2)),
    }


def augment(folder: str | Path, config: AugmentConfig = AugmentConfig(), *, quiet: bool = True) -> AugmentReport:
    """Augment every logged state of ``folder`` not yet augmented with these settings.

    Args:
        folder: a dataset folder (``dcbf collect`` output).
        config: the settings; other settings than the stored ones replace the stored augmentation.
        quiet: no progress bar (one step per block of ``BLOCK_STATES`` states).
    """
    from teacher_drake.cbf.teacher import Teacher, recorded_teacher_config

    started = time.perf_counter()
    ds = open_dataset(folder)
    if ds.n_transitions == 0:
        raise DatasetError(f"{folder} holds no transitions yet; collect first")
    teacher_config = recorded_teacher_config(ds.meta["config"]["teacher"], source=f"{folder}/dataset.json teacher")
    teacher = Teacher(teacher_config)
    with DatasetWriter.open(folder, {k: v for k, v in ds.meta.items() if k not in ("schema_version", "config_hash")}) as writer:
        return _augment(ds, writer, teacher, config, started, quiet)


def _augment(ds, writer: DatasetWriter, teacher, config: AugmentConfig, started: float, quiet: bool) -> AugmentReport:
    folder = ds.folder
    teacher_config = teacher.config
    start = writer.start_augmentation(config.settings())
    total = ds.n_transitions
    new = 0
    u_min, u_max = teacher_config.u_min, teacher_config.u_max
    n_draw = config.per_state - 1
    spans = [(max(start, b * BLOCK_STATES), min((b + 1) * BLOCK_STATES, total)) for b in range(start // BLOCK_STATES, -(-total // BLOCK_STATES))]
    for state, stop in progress(spans, desc=f"augment {Path(folder).name}", quiet=quiet):
        block = state // BLOCK_STATES
        rows = np.arange(state, stop)
        if n_draw:
            streams = {k: v[state - block * BLOCK_STATES : stop - block * BLOCK_STATES] for k, v in block_streams(config, block).items()}
            rows_c = teacher.constraints(ds.privileged(rows))
            u_nom = ds.read("u_nom", rows).astype(np.float64)
            cand, kinds = draw_candidates(u_nom, rows_c.G, rows_c.b, config, u_min, u_max, streams)
            cand = cand.astype(np.float32).astype(np.float64)  # label exactly what is stored
            labels = teacher.relabel(rows_c, cand)
            u_safe, feasible, intervened = labels.u_safe, labels.feasible, labels.intervened
        else:  # K = 1: only the logged commands; the block is recorded as covered
            cand = u_safe = np.empty((rows.size, 0, 2))
            kinds = feasible = intervened = np.empty((rows.size, 0), bool)
        writer.append_augmentation(
            stop,
            {
                "aug/state": np.repeat(rows, n_draw),
                "aug/u": cand.reshape(-1, 2),
                "aug/u_safe": u_safe.reshape(-1, 2),
                "aug/feasible": feasible.reshape(-1),
                "aug/intervened": intervened.reshape(-1),
                "aug/kind": kinds.reshape(-1),
            },
        )
        new += rows.size * n_draw
    aug = writer.augment_state or {}
    return AugmentReport(Path(folder), int(aug.get("states", 0)), total - start, int(aug.get("samples", 0)), new, int(aug.get("feasible", 0)), time.perf_counter() - started)
