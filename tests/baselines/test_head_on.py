"""Closed loop: a robot cruising at 0.5 m/s straight at a static block stops or steers away with either baseline."""

from __future__ import annotations

import numpy as np
import pytest

from dcbf.evaluation.filters import check_filter, make_filter
from teacher_drake.world.episode import run_episode
from teacher_drake.world.human import HumanBehavior
from teacher_drake.world.scenarios import Trial
from teacher_drake.world.simulation import World, WorldConfig

PARKED = HumanBehavior(kind="crossing", waypoints=((-5.0, 3.5),), start_delay_s=0.0, speed_mps=1.0)
TRIAL = Trial(scene="yard", seed=0, index=0, start=(-2.0, 0.0, 0.0), goal=(5.0, 0.0), human=PARKED)
"""Start 3.7 m before the block's face, the goal straight behind it."""


class Cruise:
    """Hold 0.5 m/s straight ahead, whatever is in the way."""

    name = "cruise"

    def reset(self, trial):
        pass

    def act(self, obs):
        return np.array([np.clip(2.0 * (0.5 - obs.robot.speed), -2.0, 1.0), 0.0])


@pytest.fixture(scope="module")
def world(yard, tmp_path_factory):
    return World((yard, tmp_path_factory.mktemp("yard")), WorldConfig(render=False, time_limit_s=10.0))


def test_unfiltered_cruise_hits_the_block(world):
    assert run_episode(world, TRIAL, Cruise()).outcome == "S"


@pytest.mark.parametrize("spec", ["safer-splat", "nerf-cbf"])
def test_baseline_stops_or_steers_away(world, spec):
    check_filter(spec)
    result = run_episode(world, TRIAL, Cruise(), make_filter(spec, world))
    assert result.outcome == "TO" and result.min_static_m > 0.0
    assert result.interventions.any()
    end = result.path[-1]
    stopped = end[3] < 0.05
    steered = abs(end[1]) > 0.6 + 0.25  # beside the block (half width 0.6 m) with the robot's radius
    assert stopped or steered
    assert np.abs(result.path[:, 3]).max() <= 0.5 + 1e-6
