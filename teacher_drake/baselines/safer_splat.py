"""SAFER-Splat-like baseline: a second-order CBF-QP over ellipse primitives of the whole static map.

The original (SAFER-Splat, Chen et al. 2024) filters a double integrator's
acceleration against every Gaussian of a splat map near the robot: the barrier is
the robot's distance to each Gaussian's ellipsoid, of relative degree two, so the
condition is h'' + (alpha1 + alpha2) h' + alpha1 alpha2 h >= 0, solved as a QP.

Here the ellipses are ``ellipses.cover_scene`` of the exact footprints (every
obstacle of the map, seen through walls and outside the camera's view, as the
published baseline sees its whole map) plus the human's footprint circle at its
true position now (``obs.privileged.human_track[-1]``), with no velocity (the map
is static). For the unicycle, the barrier of primitive i is the exact signed
distance from the robot centre p to ellipse i minus the robot radius,
h_i = d_i(p) - r. With e = (cos psi, sin psi) and e_perp = (-sin psi, cos psi),

    h' = v n.e,    h'' = a n.e + v omega n.e_perp + v^2 e^T Hess(d) e,

(n the outward normal at the closest point, Hess(d) = kappa / (1 + kappa d) t t^T)
so the double integrator's condition becomes one row linear in u = (a, omega):

    G_i = (n.e, v n.e_perp),   b_i = -(v^2 e^T Hess(d) e + (alpha1 + alpha2) v n.e + alpha1 alpha2 h_i).

The robot centre is used, not a point ahead of the axle: with (a, omega) as inputs
the centre's acceleration a e + v omega e_perp is already of relative degree two in
both, and full rank for v > 0 (a point ahead would make omega relative degree one).
Rows of primitives farther than ``range_m`` are left out; at the defaults such a row
can never bind (``rows_beyond_range_slack``). The QP is ``qp.solve_cbf_qp``;
infeasible, the filter brakes as the teacher does (``qp.braking_fallback``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from teacher_drake.baselines.ellipses import MAX_PIECE_M, Ellipses, cover_scene, ellipse_distance
from teacher_drake.baselines.inputs import invalid_field
from teacher_drake.limits import RobotLimits
from teacher_drake.observation import Observation
from teacher_drake.cbf.qp import braking_fallback, solve_cbf_qp
from teacher_drake.world.scene import Scene
from teacher_drake.cbf.teacher import INTERVENE_TOL



@dataclass(frozen=True)
class SaferSplatConfig:
    """Primitives, barrier gains and range (SI units)."""

    alpha1: float = 1.5
    """Gain of h' >= -alpha1 h, 1/s. At most a_min / v_max in magnitude (2), so braking can hold v = alpha1 h."""
    alpha2: float = 1.5
    """Gain of the second-order condition, 1/s."""
    range_m: float = 4.0
    """Primitives whose surface may lie within this distance of the robot centre give rows, m."""
    max_piece_m: float = MAX_PIECE_M
    """Longest cell side when cutting polygon footprints into ellipses, m (``ellipses.cover_polygon``)."""
    limits: RobotLimits = field(default_factory=RobotLimits)
    """Robot radius and the QP box."""

    def __post_init__(self) -> None:
        for name in ("alpha1", "alpha2", "range_m", "max_piece_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"SaferSplatConfig.{name} must be > 0, got {getattr(self, name)}")


def barrier_rows(x: np.ndarray, ellipses: Ellipses, config: SaferSplatConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Second-order CBF rows of robot state ``x`` (4,) against ``ellipses``: (G (E, 2), b (E,), h (E,) m)."""
    x = np.asarray(x, float)
    px, py, psi, v = x
    v = max(v, 0.0)
    dist = ellipse_distance(np.array([px, py]), ellipses)
    e = np.array([np.cos(psi), np.sin(psi)])
    e_perp = np.array([-e[1], e[0]])
    n = dist.normal
    h = dist.d - config.limits.radius
    n_e = n @ e
    curv = np.einsum("i,eij,j->e", e, dist.hessian(), e)
    G = np.column_stack([n_e, v * (n @ e_perp)])
    b = -(v * v * curv + (config.alpha1 + config.alpha2) * v * n_e + config.alpha1 * config.alpha2 * h)
    return G, b, h


def rows_beyond_range_slack(config: SaferSplatConfig) -> bool:
    """Whether a primitive whose surface is farther than ``range_m`` can never bind at any speed and command.

    Its row has b <= (alpha1 + alpha2) v_max - alpha1 alpha2 (range - r) (the curvature term only lowers b),
    and |G u| <= max(|a_min|, a_max) + v_max omega_max for u in the box.
    """
    lim = config.limits
    b_max = (config.alpha1 + config.alpha2) * lim.v_max - config.alpha1 * config.alpha2 * (config.range_m - lim.radius)
    gu_max = max(-lim.a_min, lim.a_max) + lim.v_max * lim.omega_max
    return b_max < -gu_max


@dataclass(frozen=True)
class SplatStep:
    """One filtering step."""

    u_safe: np.ndarray
    """(2,) command sent."""
    feasible: bool
    intervened: bool
    min_h: float
    """Smallest h_i = d_i - r over the rows, m (+inf without rows)."""
    rows: int
    """Primitives within range (static and human)."""
    reason: str = ""
    """'' | 'infeasible' | 'non-finite input: <field>'."""

    def info(self) -> dict[str, Any]:
        return {"intervened": self.intervened, "feasible": self.feasible, "fallback": bool(self.reason), "reason": self.reason,
                "min_h": self.min_h, "rows": self.rows}


class SaferSplatFilter:
    """The SAFER-Splat-like baseline as a ``teacher_drake.policy.SafetyFilter`` (reads ``obs.privileged``).

    Args:
        scene: the scene whose footprints are covered by ellipses once, here.
        config: gains, range, fit and limits.
    """

    name = "safer-splat"
    reads_frames = False

    def __init__(self, scene: Scene, config: SaferSplatConfig = SaferSplatConfig()) -> None:
        self.config = config
        self.primitives = cover_scene(scene, config.max_piece_m)
        """The static map's ellipses, fitted once (``owner`` = obstacle index)."""

    def reset(self, trial: Any) -> None:
        """Nothing to reset: the map is fixed and the human is read from each observation."""

    def visible_primitives(self, p_W: np.ndarray, p_WH: np.ndarray, human_radius: float) -> Ellipses:
        """The static ellipses within ``range_m`` of ``p_W`` (2,) (by centre distance less the longer semi-axis),
        then the human's circle at ``p_WH`` (last)."""
        prim = self.primitives
        near = np.linalg.norm(prim.centers - p_W, axis=1) - prim.axes.max(axis=1) <= self.config.range_m
        human = Ellipses.circles(np.asarray(p_WH, float)[None], np.array([human_radius]))
        return Ellipses.concat([prim.take(near), human])

    def step(self, obs: Observation, u_nom: np.ndarray) -> SplatStep:
        """Filter one command. Wrong shapes raise ValueError; non-finite inputs brake fully (a_min, 0)."""
        cfg = self.config
        u_nom = np.asarray(u_nom, float)
        if u_nom.shape != (2,):
            raise ValueError(f"u_nom must have shape (2,), got {u_nom.shape}")
        priv = obs.privileged
        x = np.asarray(priv.x, float)
        p_WH = np.asarray(priv.human_track, float)[-1]
        bad = invalid_field(u_nom, x, p_WH, float(priv.human_radius))
        if bad:
            return SplatStep(np.array([cfg.limits.a_min, 0.0]), False, True, -np.inf, 0, f"non-finite input: {bad}")
        prims = self.visible_primitives(x[:2], p_WH, float(priv.human_radius))
        G, b, h = barrier_rows(x, prims, cfg)
        res = solve_cbf_qp(u_nom[None], G[None], b[None], cfg.limits.u_min, cfg.limits.u_max)
        if res.ok[0]:
            u, reason = res.u[0], ""
        else:
            u, reason = braking_fallback(G, b, cfg.limits.u_min, cfg.limits.u_max, omega_nom=float(u_nom[1])), "infeasible"
        intervened = bool(np.abs(u - u_nom).max() > INTERVENE_TOL)
        return SplatStep(u, bool(res.ok[0]), intervened, float(h.min()) if h.size else np.inf, len(h), reason)

    def filter(self, obs: Observation, u_nom: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """(2,) safe command and info (``intervened``, ``feasible``, ``fallback``, ``reason``, ``min_h``, ``rows``)."""
        step = self.step(obs, u_nom)
        return step.u_safe, step.info()


def for_world(world, **overrides) -> SaferSplatFilter:
    """The filter matched to ``world``: its scene and robot limits."""
    return SaferSplatFilter(world.scene, SaferSplatConfig(limits=world.config.limits, **overrides))
