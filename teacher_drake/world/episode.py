"""Point-goal episodes and their metrics, shared by evaluation, baselines and data collection.

An episode runs one trial with a nominal policy and (optionally) a safety filter.
Outcome: 'success' (within ``goal_tolerance_m`` of the goal, 1 m, before any
collision and before ``time_limit_s``, 50 s), 'S' (static collision), 'D'
(collision with the human; when both happen in the same step the outcome is
'D', the graver one) or 'TO' (timeout). A caller may add its own ending (``run_episode``'s
``stop_when``: collection ends a rollout whose robot stands still); evaluation adds none, so its
outcomes are exactly these four.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from teacher_drake.policy import NominalPolicy, SafetyFilter, reads_frames
from teacher_drake.world.scenarios import Trial
from teacher_drake.world.simulation import StepRecord, World

OUTCOMES = ("success", "S", "D", "TO")


@dataclass(frozen=True)
class EpisodeResult:
    """One finished episode. Per-step arrays have one row per control step taken (T)."""

    trial: Trial
    policy: str
    """Nominal policy name."""
    filter: str
    """Safety filter name, 'none' without one."""
    outcome: str
    """'success' | 'S' | 'D' | 'TO', or the label ``run_episode``'s ``stop_when`` ended the episode with."""
    time_s: float
    """Simulated time at the end of the episode, s."""
    min_distance_m: float
    """Smallest robot surface distance to any obstacle or the human over the episode, m."""
    min_static_m: float
    """Smallest robot-static surface distance, m."""
    min_human_m: float
    """Smallest robot-human surface distance, m."""
    path: np.ndarray
    """(T+1, 4) robot state (px, py, psi, v) in W from reset on."""
    human_path: np.ndarray
    """(T+1, 2) human position in W, m."""
    u_nom: np.ndarray
    """(T, 2) nominal commands (a m/s^2, omega rad/s)."""
    u_safe: np.ndarray
    """(T, 2) commands sent to the world (the filter's output, or u_nom without a filter)."""
    interventions: np.ndarray
    """(T,) bool: the filter changed the command (its ``intervened`` flag)."""
    feasible: np.ndarray
    """(T,) bool: the filter's QP was feasible (True without a filter)."""
    records: tuple[StepRecord, ...] | None = None
    """Every step's record, when ``run_episode(record=True)``."""

    @property
    def success(self) -> bool:
        return self.outcome == "success"


def step_outcome(record: StepRecord, config) -> str | None:
    """How the episode ends after this step ('D', 'S', 'success', 'TO'), or None while it goes on.

    A human collision outranks a static one in the same step; a collision outranks reaching the goal.
    ``config`` is the world's ``WorldConfig``.
    """
    if record.collision_human:
        return "D"
    if record.collision_static:
        return "S"
    if record.goal_distance_m <= config.goal_tolerance_m:
        return "success"
    if record.t_s >= config.time_limit_s - 1e-9:
        return "TO"
    return None


def run_episode(
    world: World,
    trial: Trial,
    policy: NominalPolicy,
    safety_filter: SafetyFilter | None = None,
    record: bool = False,
    *,
    on_step: Callable[[StepRecord], None] | None = None,
    stop_when: Callable[[StepRecord], str | None] | None = None,
) -> EpisodeResult:
    """Run ``trial`` in ``world`` until success, a collision or the time limit.

    Args:
        world: the world (its config sets the time limit and goal tolerance).
        trial: the set-up.
        policy: nominal policy, asked every control step.
        safety_filter: filters the nominal command; None runs the nominal policy alone.
        record: keep every StepRecord (frames included) in the result.
        on_step: called with each StepRecord (live views, video).
        Frames are rendered when the policy or the filter reads them (``policy.reads_frames``) or
        when ``record`` or ``on_step`` may; otherwise the episode's frames stay black, unrendered
        (the same episode: nothing that acts reads them).
        stop_when: an extra ending, asked after the episode's own rules (``step_outcome``) found none:
            a returned label ends the episode with that outcome (collection's 'at_rest'); None goes on.
    """
    cfg = world.config
    obs = world.reset(trial, render=record or on_step is not None or reads_frames(policy) or reads_frames(safety_filter))
    policy.reset(trial)
    if safety_filter is not None:
        safety_filter.reset(trial)
    max_steps = int(round(cfg.time_limit_s / cfg.history.control_period_s))
    path = [obs.privileged.x.copy()]
    human_path = [obs.privileged.human_track[-1].copy()]
    u_noms, u_safes, interventions, feasible, records = [], [], [], [], []
    min_static, min_human = np.inf, np.inf
    outcome = "TO"
    rec: StepRecord | None = None
    if np.linalg.norm(obs.privileged.x[:2] - np.asarray(trial.goal)) <= cfg.goal_tolerance_m:
        outcome = "success"
        max_steps = 0
        min_static, min_human = world.robot_distances()  # no step taken: the start's clearance (else it would stay inf)
    for _ in range(max_steps):
        u_nom = np.asarray(policy.act(obs), float).reshape(2)
        if safety_filter is None:
            u_safe, info = u_nom, {}
        else:
            u_safe, info = safety_filter.filter(obs, u_nom)
            u_safe = np.asarray(u_safe, float).reshape(2)
        rec = world.step(u_safe)
        obs = rec.observation
        u_noms.append(u_nom)
        u_safes.append(u_safe)
        interventions.append(bool(info.get("intervened", False)))
        feasible.append(bool(info.get("feasible", True)))
        path.append(rec.x)
        human_path.append(rec.p_WH)
        min_static, min_human = min(min_static, rec.d_static_m), min(min_human, rec.d_human_m)
        if record:
            records.append(rec)
        if on_step is not None:
            on_step(rec)
        ended = step_outcome(rec, cfg)
        if ended is None and stop_when is not None:
            ended = stop_when(rec)
        if ended is not None:
            outcome = ended
            break
    return EpisodeResult(
        trial=trial,
        policy=str(getattr(policy, "name", type(policy).__name__)),
        filter="none" if safety_filter is None else str(getattr(safety_filter, "name", type(safety_filter).__name__)),
        outcome=outcome,
        time_s=float(rec.t_s) if rec is not None else 0.0,
        min_distance_m=float(min(min_static, min_human)),
        min_static_m=float(min_static),
        min_human_m=float(min_human),
        path=np.array(path),
        human_path=np.array(human_path),
        u_nom=np.array(u_noms).reshape(-1, 2),
        u_safe=np.array(u_safes).reshape(-1, 2),
        interventions=np.array(interventions, bool),
        feasible=np.array(feasible, bool),
        records=tuple(records) if record else None,
    )


def episode_metrics(results: Sequence[EpisodeResult], time_limit_s: float = 50.0) -> dict[str, float]:
    """Aggregate metrics over episodes (all fractions in [0, 1]).

    - ``SR``: success rate.
    - ``CFR``: collision-free rate, fraction with neither S nor D.
    - ``margin_m``: mean minimum surface distance, failed (not successful) trials counted as 0, m.
    - ``T_s``: mean episode time, failed trials counted at ``time_limit_s`` (pass the world's
      ``WorldConfig.time_limit_s``; 50 s is only its default), s.
    - ``S``, ``D``, ``TO``: fractions of each failure.
    - ``n``: number of episodes; ``intervention_rate``: share of steps the filter intervened.
    """
    if not results:
        raise ValueError("episode_metrics needs at least one result")
    outcomes = np.array([r.outcome for r in results])
    success = outcomes == "success"
    steps = sum(len(r.interventions) for r in results)
    return {
        "n": float(len(results)),
        "SR": float(success.mean()),
        "CFR": float(np.mean((outcomes != "S") & (outcomes != "D"))),
        "margin_m": float(np.mean([max(r.min_distance_m, 0.0) if r.success else 0.0 for r in results])),
        "T_s": float(np.mean([r.time_s if r.success else time_limit_s for r in results])),
        "S": float(np.mean(outcomes == "S")),
        "D": float(np.mean(outcomes == "D")),
        "TO": float(np.mean(outcomes == "TO")),
        "intervention_rate": float(sum(int(r.interventions.sum()) for r in results) / steps) if steps else 0.0,
    }
