"""The privileged teacher: observation model -> DP-CBF rows -> exact CBF-QP.

Per state, the rows are action-independent and computed once (``Teacher.constraints``):
one DP-CBF row per ray disc (static geometry) and one margin-tightened row for the
human when seen,

    Lf h_i + Lg h_i u >= -alpha h_i   <=>   G_i u >= b_i,  G_i = Lg h_i,  b_i = -Lf h_i - alpha h_i,

inside the state's action box: a_min <= a <= a_max and |omega| <= omega_max intersected with
what one control period T can realise given that the speed is clipped to [0, v_max],
-v/T <= a <= (v_max - v)/T (``TeacherConfig.action_box``). A label is therefore a command
the plant executes as written; a state that needs more (reversing at rest) is infeasible.
Then any number of commands are filtered against them: one online (``Teacher.filter``,
with the braking fallback when infeasible) or millions offline (``Teacher.relabel``,
infeasible samples flagged for the dataset to discard).

Online, ``Teacher.filter`` takes one state at a time (every control step of collection and
evaluation): its rows are built for that one state without the batch's broadcasting and checks
(the inputs are checked once, at the top) and its QP goes straight to the compiled kernel. It does
the batched path's arithmetic in the same order, so its answer is the same bit for bit;
``Teacher.filter_batched`` keeps that path (a one-state ``PrivilegedBatch`` through
``constraints`` and ``solve_cbf_qp``) as the reference the tests hold it to.

Row layout of every (B, M) array: rows 0..n_rays-1 are the rays in bearing order,
row n_rays the human. Masked rows (no hit, human unseen) have G = 0, b = -inf, h = +inf.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from teacher_drake.cbf.barriers import N_PARAMS, DPCBFParams, _evaluator, dpcbf_terms, human_terms
from teacher_drake.limits import RobotLimits
from teacher_drake.observation import Observation, PrivilegedObservation
from teacher_drake.cbf.perception import estimate_human, history_ages, human_seen, ray_discs
from teacher_drake.cbf.qp import _solve_one, braking_fallback, solve_cbf_qp, solve_cbf_qp_indexed

ACTIVE_TOL = 1e-9
"""A row is active when G_i u - b_i <= ACTIVE_TOL (1 + |b_i|), m/s^2."""
INTERVENE_TOL = 1e-9
"""The filter intervened when max |u_safe - u_nom| exceeds this (m/s^2 or rad/s)."""


@dataclass(frozen=True)
class TeacherConfig:
    """The teacher's observation model, barrier and QP (SI units)."""

    n_rays: int = 32
    """N: static-geometry bearings across the camera's horizontal field of view."""
    fov_rad: float = 1.9198621771937625
    """Camera horizontal field of view, rad (110 deg, the default camera's ``CameraConfig.fov_x_deg``);
    bearings lie in [-fov/2, fov/2]."""
    ray_disc_radius: float = 0.05
    """Radius of the disc placed behind each ray hit, m."""
    alpha: float = 1.0
    """Linear class-K gain of the CBF condition h' >= -alpha h, 1/s."""
    beta: float = 1.0
    """Human margin, in standard deviations of h: h~ = h - beta sigma_h."""
    sigma_par: float = 0.3
    """Std of the human velocity estimate along its direction of motion, m/s."""
    sigma_perp: float = 0.1
    """Std of the human velocity estimate across its direction of motion, m/s (<= sigma_par)."""
    human_radius: float = 0.3
    """Human footprint radius where a batch carries none, m."""
    static_clearance: float = 0.10
    """Clearance beyond contact the teacher keeps from static geometry, m: at rest the static barrier's zero lies where
    the robot's disc is this far from a ray hit. 0.10 m since issue 36 (before: 0.015 m, the published (s - 1) x (robot
    radius + ray disc radius) with s = 1.05, the robot radius 0.25 m and the disc 0.05 m): on 60 lobby validation trials
    per nominal the 1.5 cm teacher hit a wall in 8.3 % of ``forward`` and 1.7 % of ``il`` trials, every clearance from
    5 cm on in none, with SR and CFR unchanged within their intervals (docs/teacher.md), and a student's stopping
    error gets room that 1.5 cm does not give it."""
    human_clearance: float = 0.025
    """Clearance beyond contact the teacher keeps from the human, m (before the margin beta sigma_h): 0.025 m = the
    published (s - 1) x (robot radius + human radius) for the world's 0.25 m human."""
    limits: RobotLimits = field(default_factory=RobotLimits)
    """Robot radius, the QP's box a_min <= a <= a_max, |omega| <= omega_max, and v_max (the speed clip
    that, with ``control_period_s``, narrows the box per state: ``action_box``)."""
    barrier: DPCBFParams = field(default_factory=DPCBFParams)
    """DP-CBF shape and regularisation."""
    control_period_s: float = 0.1
    """T: the command is held for one control period (the world's ``HistoryConfig.control_period_s``), s;
    bounds the acceleration to what T can realise, -v/T <= a <= (v_max - v)/T (v_max: ``limits.v_max``)."""

    def __post_init__(self) -> None:
        if self.n_rays < 1:
            raise ValueError(f"TeacherConfig.n_rays must be >= 1, got {self.n_rays}")
        if not 0.0 < self.fov_rad < 2.0 * np.pi:
            raise ValueError(f"TeacherConfig.fov_rad must lie in (0, 2 pi), got {self.fov_rad}")
        for name in ("ray_disc_radius", "alpha", "human_radius", "control_period_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"TeacherConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("static_clearance", "human_clearance"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise ValueError(f"TeacherConfig.{name} must be a finite clearance >= 0 m, got {getattr(self, name)}")
        if not (self.beta >= 0.0 and 0.0 <= self.sigma_perp <= self.sigma_par):
            raise ValueError(f"TeacherConfig needs beta >= 0 and 0 <= sigma_perp <= sigma_par: {self}")

    @property
    def u_min(self) -> np.ndarray:
        """(2,) lower box corner (``RobotLimits.u_min``)."""
        return self.limits.u_min

    @property
    def u_max(self) -> np.ndarray:
        """(2,) upper box corner (``RobotLimits.u_max``)."""
        return self.limits.u_max

    def action_box(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, 2) lower and upper corners of the box of realisable commands at speeds ``v`` (B,) m/s
        (``RobotLimits.action_box`` over this config's control period)."""
        return self.limits.action_box(v, self.control_period_s)

    def barrier_radius(self, contact: np.ndarray | float, clearance: float) -> np.ndarray | float:
        """The combined radius r (m) handed to the DP-CBF for a contact distance ``contact`` (robot radius + obstacle
        radius, m) and a ``clearance`` (m): the barrier's safety radius R_s = s r then equals contact + clearance,
        so at rest the teacher stops ``clearance`` beyond contact (the parabola's shape s is kept)."""
        return (contact + clearance) / self.barrier.s

    def ray_bearings(self) -> np.ndarray:
        """(n_rays,) bearings relative to the heading, rad, evenly spaced over the field of view (CCW positive)."""
        if self.n_rays == 1:
            return np.zeros(1)
        return np.linspace(-0.5 * self.fov_rad, 0.5 * self.fov_rad, self.n_rays)


LEGACY_CLEARANCES = {"static_clearance": 0.015, "human_clearance": 0.025}
"""The clearances a recorded teacher config written before the fields existed (issue 36) was collected with, m."""


def recorded_teacher_config(recorded, source: str = "dataset.json config.teacher") -> "TeacherConfig":
    """The ``TeacherConfig`` a dataset's ``config.teacher`` record describes; a record without the clearance fields
    (written before they existed) gets the clearances it was collected with (``LEGACY_CLEARANCES``), not today's
    defaults. ``teacher_drake.config.ConfigError`` for unknown keys or wrong types."""
    from teacher_drake.config import from_dict

    return from_dict(TeacherConfig, {**LEGACY_CLEARANCES, **recorded}, source=source)


def teacher_config_for(world, **overrides):
    """The ``TeacherConfig`` matched to ``world`` (a ``teacher_drake.world.simulation.World``, read by attribute only):
    its ray count, its camera's horizontal field of view, its limits (v_max included) and its control period;
    ``overrides`` are further ``TeacherConfig`` fields (e.g. ``beta=0.0``)."""
    return TeacherConfig(
        n_rays=world.config.n_rays,
        fov_rad=float(np.deg2rad(world.camera.fov_x_deg)),
        limits=world.config.limits,
        control_period_s=world.config.history.control_period_s,
        **overrides,
    )


@dataclass(frozen=True)
class PrivilegedBatch:
    """B privileged observations stacked (fields as in ``PrivilegedObservation``, with a leading B)."""

    x: np.ndarray
    """(B, 4) robot state in W."""
    ray_bearings: np.ndarray
    """(B, N) ray bearings relative to the heading, rad."""
    ray_ranges: np.ndarray
    """(B, N) hit distances, m (inf = no hit)."""
    human_track: np.ndarray
    """(B, 4, 2) human position in W at t-3D, t-2D, t-D, t, m."""
    human_visible: np.ndarray
    """(B, 3) bool, seen at t-2D, t-D, t."""
    stride_s: np.ndarray
    """(B,) D, s."""
    human_radius: np.ndarray | None = None
    """(B,) human radius, m; None: ``TeacherConfig.human_radius``."""
    history_age_s: np.ndarray | None = None
    """(B, 3) age of the history frames t-2D, t-D, t, s; None: evenly spaced (2D, D, 0)."""

    @classmethod
    def from_observations(cls, observations: Sequence[PrivilegedObservation]) -> PrivilegedBatch:
        """Stack privileged observations (all with the same number of rays)."""
        if not observations:
            raise ValueError("need at least one observation")

        def stack(name: str, dtype: type = np.float64) -> np.ndarray:
            values = [np.asarray(getattr(o, name), dtype=dtype) for o in observations]
            if len({v.shape for v in values}) != 1:
                raise ValueError(f"{name}: observations disagree in shape: {sorted({v.shape for v in values})}")
            return np.stack(values)

        ages = np.stack([history_ages(o.stride_s) if o.history_age_s is None else np.asarray(o.history_age_s, np.float64) for o in observations])
        if ages.shape != (len(observations), 3):
            raise ValueError(f"history_age_s must have shape (3,) per observation, got {ages.shape[1:]}")
        return cls(
            x=stack("x"),
            ray_bearings=stack("ray_bearings"),
            ray_ranges=stack("ray_ranges"),
            human_track=stack("human_track"),
            human_visible=stack("human_visible", np.bool_),
            stride_s=stack("stride_s"),
            human_radius=stack("human_radius"),
            history_age_s=ages,
        )

    def __len__(self) -> int:
        return int(np.asarray(self.x).shape[0])


@dataclass(frozen=True)
class Constraints:
    """Action-independent CBF rows of B states; M = n_rays + 1 (last row: the human)."""

    G: np.ndarray
    """(B, M, 2) Lg h (0 where masked)."""
    b: np.ndarray
    """(B, M) -Lf h - alpha h, m/s^2 (-inf where masked)."""
    h: np.ndarray
    """(B, M) barrier values (h~ for the human), m/s (+inf where masked)."""
    valid: np.ndarray
    """(B, M) bool: the row constrains the command."""
    sigma_h: np.ndarray
    """(B,) the human row's margin sigma_h, m/s (0 where unseen)."""
    u_min: np.ndarray
    """(B, 2) lower corner of each state's realisable action box (``TeacherConfig.action_box``)."""
    u_max: np.ndarray
    """(B, 2) upper corner of each state's realisable action box."""

    @property
    def min_h(self) -> np.ndarray:
        """(B,) smallest barrier value per state, m/s (+inf with no rows)."""
        return self.h.min(axis=1)


@dataclass(frozen=True)
class TeacherStep:
    """One online filtering step."""

    u_safe: np.ndarray
    """(2,) command sent (a m/s^2, omega rad/s)."""
    feasible: bool
    """The CBF-QP had a solution (False: ``u_safe`` is the braking fallback)."""
    intervened: bool
    """``u_safe`` differs from u_nom (box clipping included)."""
    active: np.ndarray
    """(M,) bool: rows holding with equality at ``u_safe`` (all False when infeasible)."""
    min_h: float
    """Smallest barrier value, m/s (+inf when nothing is in view)."""
    h: np.ndarray
    """(M,) barrier values (+inf where masked)."""
    reason: str = ""
    """Why the fallback was used: '' (it was not), 'infeasible' or 'non-finite input: <field>'."""

    def info(self) -> dict[str, Any]:
        """The ``SafetyFilter`` info dict."""
        return {
            "intervened": self.intervened,
            "feasible": self.feasible,
            "fallback": bool(self.reason),
            "reason": self.reason,
            "min_h": self.min_h,
            "active_rows": np.flatnonzero(self.active).tolist(),
        }


@dataclass(frozen=True)
class RelabelResult:
    """Teacher labels of many (state, candidate command) pairs."""

    u_safe: np.ndarray
    """(..., 2) filtered commands; NaN where infeasible."""
    feasible: np.ndarray
    """(...) bool; the dataset discards infeasible samples."""
    intervened: np.ndarray
    """(...) bool: the label differs from the candidate."""


class Teacher:
    """DP-CBF safety filter on privileged observations. Stateless; safe to share."""

    def __init__(self, config: TeacherConfig = TeacherConfig()) -> None:
        self.config = config

    def constraints(self, batch: PrivilegedBatch) -> Constraints:
        """CBF rows of every state in ``batch``, computed once and reusable for any number of commands."""
        cfg = self.config
        x = np.asarray(batch.x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 4:
            raise ValueError(f"x must have shape (B, 4), got {x.shape}")
        n_batch = x.shape[0]
        bearings = np.asarray(batch.ray_bearings, dtype=np.float64)
        for name in ("ray_bearings", "ray_ranges"):
            shape = np.shape(getattr(batch, name))
            if shape != (n_batch, cfg.n_rays):
                raise ValueError(f"{name} must have shape (B, n_rays) = ({n_batch}, {cfg.n_rays}), got {shape}")
        for name, shape in (("human_track", (n_batch, 4, 2)), ("human_visible", (n_batch, 3))):
            if np.shape(getattr(batch, name)) != shape:
                raise ValueError(f"{name} must have shape {shape}, got {np.shape(getattr(batch, name))}")
        if np.any(np.abs(bearings) > 0.5 * cfg.fov_rad + 1e-6):
            raise ValueError(f"ray_bearings must lie within the field of view +-{0.5 * cfg.fov_rad:.6f} rad")
        radius = cfg.human_radius if batch.human_radius is None else np.asarray(batch.human_radius, dtype=np.float64)
        if np.shape(radius) not in ((), (n_batch,)):
            raise ValueError(f"human_radius must have shape ({n_batch},), got {np.shape(radius)}")
        stride = np.asarray(batch.stride_s, dtype=np.float64)
        if stride.shape not in ((), (n_batch,)):
            raise ValueError(f"stride_s must have shape ({n_batch},), got {stride.shape}")
        discs = ray_discs(x, bearings, batch.ray_ranges, cfg.ray_disc_radius)
        ages = None if batch.history_age_s is None else np.asarray(batch.history_age_s, dtype=np.float64)
        if ages is not None and ages.shape != (n_batch, 3):
            raise ValueError(f"history_age_s must have shape ({n_batch}, 3), got {ages.shape}")
        human = estimate_human(batch.human_track, batch.human_visible, stride, ages)

        m = cfg.n_rays + 1
        G = np.zeros((n_batch, m, 2))
        b = np.full((n_batch, m), -np.inf)
        h = np.full((n_batch, m), np.inf)
        valid = np.zeros((n_batch, m), dtype=bool)
        valid[:, : cfg.n_rays] = discs.valid
        valid[:, cfg.n_rays] = human.seen
        sigma = np.zeros(n_batch)

        rows, cols = np.nonzero(discs.valid)
        if rows.size:
            static = dpcbf_terms(x[rows], discs.p_WO[rows, cols], np.zeros(2), cfg.barrier_radius(cfg.limits.radius + cfg.ray_disc_radius, cfg.static_clearance), cfg.barrier)
            self._fill(G, b, h, rows, cols, static.h, static.lf_h, static.lg_h)
        seen = np.flatnonzero(human.seen)
        if seen.size:
            r = cfg.barrier_radius(cfg.limits.radius + np.broadcast_to(radius, (n_batch,))[seen], cfg.human_clearance)
            # Fallback of a single sighting (v^ = 0): the covariance isotropic at its largest, sigma_par.
            sigma_perp = np.where(human.velocity_known[seen], cfg.sigma_perp, cfg.sigma_par)
            terms = human_terms(x[seen], human.p_WH[seen], human.v_WH[seen], r, cfg.sigma_par, sigma_perp, cfg.beta, cfg.barrier)
            self._fill(G, b, h, seen, np.full(seen.size, cfg.n_rays), terms.h, terms.lf_h, terms.lg_h)
            sigma[seen] = terms.sigma_h
        u_lo, u_hi = cfg.action_box(x[:, 3])
        return Constraints(G, b, h, valid, sigma, u_lo, u_hi)

    def _fill(self, G, b, h, rows, cols, h_val, lf, lg) -> None:
        G[rows, cols] = lg
        b[rows, cols] = -lf - self.config.alpha * h_val
        h[rows, cols] = h_val

    def relabel(self, constraints: Constraints, u_cand: np.ndarray, state_index: np.ndarray | None = None) -> RelabelResult:
        """Teacher labels of candidate commands, reusing each state's rows.

        Args:
            constraints: rows of B states (``Teacher.constraints``).
            u_cand: (B, K, 2) K candidates per state, or (P, 2) with ``state_index``.
            state_index: (P,) row of ``constraints`` each candidate belongs to.
        Returns:
            ``RelabelResult`` shaped like ``u_cand`` ((B, K) or (P,) leading dims).
        """
        u = np.asarray(u_cand, dtype=np.float64)
        n_states = constraints.G.shape[0]
        if state_index is None:
            if u.ndim != 3 or u.shape[0] != n_states or u.shape[2] != 2:
                raise ValueError(f"u_cand must have shape (B, K, 2) with B = {n_states}, got {u.shape} (or pass state_index)")
            lead = u.shape[:2]
            index = np.repeat(np.arange(n_states), u.shape[1])
            u = u.reshape(-1, 2)
        else:
            lead = u.shape[:1]
            index = np.asarray(state_index)
        res = solve_cbf_qp_indexed(u, constraints.G, constraints.b, index, constraints.u_min, constraints.u_max)
        moved = np.abs(res.u - u).max(axis=1) > INTERVENE_TOL
        return RelabelResult(res.u.reshape(lead + (2,)), res.ok.reshape(lead), (moved | ~res.ok).reshape(lead))

    def filter(self, obs: PrivilegedObservation, u_nom: np.ndarray) -> TeacherStep:
        """Filter one command online (the single-state path; ``filter_batched`` gives the same answer).

        Wrong shapes raise ``ValueError``. Non-finite values (a broken sensor, a NaN command) do not raise:
        the step returns full braking (a_min, 0) with ``feasible=False`` and the field named in ``reason``;
        an infeasible QP returns ``braking_fallback`` (full braking, least-violating yaw rate) over the
        static box: braking at a_min stops the robot soonest, and the plant clips the speed at 0.
        """
        u_nom, early = self._check_one(obs, u_nom)
        if early is not None:
            return early
        G, b, h, valid, lo, hi = self._rows_one(obs)
        # Inputs and rows are checked finite (``_check_one``, ``_rows_one``): the kernel needs none of the batch's checks.
        a, w, ok = _solve_one(u_nom[0], u_nom[1], G[None], b[None], 0, lo[0], lo[1], hi[0], hi[1])
        return self._step(G, b, h, valid, np.array([a, w]), bool(ok), u_nom)

    def filter_batched(self, obs: PrivilegedObservation, u_nom: np.ndarray) -> TeacherStep:
        """``filter`` through the batched path: a one-state ``PrivilegedBatch``, ``constraints``, ``solve_cbf_qp``
        with all their checks. The clear reference the single-state path is tested against."""
        u_nom, early = self._check_one(obs, u_nom)
        if early is not None:
            return early
        rows = self.constraints(PrivilegedBatch.from_observations([obs]))
        res = solve_cbf_qp(u_nom[None], rows.G, rows.b, rows.u_min, rows.u_max)
        return self._step(rows.G[0], rows.b[0], rows.h[0], rows.valid[0], res.u[0], bool(res.ok[0]), u_nom)

    def _check_one(self, obs: PrivilegedObservation, u_nom: np.ndarray) -> tuple[np.ndarray, TeacherStep | None]:
        """(u_nom as float64, None), or the braking step for non-finite input; ValueError for wrong shapes."""
        u_nom = np.asarray(u_nom, dtype=np.float64)
        if u_nom.shape != (2,):
            raise ValueError(f"u_nom must have shape (2,), got {u_nom.shape}")
        m = self.config.n_rays + 1
        bad = _non_finite_field(obs, u_nom)
        if bad:
            brake = np.array([self.config.limits.a_min, 0.0])
            return u_nom, TeacherStep(brake, False, True, np.zeros(m, dtype=bool), -np.inf, np.full(m, np.nan), f"non-finite input: {bad}")
        return u_nom, None

    def _step(self, G, b, h, valid, u, ok: bool, u_nom: np.ndarray) -> TeacherStep:
        """The ``TeacherStep`` of one state's rows and QP answer (the braking fallback when infeasible)."""
        if ok:
            active = valid & (G @ u - b <= ACTIVE_TOL * (1.0 + np.abs(b)))
            reason = ""
        else:
            u = braking_fallback(G, b, self.config.u_min, self.config.u_max, omega_nom=float(u_nom[1]))
            active = np.zeros(len(b), dtype=bool)
            reason = "infeasible"
        intervened = bool(np.abs(u - u_nom).max() > INTERVENE_TOL)
        return TeacherStep(u, ok, intervened, active, float(h.min()), h, reason)

    def _rows_one(self, obs: PrivilegedObservation):
        """Rows of one state, finite inputs assumed (``_check_one``): G (M, 2), b (M,), h (M,), valid (M,), box lo, hi (2,).

        The operations of ``constraints`` on a batch of one, in the same order, without its broadcasting and checks.
        """
        cfg = self.config
        n = cfg.n_rays
        x = np.asarray(obs.x, dtype=np.float64)
        bearings = np.asarray(obs.ray_bearings, dtype=np.float64)
        ranges = np.asarray(obs.ray_ranges, dtype=np.float64)
        track = np.asarray(obs.human_track, dtype=np.float64)
        visible = np.asarray(obs.human_visible, dtype=np.bool_)
        if x.shape != (4,) or bearings.shape != (n,) or ranges.shape != (n,):
            raise ValueError(f"x (4,), ray_bearings and ray_ranges (n_rays,) = ({n},) expected, got {x.shape}, {bearings.shape}, {ranges.shape}")
        if track.shape != (4, 2) or visible.shape != (3,):
            raise ValueError(f"human_track must have shape (4, 2) and human_visible (3,), got {track.shape} and {visible.shape}")
        if np.abs(bearings).max() > 0.5 * cfg.fov_rad + 1e-6:
            raise ValueError(f"ray_bearings must lie within the field of view +-{0.5 * cfg.fov_rad:.6f} rad")
        m = n + 1
        G = np.zeros((m, 2))
        b = np.full(m, -np.inf)
        h = np.full(m, np.inf)
        valid = np.zeros(m, dtype=bool)
        params = cfg.barrier.vector().reshape(1, N_PARAMS)
        # Static rays: a disc beyond each hit (perception.ray_discs).
        hit = np.isfinite(ranges)
        valid[:n] = hit
        cols = np.flatnonzero(hit)
        if cols.size:
            angle = x[2:3] + bearings
            reach = np.where(hit, ranges + cfg.ray_disc_radius, 0.0)
            p = x[None, 0:2] + reach[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
            radius = np.array([[cfg.barrier_radius(cfg.limits.radius + cfg.ray_disc_radius, cfg.static_clearance)]])
            hv, _, lf, lg = _evaluator("dpcbf", "auto")([x.reshape(1, 4), np.ascontiguousarray(p[cols]), np.zeros((1, 2)), radius, params], cols.size)
            G[cols] = lg
            b[cols] = -lf[:, 0] - cfg.alpha * hv[:, 0]
            h[cols] = hv[:, 0]
        # The human (perception.estimate_human for one state).
        if human_seen(visible):
            stride = float(obs.stride_s)
            age = history_ages(stride) if obs.history_age_s is None else np.asarray(obs.history_age_s, dtype=np.float64)
            j2 = 2 - int(np.argmax(visible[::-1]))
            a2 = age[j2]
            earlier = visible & (age > a2)
            known = bool(earlier.any())
            p2 = track[1 + j2]
            if known:
                j1 = 2 - int(np.argmax(earlier[::-1]))
                v = (p2 - track[1 + j1]) / (age[j1] - a2)
            else:
                v = np.zeros(2)
            p_hat = p2 + a2 * v
            if not (np.isfinite(p_hat).all() and np.isfinite(v).all()):  # history ages a denormal apart: as the batch, refuse
                raise ValueError("p_hat contains NaN or inf")
            r = np.array([[cfg.barrier_radius(cfg.limits.radius + float(obs.human_radius), cfg.human_clearance)]])
            unc = np.array([[cfg.sigma_par, cfg.sigma_perp if known else cfg.sigma_par, cfg.beta]])
            hv, _, lf, lg, _ = _evaluator("human", "auto")([x.reshape(1, 4), p_hat.reshape(1, 2), v.reshape(1, 2), r, params, unc], 1)
            G[n] = lg[0]
            b[n] = -lf[0, 0] - cfg.alpha * hv[0, 0]
            h[n] = hv[0, 0]
            valid[n] = True
        if not (np.isfinite(G).all() and (b < np.inf).all()):  # b < inf is False for NaN and +inf, True for the -inf pads
            raise ValueError("G contains NaN or inf, or b NaN or +inf (a barrier overflowed on extreme inputs)")
        lo, hi = cfg.action_box(x[3:4])
        return G, b, h, valid, lo[0], hi[0]


def _non_finite_field(obs: PrivilegedObservation, u_nom: np.ndarray) -> str:
    """Name of the first field holding a value the teacher cannot use, or ''."""
    checks = {
        "u_nom": np.all(np.isfinite(u_nom)),
        "x": np.all(np.isfinite(np.asarray(obs.x, dtype=np.float64))),
        "ray_bearings": np.all(np.isfinite(np.asarray(obs.ray_bearings, dtype=np.float64))),
        "ray_ranges": not np.any(~(np.asarray(obs.ray_ranges, dtype=np.float64) >= 0.0)),
        "human_track": np.all(np.isfinite(np.asarray(obs.human_track, dtype=np.float64))),
        "human_radius": np.isfinite(obs.human_radius) and obs.human_radius > 0.0,
        "stride_s": np.isfinite(obs.stride_s) and obs.stride_s > 0.0,
        "history_age_s": obs.history_age_s is None or bool(np.all(np.isfinite(np.asarray(obs.history_age_s, dtype=np.float64)))),
    }
    return next((name for name, ok in checks.items() if not ok), "")


class TeacherFilter:
    """The teacher as a ``teacher_drake.policy.SafetyFilter``: reads ``obs.privileged`` only."""

    name = "teacher"
    reads_frames = False

    def __init__(self, config: TeacherConfig = TeacherConfig()) -> None:
        self.teacher = Teacher(config)

    def reset(self, trial: Any) -> None:
        """Nothing to reset: the teacher keeps no state between steps (the history is in the observation)."""

    def filter(self, obs: Observation, u_nom: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """(2,) safe command and info (``intervened``, ``feasible``, ``fallback``, ``reason``, ``min_h``, ``active_rows``)."""
        step = self.teacher.filter(obs.privileged, u_nom)
        return step.u_safe, step.info()
