"""The walking human's motion (pure numpy): a route follower that varies its speed, wobbles, pauses
and steers around static geometry by itself.

The human does not react to a moving robot, so for a given trial its motion is
the same whatever policy or filter drives the robot until the robot stops in its
way: a robot at rest is, to a pedestrian, one more obstacle to walk around
(``step(..., stopped_robot=...)``), so a filter that stops for a person is not
walked into from the front. A person does not swerve for a robot still driving
at them, nor see one coming from behind. It stands at ``waypoints[0]``
until ``start_delay_s``, then walks the route at a speed that changes smoothly
around ``speed_mps``, stops during ``pauses`` and stands at the end of the
route. Speed changes are bounded by an acceleration, heading changes by a yaw
rate, so motion is never constant-velocity and a stale estimate really is stale.

Positions p_WH are the human's footprint centre in W, m; headings in rad from +x_W.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from teacher_drake.world.human_body import HumanBody
from teacher_drake.world.robot import wrap_angle
from teacher_drake.world.scene_geometry import Footprints

BEHAVIOURS = ("crossing", "head_on", "overtaking", "standing_start")
"""Encounter kinds the scenario sampler builds (see ``teacher_drake.world.scenarios``)."""

ACCEL_MAX = 1.0
"""Bound on the human's speed change, m/s^2."""
YAW_RATE_MAX = 2.0
"""Bound on the human's heading change, rad/s."""
WAYPOINT_REACHED_M = 0.4
AVOID_LOOKAHEAD_M = 1.0
"""How far ahead the human looks for static geometry to steer around, m."""
AVOID_MARGIN_M = 0.35
"""Clearance beyond its radius the human keeps from static geometry, m."""
_N_WAVES = 3


def _norm(v: np.ndarray) -> float:
    """|v| of a float64 vector: ``np.linalg.norm``'s own arithmetic (sqrt of v . v), without its dispatch (hot loop)."""
    return math.sqrt(v.dot(v))


@dataclass(frozen=True)
class HumanBehavior:
    """Everything that determines one trial's human: route, timing, speed profile and body."""

    kind: str
    """One of BEHAVIOURS."""
    waypoints: tuple[tuple[float, float], ...]
    """Route in W, m; the human starts at the first point."""
    start_delay_s: float
    """The human stands at the first waypoint until this time, s."""
    speed_mps: float
    """Nominal walking speed, m/s (0.8-1.6)."""
    speed_variation: float = 0.15
    """Relative amplitude of the smooth speed changes."""
    pauses: tuple[tuple[float, float], ...] = ()
    """(start s, duration s) of stops along the way."""
    heading_wobble_rad: float = 0.12
    """Amplitude of the smooth heading deviation from the route, rad."""
    motion_seed: int = 0
    """Seeds the speed and heading variations."""
    body: HumanBody = field(default_factory=HumanBody)

    def __post_init__(self) -> None:
        if self.kind not in BEHAVIOURS:
            raise ValueError(f"human behaviour {self.kind!r}: expected one of {BEHAVIOURS}")
        if len(self.waypoints) < 1:
            raise ValueError("a human route needs at least one waypoint")
        if not 0.0 <= self.speed_mps <= 2.5:
            raise ValueError(f"human speed {self.speed_mps} m/s outside [0, 2.5]")


@dataclass
class HumanState:
    """The human at one instant (mutable, owned by HumanWalker)."""

    t: float
    p_WH: np.ndarray
    """(2,) position in W, m."""
    heading: float
    """Facing direction, rad from +x_W."""
    speed: float
    """m/s along ``heading``."""

    @property
    def v_WH(self) -> np.ndarray:
        """(2,) velocity in W, m/s."""
        return self.speed * np.array([np.cos(self.heading), np.sin(self.heading)])


class HumanWalker:
    """Integrates one behaviour step by step (deterministic in the behaviour and the step size)."""

    def __init__(self, behavior: HumanBehavior, footprints: Footprints) -> None:
        self.behavior = behavior
        self._footprints = footprints
        self._radius = behavior.body.radius_m
        rng = np.random.default_rng(behavior.motion_seed)
        self._speed_freq = rng.uniform(0.1, 0.35, _N_WAVES)
        self._speed_phase = rng.uniform(0, 2 * np.pi, _N_WAVES)
        self._head_freq = rng.uniform(0.1, 0.5, _N_WAVES)
        self._head_phase = rng.uniform(0, 2 * np.pi, _N_WAVES)
        route = np.asarray(behavior.waypoints, float)
        first = route[1] - route[0] if len(route) > 1 else np.array([1.0, 0.0])
        self.state = HumanState(t=0.0, p_WH=route[0].copy(), heading=float(np.arctan2(first[1], first[0])), speed=0.0)
        self._route = route
        self._next = 1

    def _target_speed(self, t: float) -> float:
        b = self.behavior
        if t < b.start_delay_s or self._next >= len(self._route):
            return 0.0
        if any(t0 <= t < t0 + dur for t0, dur in b.pauses):
            return 0.0
        wave = np.mean(np.sin(2 * np.pi * self._speed_freq * t + self._speed_phase))
        return float(b.speed_mps * (1.0 + b.speed_variation * np.sqrt(2.0) * wave))

    def _avoidance(self, p: np.ndarray, heading: float) -> float:
        """Heading correction, rad, that steers away from static geometry ahead."""
        ahead = p + AVOID_LOOKAHEAD_M * np.array([np.cos(heading), np.sin(heading)])
        h = 0.05
        probes = np.array([ahead, ahead + [h, 0.0], ahead + [0.0, h]])
        d = self._footprints.signed_distance(probes)
        clearance = self._radius + AVOID_MARGIN_M
        if not np.isfinite(d[0]) or d[0] >= clearance:
            return 0.0
        grad = np.array([d[1] - d[0], d[2] - d[0]]) / h
        away = float(np.arctan2(grad[1], grad[0]))
        error = np.angle(np.exp(1j * (away - heading)))
        # turn to whichever side of the obstacle the route lies on, harder the closer it is
        side = np.sign(error) if abs(error) > 1e-6 else 1.0
        strength = min(1.0, (clearance - d[0]) / clearance)
        return float(side * strength * (0.5 * np.pi - min(abs(error), 0.5 * np.pi) + 0.3))

    def _pass_by(self, p: np.ndarray, heading_goal: float, p_WR: np.ndarray, radius: float) -> float:
        """Heading, rad, that passes a standing disc (centre p_WR, radius m) on the side the walker already favours.

        Unchanged when the disc is behind, beyond the look-ahead, or clear of the intended heading;
        otherwise the tangent to the disc grown by the walker's radius and margin.
        """
        rel = p_WR - p
        dist = _norm(rel)
        need = radius + self._radius + AVOID_MARGIN_M
        if dist > AVOID_LOOKAHEAD_M + need or dist < 1e-9:
            return heading_goal
        bearing = float(np.arctan2(rel[1], rel[0]))
        off = float(wrap_angle(heading_goal - bearing))
        half = float(np.arcsin(min(1.0, need / dist)))
        if abs(off) >= half or abs(off) > 0.5 * np.pi:
            return heading_goal
        return bearing + (np.sign(off) if off != 0.0 else 1.0) * half

    def step(self, dt: float, stopped_robot: tuple[np.ndarray, float] | None = None) -> HumanState:
        """Advance by ``dt`` s; returns the new state.

        Args:
            dt: time step, s.
            stopped_robot: (p_WR (2,) m, radius m) of a robot at rest, which the human steers around
                like static geometry; None while the robot moves (the human does not react to it).
        """
        s = self.state
        b = self.behavior
        while self._next < len(self._route) and _norm(self._route[self._next] - s.p_WH) < WAYPOINT_REACHED_M:
            self._next += 1
        target_v = self._target_speed(s.t)
        heading_goal = s.heading
        if self._next < len(self._route):
            to = self._route[self._next] - s.p_WH
            wobble = b.heading_wobble_rad * np.sqrt(2.0) * np.mean(np.sin(2 * np.pi * self._head_freq * s.t + self._head_phase))
            heading_goal = float(np.arctan2(to[1], to[0])) + wobble
            if s.speed > 0.05:
                heading_goal += self._avoidance(s.p_WH, s.heading)
                if stopped_robot is not None:
                    heading_goal = self._pass_by(s.p_WH, heading_goal, *stopped_robot)
        turn = np.angle(np.exp(1j * (heading_goal - s.heading)))
        heading = s.heading + min(max(float(turn), -YAW_RATE_MAX * dt), YAW_RATE_MAX * dt)
        speed = s.speed + min(max(target_v - s.speed, -ACCEL_MAX * dt), ACCEL_MAX * dt)
        p = s.p_WH + 0.5 * (s.speed + speed) * dt * np.array([np.cos(heading), np.sin(heading)])
        p = self._push_out(p)
        self.state = HumanState(t=s.t + dt, p_WH=p, heading=heading, speed=speed)
        return self.state

    def _push_out(self, p: np.ndarray) -> np.ndarray:
        """Keep the footprint out of static geometry (the human slides along surfaces rather than enter them)."""
        h = 1e-4
        for _ in range(3):
            d = self._footprints.signed_distance(np.array([p, p + [h, 0.0], p + [0.0, h]]))
            gap = self._radius + 0.02 - d[0]
            if not np.isfinite(d[0]) or gap <= 0.0:
                return p
            grad = np.array([d[1] - d[0], d[2] - d[0]]) / h
            norm = _norm(grad)
            if norm < 1e-9:
                return p
            p = p + gap * grad / norm
        return p
