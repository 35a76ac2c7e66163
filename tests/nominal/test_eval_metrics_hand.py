"""Evaluation metrics on a hand-built mixed-outcome pair, and failed trials counted at the world's own time limit."""

import numpy as np
import pytest

from dcbf.evaluation.closed_loop import evaluate, pair_result
from teacher_drake.world.episode import EpisodeResult
from teacher_drake.world.human import HumanBehavior
from teacher_drake.world.scenarios import Trial
from teacher_drake.world.simulation import WorldConfig

SCENE = "lobby"  # the built-in scene of the conftest fixtures
WALKER = HumanBehavior(kind="crossing", waypoints=((0.0, 0.0),), start_delay_s=0.0, speed_mps=1.0)


def _episode(index: int, outcome: str, time_s: float, min_distance_m: float, interventions: int = 0) -> EpisodeResult:
    steps = int(round(time_s / 0.1))
    flags = np.arange(steps) < interventions
    trial = Trial(scene=SCENE, seed=0, index=index, start=(float(index), 0.0, 0.0), goal=(5.0, 5.0), human=WALKER)
    return EpisodeResult(
        trial=trial, policy="p", filter="f", outcome=outcome, time_s=time_s, min_distance_m=min_distance_m, min_static_m=min_distance_m,
        min_human_m=min_distance_m, path=np.zeros((steps + 1, 4)), human_path=np.zeros((steps + 1, 2)), u_nom=np.zeros((steps, 2)),
        u_safe=np.zeros((steps, 2)), interventions=flags, feasible=np.ones(steps, bool),
    )


def test_mixed_outcomes_by_hand():
    """Five trials, first one a success: a metric taken from one trial, or with 50 s for failures, is caught."""
    episodes = [
        _episode(0, "success", 12.0, 0.30, interventions=3),
        _episode(1, "D", 7.0, -0.02),
        _episode(2, "success", 20.0, 0.10),
        _episode(3, "S", 4.0, -0.01),
        _episode(4, "TO", 30.0, 0.50, interventions=10),
    ]
    result = pair_result(SCENE, "expert", "teacher", 3, episodes, time_limit_s=30.0)
    m = result.metrics
    assert m["SR"] == pytest.approx(2 / 5)
    assert m["CFR"] == pytest.approx(3 / 5)  # two successes and the timeout
    assert m["margin_m"] == pytest.approx((0.30 + 0.10) / 5)  # failed trials count 0 m, the timeout's 0.5 m too
    assert m["T_s"] == pytest.approx((12.0 + 30.0 + 20.0 + 30.0 + 30.0) / 5)  # = 24.4 s: failures at the 30 s limit
    assert (m["S"], m["D"], m["TO"]) == pytest.approx((1 / 5, 1 / 5, 1 / 5))
    assert (result.scene, result.nominal, result.filter, result.trials, result.seed) == (SCENE, "expert", "teacher", 5, 3)
    assert [t["index"] for t in result.per_trial] == [0, 1, 2, 3, 4]
    assert [t["outcome"] for t in result.per_trial] == ["success", "D", "success", "S", "TO"]
    assert [t["interventions"] for t in result.per_trial] == [3, 0, 0, 0, 10]
    assert [t["steps"] for t in result.per_trial] == [120, 70, 200, 40, 300]


def test_evaluate_counts_failures_at_the_worlds_time_limit():
    limit = 2.0
    (result,) = evaluate(SCENE, ["forward"], ["none"], trials=2, seed=5, num_workers=1, world_config=WorldConfig(time_limit_s=limit), quiet=True)
    assert all(t["time_s"] <= limit + 1e-9 for t in result.per_trial)
    failed = [t for t in result.per_trial if t["outcome"] != "success"]
    assert failed  # forward reaches none of these goals within 2 s
    expected = np.mean([t["time_s"] if t["outcome"] == "success" else limit for t in result.per_trial])
    assert result.metrics["T_s"] == pytest.approx(expected)
    assert result.metrics["T_s"] <= limit
