"""The privileged expert: a shortest path on the static map plus a pure-pursuit path tracker.

It reads the exact robot state (``obs.privileged.x``) and the scene's static
geometry, and ignores the human on purpose: the nominal policies of the
published evaluation do not reliably avoid people, and the expert exists to
label IL data for such policies. Everything is in the world frame W (m, rad).

Per step: the path from the robot's cell towards the goal (``planner.GoalField``)
up to ``lookahead_m``; the carrot is the farthest path point the robot can see
in straight line on the inflated map; the heading error e to it gives
omega = k_heading * e and v_target = cruise_speed * max(cos e, 0) (zero beyond
``turn_in_place_rad``: turn first, then drive); a = (v_target - v) / speed_tau_s.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from teacher_drake.limits import RobotLimits
from teacher_drake.nominal.base import speed_tracking_accel
from teacher_drake.world.robot import clip_command, wrap_angle
from teacher_drake.nominal.planner import GoalField, GridMap, PlannerConfig
from teacher_drake.world.scene import Scene, load_scene

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExpertConfig:
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    lookahead_m: float = 1.0
    """Path length searched for the carrot, m."""
    cruise_speed: float = 0.8
    """Speed on a straight path, m/s."""
    k_heading: float = 2.0
    """Yaw rate per rad of heading error, 1/s."""
    turn_in_place_rad: float = 1.0
    """Beyond this heading error the expert stops and turns, rad."""
    speed_tau_s: float = 0.3
    """Speed-tracking time constant, s."""

    def __post_init__(self) -> None:
        if self.lookahead_m <= 0 or self.cruise_speed <= 0 or self.k_heading <= 0 or self.speed_tau_s <= 0:
            raise ValueError(f"invalid expert config: {self}")


class ExpertPolicy:
    """Privileged planner + tracker. ``scene`` defaults to the trial's scene, loaded by name at reset."""

    name = "expert"
    reads_frames = False

    def __init__(self, config: ExpertConfig = ExpertConfig(), limits: RobotLimits = RobotLimits(), scene: Scene | None = None):
        self.config = config
        self.limits = limits
        self._scene = scene
        self._maps: dict[str, GridMap] = {}
        self._field: GoalField | None = None

    def grid_map(self, scene_name: str) -> GridMap:
        """The inflated grid of the given scene, else of the scene ``scene_name`` loaded by name (cached)."""
        if scene_name not in self._maps:
            scene = self._scene if self._scene is not None else load_scene(scene_name)[0]
            self._maps[scene_name] = GridMap(scene, self.limits.radius, self.config.planner)
        return self._maps[scene_name]

    def reset(self, trial) -> None:
        """Plan to ``trial.goal`` (W, m) on the map of ``trial.scene``."""
        if self._scene is not None and trial.scene != self._scene.name:
            raise ValueError(f"expert built for scene {self._scene.name!r} got a trial of {trial.scene!r}")
        grid = self.grid_map(trial.scene)
        self._field = grid.plan_to(np.asarray(trial.goal, dtype=float))
        if not np.isfinite(self._field.cost[grid.nearest_free(np.asarray(trial.start, dtype=float)[:2])]):
            _log.warning("trial %s/%d: goal unreachable on the inflated map; tracking the nearest reachable cell", trial.scene, trial.index)

    @property
    def goal_field(self) -> GoalField:
        if self._field is None:
            raise RuntimeError("ExpertPolicy.act called before reset(trial)")
        return self._field

    def carrot(self, p_W: np.ndarray) -> np.ndarray:
        """The point (2,) in W the tracker steers at from robot position p_W, m."""
        goal_field = self.goal_field
        path = goal_field.path_from(p_W, self.config.lookahead_m)
        grid = goal_field.grid
        for point in path[:0:-1]:  # farthest first
            if grid.segment_free(p_W, point):
                return point
        return path[min(1, len(path) - 1)]

    def act(self, obs) -> np.ndarray:
        px, py, psi, v = np.asarray(obs.privileged.x, dtype=float)
        p_W = np.array([px, py])
        target = self.carrot(p_W)
        error = float(wrap_angle(np.arctan2(target[1] - py, target[0] - px) - psi))
        cfg = self.config
        v_target = 0.0 if abs(error) > cfg.turn_in_place_rad else cfg.cruise_speed * max(np.cos(error), 0.0)
        a = speed_tracking_accel(v_target, v, cfg.speed_tau_s, self.limits)
        return clip_command(np.array([a, cfg.k_heading * error]), self.limits)
