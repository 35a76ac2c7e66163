"""Collection ends a rollout whose robot stands still: where it ends, that it changes nothing before, and dcbf data info's share."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from teacher_drake.dataset.collect import CollectConfig, CollectRunner
from teacher_drake.dataset.info import dataset_info, info_table
from teacher_drake.dataset.store import OUTCOMES, DatasetWriter, open_dataset
from teacher_drake.limits import STOPPED_SPEED_MPS
from teacher_drake.world.episode import OUTCOMES as EVAL_OUTCOMES
from teacher_drake.world.simulation import WorldConfig

# forward + teacher, collection seed 0, trial 2 of lobby: the teacher brakes in front of a wall at step ~70 and
# stands there; with a 1 s rest rule the rollout ends ~10 steps later, without it it would stand to the limit.
STANDING = CollectConfig(scene="lobby", nominals=("forward",), rollouts=("teacher",), episodes=3, seed=0, world=WorldConfig(time_limit_s=10.0), rest_stop_s=1.0)
JOB = (2, "forward", "teacher")


@pytest.fixture(scope="module")
def standing():
    """The trial's episode with the 1 s rest rule, and without any."""
    _, stopped = CollectRunner(STANDING).run(JOB)
    _, full = CollectRunner(replace(STANDING, rest_stop_s=None)).run(JOB)
    return stopped, full


def test_a_standing_rollout_ends_at_rest_after_the_stated_time(standing):
    stopped, full = standing
    assert OUTCOMES[stopped.outcome] == "at_rest" and "at_rest" not in EVAL_OUTCOMES
    assert OUTCOMES[full.outcome] == "TO" and full.n_steps == 100
    # Row j + 1 logs the state after step j: the rule fires at the first step ending 10 consecutive steps (1 s) at rest.
    still = full.steps["x"][1:, 3] < STOPPED_SPEED_MPS
    run = np.convolve(still.astype(int), np.ones(10, int), mode="valid")
    assert run.max() == 10, "the trial no longer stands still for 1 s; pick another"
    end = int(np.flatnonzero(run == 10)[0]) + 10  # steps taken when the 10th still step ends
    assert stopped.n_steps == end < full.n_steps
    # Nothing before the end changes: the stopped episode is the full one's prefix, row for row.
    for name, value in stopped.steps.items():
        np.testing.assert_array_equal(value, full.steps[name][: stopped.n_steps], err_msg=name)


def test_rest_stop_must_be_positive_or_none():
    with pytest.raises(ValueError, match="rest_stop_s"):
        replace(STANDING, rest_stop_s=0.0)
    assert CollectConfig(scene="lobby").rest_stop_s is None  # as evaluation: long rests balanced by weight in training


def test_data_info_reports_the_share_of_steps_at_rest(tmp_path, make_meta, make_episode):
    # A store written before the rest rule (no at_rest_speed_mps, four outcomes) reads and reports too.
    rng = np.random.default_rng(4)
    writer = DatasetWriter.open(tmp_path / "ds", make_meta())
    speeds = [np.array([0.0, 0.049, 0.05, 0.3, 0.0]), np.array([0.2, 0.01, 0.7]), np.array([0.0, 0.0])]
    for i, (v, rollout) in enumerate(zip(speeds, (0, 1, 0))):
        ep = make_episode(rng, len(v), nominal=0, rollout=rollout, index=i)
        ep.steps["speed"] = v
        writer.append_episode(ep)
    writer.close()
    info = dataset_info(open_dataset(tmp_path / "ds"))
    assert info["at_rest_rate"] == pytest.approx((3 + 1 + 2) / 10)  # 0.05 itself is not at rest
    per = {(s["nominal"], s["rollout"]): s["at_rest_rate"] for s in info["per_source"]}
    assert per[("expert", "nominal")] == pytest.approx(5 / 7) and per[("expert", "teacher")] == pytest.approx(1 / 3)
    assert info["outcomes"]["at_rest"] == 0 and "robot at rest 60.0 % of steps" in info_table(info)


class _Record:
    """The one field ``AtRest`` reads of a ``StepRecord``: the state x = (px, py, psi, v) after the step."""

    def __init__(self, v: float) -> None:
        self.x = np.array([0.0, 0.0, 0.0, v])


@pytest.mark.parametrize("rest_s, steps", [(3.0, 30), (0.25, 3), (0.3, 3), (0.7, 7)])
def test_the_rest_rule_counts_ceil_rest_over_period_steps(rest_s, steps):
    """The rule ends at the ceil(rest_s / T)-th still step: 0.25 s of rest needs 3 steps of 0.1 s, and 0.3 / 0.1 and
    0.7 / 0.1 are 2.9999999999999996 and 6.999999999999999 in floating point, where truncating would end one step
    early (3.0 / 0.1 is exactly 30.0, the collection default, where both agree). A step above the stop speed starts
    the count again."""
    from teacher_drake.dataset.collect import AtRest

    rule = AtRest(rest_s, 0.1)
    assert [rule(_Record(0.0)) for _ in range(steps)] == [None] * (steps - 1) + ["at_rest"]
    rule = AtRest(rest_s, 0.1)
    ends = [rule(_Record(0.0)) for _ in range(steps - 1)] + [rule(_Record(2 * STOPPED_SPEED_MPS))] + [rule(_Record(0.0)) for _ in range(steps)]
    assert ends == [None] * (2 * steps - 1) + ["at_rest"]


def test_data_info_states_the_rest_runs_and_their_capped_weight(tmp_path, make_meta, make_episode):
    # Episode 0: moving 2 steps, then 40 at rest (one run, capped at REST_RUN_STEPS = 30); episode 1: 3 at rest, 1 moving,
    # 2 at rest (runs of 3 and 2, episode 0's run does not continue into it). Weight: 30 + 3 + 2 = 35 steps of 35 + 3 moving.
    rng = np.random.default_rng(5)
    writer = DatasetWriter.open(tmp_path / "ds", make_meta())
    for i, v in enumerate([np.r_[0.5, 0.5, np.zeros(40)], np.array([0.0, 0.0, 0.0, 0.4, 0.0, 0.0])]):
        ep = make_episode(rng, len(v), nominal=0, rollout=0, index=i)
        ep.steps["speed"] = v
        writer.append_episode(ep)
    writer.close()
    info = dataset_info(open_dataset(tmp_path / "ds"))
    assert (info["at_rest_runs"], info["at_rest_longest_run"]) == (3, 40)
    assert info["at_rest_weight"] == pytest.approx(35.0) and info["at_rest_weight_share"] == pytest.approx(35.0 / 38.0)
    assert "3 runs, the longest 40 steps; total weight 35.0 steps (92.1 % of all" in info_table(info)
