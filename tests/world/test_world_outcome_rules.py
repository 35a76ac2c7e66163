"""Episode outcome rules at their edges (``episode.step_outcome``), a start inside the goal, and ``intervention_rate``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from teacher_drake.world.episode import EpisodeResult, episode_metrics, run_episode, step_outcome
from teacher_drake.world.human import HumanBehavior
from teacher_drake.world.scenarios import Trial
from teacher_drake.world.scene import Obstacle, Scene
from teacher_drake.world.simulation import World, WorldConfig

SCENE = Scene(
    name="yard",
    boundary=((-6.0, -4.0), (6.0, -4.0), (6.0, 4.0), (-6.0, 4.0)),
    obstacles=(Obstacle("wall", "box", 1.5, center=(5.0, 0.0), size=(0.3, 8.0), color=(0.6, 0.3, 0.2)),),
)
PARKED = HumanBehavior(kind="crossing", waypoints=((-5.0, 3.5),), start_delay_s=0.0, speed_mps=1.0)
CONFIG = WorldConfig(render=False, time_limit_s=3.0)


def _trial(goal, start=(-3.0, 0.0, 0.0)) -> Trial:
    return Trial(scene="yard", seed=0, index=0, start=start, goal=goal, human=PARKED)


class Creep:
    """Drive straight at 0.1 m/s^2: never reaches a far goal within the limit."""

    name = "creep"

    def reset(self, trial):
        pass

    def act(self, obs):
        return np.array([0.1, 0.0])


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return World((SCENE, tmp_path_factory.mktemp("yard")), CONFIG)


@pytest.fixture(scope="module")
def record(world):
    """A real mid-episode StepRecord: no collision, goal far away, t = 0.1 s."""
    world.reset(_trial((3.0, 0.0)))
    rec = world.step(np.zeros(2))
    assert not rec.collision_static and not rec.collision_human and rec.goal_distance_m > 5.0
    return rec


def test_no_event_goes_on(record):
    assert step_outcome(record, CONFIG) is None


def test_human_and_static_collision_in_one_step_is_D(record):
    both = dataclasses.replace(record, collision_static=True, collision_human=True, d_static_m=-0.01, d_human_m=-0.01)
    assert step_outcome(both, CONFIG) == "D"
    assert step_outcome(dataclasses.replace(both, collision_human=False), CONFIG) == "S"


def test_collision_and_goal_in_one_step_is_the_collision(record):
    at_goal = dataclasses.replace(record, goal_distance_m=0.2)
    assert step_outcome(at_goal, CONFIG) == "success"
    assert step_outcome(dataclasses.replace(at_goal, collision_static=True), CONFIG) == "S"
    assert step_outcome(dataclasses.replace(at_goal, collision_human=True), CONFIG) == "D"
    # Reaching the goal on the very step of the time limit is still a success.
    assert step_outcome(dataclasses.replace(at_goal, t_s=CONFIG.time_limit_s), CONFIG) == "success"


def test_goal_tolerance_is_inclusive(record):
    tol = CONFIG.goal_tolerance_m
    assert step_outcome(dataclasses.replace(record, goal_distance_m=tol), CONFIG) == "success"
    assert step_outcome(dataclasses.replace(record, goal_distance_m=tol + 1e-6), CONFIG) is None


def test_timeout_boundary(record):
    limit = CONFIG.time_limit_s
    assert step_outcome(dataclasses.replace(record, t_s=limit - CONFIG.history.control_period_s), CONFIG) is None
    assert step_outcome(dataclasses.replace(record, t_s=limit), CONFIG) == "TO"
    assert step_outcome(dataclasses.replace(record, t_s=limit - 1e-12), CONFIG) == "TO"  # float round-off of steps * period


def test_timeout_episode_takes_exactly_the_limit_in_steps(world):
    result = run_episode(world, _trial((4.0, 3.0)), Creep())
    assert result.outcome == "TO"
    assert len(result.u_nom) == 30 and result.time_s == pytest.approx(3.0)  # 3 s at 10 Hz


def test_start_inside_the_goal_tolerance_is_an_immediate_success(world):
    start = (-3.0, 0.0, 0.0)
    result = run_episode(world, _trial((-3.0 + 0.9, 0.0), start=start), Creep())
    assert result.outcome == "success" and result.time_s == 0.0
    assert len(result.u_nom) == 0 and result.path.shape == (1, 4)
    # Its clearance is the start's: wall face at x = 4.85, robot radius r; the parked human is farther.
    r = CONFIG.limits.radius
    assert result.min_static_m == pytest.approx(4.85 - (-3.0) - r, abs=1e-6)
    assert np.isfinite(result.min_distance_m)
    m = episode_metrics([result], CONFIG.time_limit_s)
    assert m["SR"] == 1.0 and m["T_s"] == 0.0 and m["margin_m"] == pytest.approx(result.min_distance_m)


def _with_interventions(flags) -> EpisodeResult:
    n = len(flags)
    return EpisodeResult(
        trial=_trial((0.0, 0.0)), policy="p", filter="f", outcome="TO", time_s=0.1 * n, min_distance_m=1.0, min_static_m=1.0, min_human_m=1.0,
        path=np.zeros((n + 1, 4)), human_path=np.zeros((n + 1, 2)), u_nom=np.zeros((n, 2)), u_safe=np.zeros((n, 2)),
        interventions=np.array(flags, bool), feasible=np.ones(n, bool),
    )


def test_intervention_rate_is_the_share_of_all_steps():
    # 3 interventions in 8 steps: 3/8, not the mean of per-episode shares ((2/4 + 1/2 + 0/2) / 3 = 1/3).
    results = [_with_interventions([True, False, True, False]), _with_interventions([False, True]), _with_interventions([False, False])]
    assert episode_metrics(results)["intervention_rate"] == pytest.approx(3 / 8)
    assert episode_metrics([_with_interventions([])])["intervention_rate"] == 0.0  # no step: no division by zero


class Push:
    """Full acceleration straight ahead: from rest, 5 mm in the first 0.1 s step (a T^2 / 2 at 1 m/s^2)."""

    name = "push"

    def reset(self, trial):
        pass

    def act(self, obs):
        return np.array([1.0, 0.0])


@pytest.mark.parametrize("start, outcome", [
    ((4.85 - 0.25 - 0.001, 0.0, 0.0), "S"),  # 1 mm from the wall's face (x = 4.85), heading into it
    ((-5.0 + 0.5 + 0.001, 3.5, np.pi), "D"),  # 1 mm from the parked human (robot and human radius 0.25 m), heading at it
])
def test_a_stop_rule_never_hides_the_steps_collision(world, start, outcome):
    """``stop_when`` is asked only when the step's own outcome is None: a rule that ends every step 'at_rest' still gives
    the collision of the step that collides; on a step that does not collide it ends the episode with its label."""
    assert CONFIG.limits.radius == 0.25
    asked = []

    def always_at_rest(rec):
        asked.append(rec.t_s)
        return "at_rest"

    hit = run_episode(world, _trial((-3.0, 0.0), start=start), Push(), stop_when=always_at_rest)
    assert hit.outcome == outcome and len(hit.u_nom) == 1 and asked == []
    assert (hit.min_static_m if outcome == "S" else hit.min_human_m) < 0.0
    clear = (start[0] - 1.0 if outcome == "S" else start[0] + 1.0, *start[1:])  # 1 m farther back: the first step collides with nothing
    rested = run_episode(world, _trial((-3.0, 0.0), start=clear), Push(), stop_when=always_at_rest)
    assert rested.outcome == "at_rest" and len(rested.u_nom) == 1 and asked == [pytest.approx(0.1)]
