"""Training targets from the teacher's rows: every state labelled, fresh candidates, the admissible grid, weights.

For each training state the teacher's CBF rows (``Teacher.constraints`` on the stored privileged state) are
computed once and cached (``TeacherRows``); from them, per batch:

- **labels**: the logged u_nom and ``fresh`` new candidates per state (drawn every epoch as ``dcbf augment``
  draws them: Gaussian around u_nom, uniform over the box, inside a cutting row's half-plane) labelled by
  the batched exact QP. A state whose QP is infeasible (no command of its realisable box satisfies every
  row) is labelled with the teacher's executed fallback (``braking_fallback``: full braking, the least-
  violating yaw rate, tie broken towards the logged yaw rate), its braking clipped to the realisable box
  (the same motion: the plant clips the speed at 0), for all its candidates; ``infeasible='drop'``
  discards such states from the action and set losses instead (the published behaviour).
- **the admissible grid**: on a ``grid`` x ``grid`` lattice over the static box, a point is admissible when
  every row holds there and the state is feasible (nothing is admissible in an infeasible state); the
  mask keeps the points inside the state's realisable box, where the half-planes, not the box, decide.
- **weights**: the logged command carries ``logged_share`` of its state's action weight and the other
  candidates share the rest (the closed loop only ever asks about the logged command); states are
  weighted (not resampled, so every state is still seen once an epoch): ``decisive_weight`` for a state
  where the robot moves (v > 0.3 m/s) and the teacher brakes hard (a <= a_min / 2) or an obstacle is
  ahead (a ray within 20 deg of the heading hits within 1.5 m), where the teacher changes the yaw
  rate by at least 2/3 omega_max, or where the robot is slow or at rest (v <= 0.3 m/s) with an obstacle
  ahead within ``HOLD_RANGE`` (0.5 m from its centre: where the last centimetres decide a wall contact, and
  where a student's creep, yaw and hover at low speed end in one); ``rest_weight`` for a state at rest
  (v < 0.05 m/s) that is not decisive; 1 otherwise. (A constraint is active in over half of the logged lobby
  states, so "the teacher changes the command" cannot mark the rare ones; lobby: 7.8 % decisive states, 33 %
  at rest, before the slow clause.) A state at rest in a run of L consecutive at-rest steps of its episode
  longer than ``rest_run_steps`` weighs ``rest_run_steps / L`` of that: a run's total weight is at most
  ``rest_run_steps`` states' worth, so long rests (the closed loop parks 250-465 steps before a wall) reach the
  data without flooding it, balanced by weight instead of by ending the rollout.
- **privileged auxiliary targets**: log ray range per bearing (ranges clipped to [0.05, 10] m; no hit =
  10 m), and, where the human is in view at t, its position (m) and velocity (m/s) in the robot frame
  (x forward, y left; velocity from the last two track points), divided by 5 m and 1.5 m/s.
- **image-space auxiliary target** (``human_columns``): per history frame and image column, whether the
  human's stored box (``human_box``, the simulator's projection of its visible body points) covers it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from student_edge import metrics
from teacher_drake.dataset.info import rest_run_lengths

DECISIVE_BRAKE = 0.5
"""A label brakes hard when a <= DECISIVE_BRAKE * a_min."""
DECISIVE_STEER = 2.0 / 3.0
"""The teacher steers hard when it changes the yaw rate by at least DECISIVE_STEER * omega_max."""
NEAR_SPEED = 0.3
"""Moving, m/s (braking hard or with an obstacle ahead within NEAR_RANGE: a decisive state)."""
NEAR_RANGE = 1.5
"""An obstacle ahead within this range, m."""
AHEAD_RAD = metrics.AHEAD_RAD
"""Ahead: ray bearings within this angle of the heading, rad."""
REST_SPEED = metrics.REST_SPEED
"""At rest below this speed, m/s (``teacher_drake.limits.STOPPED_SPEED_MPS``)."""
HOLD_RANGE = metrics.HOLD_RANGE
"""A slow or resting state with an obstacle ahead within this range (m, from the robot's centre) is decisive."""
HUMAN_SCALE = np.array([5.0, 5.0, 1.5, 1.5])
"""Scale of the human target: position (x, y) m, velocity (x, y) m/s (a lobby is ~10 m across, people walk <= 1.5 m/s)."""
RANGE_MIN, RANGE_MAX = 0.05, 10.0
"""Ray ranges are clipped to [RANGE_MIN, RANGE_MAX] m for the log-range target (no hit: RANGE_MAX)."""


@dataclass(frozen=True)
class StateRows:
    """The cached teacher quantities of B states."""

    G: np.ndarray
    """(B, M, 2) rows G u >= b (0 where masked)."""
    b: np.ndarray
    """(B, M), -inf where masked."""
    u_lo: np.ndarray
    """(B, 2) realisable box lower corner."""
    u_hi: np.ndarray
    """(B, 2) upper corner."""
    feasible: np.ndarray
    """(B,) bool: some command of the realisable box satisfies every row."""
    fallback: np.ndarray
    """(B, 2) the teacher's fallback, braking clipped to the realisable box (NaN where feasible)."""


class TeacherRows:
    """The teacher's rows of a dataset's states, computed on first use and kept (one array per quantity over all
    rows), beside the per-state columns the targets need (read once: u_nom, speed, x, ray ranges, the first human)."""

    def __init__(self, ds, teacher) -> None:
        self.ds = ds
        self.teacher = teacher
        n, m = ds.n_transitions, teacher.config.n_rays + 1
        every = slice(0, n)
        self.u_nom = np.asarray(ds.read("u_nom", every), dtype=np.float32)
        self.speed = np.asarray(ds.read("speed", every), dtype=np.float32)
        self.x = np.asarray(ds.read("x", every), dtype=np.float64)
        self.ray_ranges = np.asarray(ds.read("ray_ranges", every), dtype=np.float32)
        self.human_track = np.asarray(ds.read("human_track", every), dtype=np.float64)[:, 0]
        self.human_seen = np.asarray(ds.read("human_visible", every), dtype=bool)[:, 0, 2]
        self.rest_run = rest_run_lengths(self.speed, np.asarray(ds.episode_ends), REST_SPEED)
        self.stride_s = ds.history_stride * float(ds.meta["control_period_s"])
        self.ahead = np.abs(np.asarray(ds.meta["ray_bearings"], dtype=np.float64)) <= AHEAD_RAD
        self._done = np.zeros(n, dtype=bool)
        self._G = np.zeros((n, m, 2))
        self._b = np.full((n, m), -np.inf)
        self._lo = np.zeros((n, 2))
        self._hi = np.zeros((n, 2))
        self._feasible = np.zeros(n, dtype=bool)
        self._fallback = np.full((n, 2), np.nan)

    def get(self, rows: np.ndarray) -> StateRows:
        """The rows of transition ``rows`` (any order)."""
        from teacher_drake.cbf.qp import solve_cbf_qp

        rows = np.asarray(rows, dtype=np.int64)
        todo = np.unique(rows[~self._done[rows]])
        if todo.size:
            c = self.teacher.constraints(self.ds.privileged(todo))
            u_nom = np.asarray(self.ds.read("u_nom", todo), dtype=np.float64)
            ok = solve_cbf_qp(u_nom, c.G, c.b, c.u_min, c.u_max).ok
            self._fallback[todo] = fallback_labels(self.teacher, c, u_nom, ok)
            self._G[todo], self._b[todo], self._lo[todo], self._hi[todo], self._feasible[todo] = c.G, c.b, c.u_min, c.u_max, ok
            self._done[todo] = True
        return StateRows(self._G[rows], self._b[rows], self._lo[rows], self._hi[rows], self._feasible[rows], self._fallback[rows])

    def fill(self, rows: np.ndarray, chunk: int = 8192, quiet: bool = True) -> None:
        """Compute the rows of states ``rows`` now, in sorted chunks: the store then reads each chunk once in
        order, where the batches' random rows decompress the same store chunk again for every batch (a lobby
        epoch's first pass spent a fifth of its time there). The rows are the ones ``get`` computes per batch."""
        from teacher_drake.progress import progress

        todo = np.unique(np.asarray(rows, dtype=np.int64))
        for start in progress(range(0, todo.size, chunk), desc="teacher rows", quiet=quiet):
            self.get(todo[start:start + chunk])


def fallback_labels(teacher, constraints, u_nom: np.ndarray, feasible: np.ndarray) -> np.ndarray:
    """(B, 2) the teacher's executed fallback where ``feasible`` is False (NaN elsewhere): ``braking_fallback`` over the
    static box (as ``Teacher.filter``; tie towards the logged yaw rate), braking clipped to the realisable box."""
    from teacher_drake.cbf.qp import braking_fallback

    cfg = teacher.config
    out = np.full((len(feasible), 2), np.nan)
    for k in np.flatnonzero(~np.asarray(feasible, dtype=bool)):
        fb = braking_fallback(constraints.G[k], constraints.b[k], cfg.u_min, cfg.u_max, omega_nom=float(u_nom[k, 1]))
        out[k] = np.clip(fb, constraints.u_min[k], constraints.u_max[k])
    return out


def teacher_of(ds):
    """The ``Teacher`` with the config recorded in the dataset (``dataset.json`` config.teacher)."""
    from teacher_drake.cbf.teacher import Teacher, recorded_teacher_config

    recorded = ds.meta.get("config", {}).get("teacher")
    if recorded is None:
        raise ValueError(f"{getattr(ds, 'root', 'dataset')}: dataset.json records no teacher config (config.teacher); re-collect it")
    return Teacher(recorded_teacher_config(recorded))


def teacher_rows_for(ds) -> TeacherRows:
    """The ``TeacherRows`` of ``ds`` with the teacher that labels it (a ``Relabelled`` dataset's own teacher)."""
    teacher = getattr(ds, "teacher", None) or teacher_of(ds)
    return TeacherRows(ds, teacher)


def label(rows: StateRows, u: np.ndarray, state: np.ndarray) -> np.ndarray:
    """(P, 2) teacher labels of candidates u (P, 2) of states ``state`` (P,) (positions in ``rows``): the exact
    QP where the state is feasible, its fallback where it is not."""
    from teacher_drake.cbf.qp import solve_cbf_qp_indexed

    res = solve_cbf_qp_indexed(np.asarray(u, dtype=np.float64), rows.G, rows.b, state, rows.u_lo, rows.u_hi)
    return np.where(res.ok[:, None], res.u, rows.fallback[state])


def draw_fresh(rows: StateRows, u_nom: np.ndarray, n: int, u_min: np.ndarray, u_max: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(B, n, 2) new candidates for B states, drawn as ``dcbf augment`` draws them (its ``draw_candidates``) from ``rng``."""
    from teacher_drake.dataset.augment import REJECTION_TRIES, AugmentConfig, draw_candidates

    config = AugmentConfig(per_state=n + 1)
    n_g, n_u, n_c = config.counts
    b = u_nom.shape[0]
    streams = {
        "normal": rng.standard_normal((b, n_g, 2)),
        "uniform": rng.random((b, n_u, 2)),
        "row": rng.random((b, n_c)),
        "tries": rng.random((b, n_c, REJECTION_TRIES, 2)),
    }
    cand, _ = draw_candidates(np.asarray(u_nom, dtype=np.float64), rows.G, rows.b, config, u_min, u_max, streams)
    return cand.astype(np.float32)


def admissible_grid(rows: StateRows, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, Q) admissible labels (every row holds and the state is feasible) and (B, Q) mask (inside the realisable box)."""
    from student_edge import metrics

    valid = np.isfinite(rows.b)
    ok = metrics.admissible(rows.G, rows.b, valid, grid) & rows.feasible[:, None]
    tol = 1e-9
    inside = np.all((grid[None] >= rows.u_lo[:, None, :] - tol) & (grid[None] <= rows.u_hi[:, None, :] + tol), axis=2)
    return ok & inside, inside


def state_weights(rows: StateRows, speed: np.ndarray, u_nom: np.ndarray, logged_label: np.ndarray, ray_ranges: np.ndarray, ahead: np.ndarray,
                  a_min: float, omega_max: float, decisive_weight: float, rest_weight: float,
                  rest_run: np.ndarray | None = None, rest_run_steps: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B,) weights and the (B,) bool decisive / at-rest masks (see the module docstring).

    Args:
        speed: (B,) m/s. ray_ranges: (B, N) m (inf = no hit); ahead: (N,) bool, the bearings within ``AHEAD_RAD`` of
        the heading. rest_run: (B,) length of the at-rest run each state belongs to, steps (0 when moving;
        ``teacher_drake.dataset.info.rest_run_lengths``); with ``rest_run_steps`` >= 1 a state of a longer run
        weighs ``rest_run_steps / rest_run`` of its weight (None or 0: no run cap).
    """
    moving = speed > NEAR_SPEED
    brake = logged_label[:, 0] <= DECISIVE_BRAKE * a_min
    steer = np.abs(logged_label[:, 1] - u_nom[:, 1]) >= DECISIVE_STEER * omega_max
    nearest = metrics.nearest_ahead(ray_ranges, ahead)
    near = nearest < NEAR_RANGE
    hold = ~moving & (nearest < HOLD_RANGE)
    decisive = (moving & (brake | near)) | steer | hold
    rest = (speed < REST_SPEED) & ~decisive
    weight = np.where(decisive, decisive_weight, np.where(rest, rest_weight, 1.0))
    if rest_run is not None and rest_run_steps > 0:
        weight = weight * np.where(rest_run > rest_run_steps, rest_run_steps / np.maximum(rest_run, 1), 1.0)
    return weight, decisive, rest


def log_ranges(ray_ranges: np.ndarray) -> np.ndarray:
    """(B, N) log of the ray ranges clipped to [RANGE_MIN, RANGE_MAX] m (no hit: RANGE_MAX)."""
    r = np.where(np.isfinite(ray_ranges), ray_ranges, RANGE_MAX)
    return np.log(np.clip(r, RANGE_MIN, RANGE_MAX)).astype(np.float32)


def human_in_robot_frame(x: np.ndarray, track: np.ndarray, stride_s: float) -> np.ndarray:
    """(B, 4) the human's position p_RH and velocity in the robot frame R (x forward, y left) at t, divided by
    ``HUMAN_SCALE`` (5 m, 5 m, 1.5 m/s, 1.5 m/s), so the target's squared error is of the order of the other losses'.

    Args:
        x: (B, 4) robot state (px, py, psi, v) in W. track: (B, 4, 2) the human's positions in W at t-3D .. t.
        stride_s: D, s (the velocity is (p_t - p_{t-D}) / D, in W, rotated into R).
    """
    c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
    R_RW = np.stack([np.stack([c, s], 1), np.stack([-s, c], 1)], 1)  # rotates W vectors into R
    p_RH = np.einsum("bij,bj->bi", R_RW, track[:, -1] - x[:, :2])
    v_R = np.einsum("bij,bj->bi", R_RW, (track[:, -1] - track[:, -2]) / stride_s)
    return (np.concatenate([p_RH, v_R], axis=1) / HUMAN_SCALE).astype(np.float32)


def human_columns(box_px: np.ndarray, width: int) -> np.ndarray:
    """(..., W) float32 1 where image column j (spanning u in [j, j + 1) px) overlaps the box's [u_left, u_right],
    else 0 (all 0 where the box is NaN: the human not visible), from boxes (..., 4) (u_left, u_right, v_top, v_bottom) px."""
    box = np.asarray(box_px, dtype=np.float64)
    j = np.arange(width, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return ((j < box[..., 1:2]) & (j + 1.0 > box[..., 0:1])).astype(np.float32)


def _gather(tables: list[TeacherRows], dataset: np.ndarray, rows: np.ndarray) -> tuple[StateRows, dict[str, np.ndarray]]:
    """The cached rows and columns of states (dataset[i], rows[i]), in that order."""
    n = rows.size
    parts: dict[str, np.ndarray] = {}
    fields_: dict[str, np.ndarray] = {}
    for d in np.unique(dataset):
        at = np.flatnonzero(dataset == d)
        t, r = tables[int(d)], rows[at]
        sr = t.get(r)
        cols = {"u_nom": t.u_nom[r], "speed": t.speed[r], "ray_ranges": t.ray_ranges[r], "rest_run": t.rest_run[r],
                "human": human_in_robot_frame(t.x[r], t.human_track[r], t.stride_s), "human_seen": t.human_seen[r]}
        for name, value in {**sr.__dict__, **cols}.items():
            store = parts if name in sr.__dict__ else fields_
            if name not in store:
                store[name] = np.empty((n, *value.shape[1:]), dtype=value.dtype)
            store[name][at] = value
    return StateRows(**parts), fields_


def batch_targets(batch, tables: list[TeacherRows], grid: np.ndarray | None, rng: np.random.Generator, *, fresh: int, infeasible: str,
                  logged_share: float, decisive_weight: float, rest_weight: float, u_min: np.ndarray, u_max: np.ndarray,
                  rest_run_steps: int = 0) -> dict[str, np.ndarray]:
    """The targets of a batch (a ``data.StateBlock``) of B states.

    ``fresh`` > 0: the logged u_nom and ``fresh`` new candidates per state, labelled from the cached rows;
    ``fresh`` = 0: the batch's stored samples and labels, plus the logged u_nom with the fallback label for an
    infeasible state (which has no stored sample). Returns numpy arrays: ``u``, ``u_safe`` (P, 2),
    ``sample_state`` (P,), ``u_lo`` and ``u_hi`` (P, 2) (the sample's state's realisable box), ``sample_weight`` (P,), ``state_weight`` (B,) (0 where ``infeasible='drop'``
    discards the state), ``decisive`` and ``rest`` (B,) bool, ``grid_admissible`` and ``grid_mask`` (B, Q) on the action
    ``grid`` (left out where ``grid`` is None: only the safe-set head's set loss reads them, and they cost a third of
    the targets), ``log_range`` (B, N), ``human`` (B, 4), ``human_seen`` (B,).
    """
    n_states = len(batch)
    rows, cols = _gather(tables, batch.dataset, batch.rows)
    u_nom = cols["u_nom"]
    if fresh > 0:
        cand = draw_fresh(rows, u_nom, fresh, u_min, u_max, rng)
        u = np.concatenate([u_nom[:, None], cand], axis=1).reshape(-1, 2)
        state = np.repeat(np.arange(n_states), fresh + 1)
        u_safe = label(rows, u, state)
    else:
        u, u_safe, state = batch.u, batch.u_safe, batch.sample_state
        missing = np.flatnonzero((np.bincount(state, minlength=n_states) == 0) & ~rows.feasible)
        if infeasible == "fallback" and missing.size:
            u = np.concatenate([u, u_nom[missing]])
            u_safe = np.concatenate([u_safe, rows.fallback[missing]])
            state = np.concatenate([state, missing])
            order = np.argsort(state, kind="stable")
            u, u_safe, state = u[order], u_safe[order], state[order]
    counts = np.bincount(state, minlength=n_states)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    logged = np.zeros(state.size, dtype=bool)
    logged[first[counts > 0]] = True
    logged_label = np.asarray(u_nom, dtype=np.float64).copy()
    has = counts > 0
    logged_label[has] = u_safe[first[has]]
    weight, decisive, rest = state_weights(rows, cols["speed"], u_nom, logged_label, cols["ray_ranges"], tables[0].ahead,
                                           float(u_min[0]), float(u_max[1]), decisive_weight, rest_weight, cols["rest_run"], rest_run_steps)
    if infeasible == "drop":
        weight = np.where(rows.feasible, weight, 0.0)
    n_s = counts[state]
    if logged_share > 0.0:
        share = np.where(logged, np.where(n_s > 1, logged_share, 1.0), (1.0 - logged_share) / np.maximum(n_s - 1, 1))
    else:
        share = np.ones(state.size)
    out = {
        "u": np.asarray(u, dtype=np.float32),
        "u_safe": np.asarray(u_safe, dtype=np.float32),
        "sample_state": np.asarray(state, dtype=np.int64),
        "u_lo": rows.u_lo[state].astype(np.float32),
        "u_hi": rows.u_hi[state].astype(np.float32),
        "sample_weight": (weight[state] * share).astype(np.float32),
        "state_weight": weight.astype(np.float32),
        "decisive": decisive,
        "rest": rest,
        "log_range": log_ranges(cols["ray_ranges"]),
        "human": cols["human"],
        "human_seen": cols["human_seen"],
    }
    if grid is not None:
        out["grid_admissible"], out["grid_mask"] = admissible_grid(rows, grid)
    return out
