"""A DAgger round's student rollouts run as evaluation runs them: no at-rest ending, to the world's own end."""

from __future__ import annotations

from dataclasses import replace

import pytest

from dcbf.evaluation.distill import DistillConfig

BASE = DistillConfig(scene="lobby", nominals=("expert", "forward"), rounds=1, round_episodes=3, validation_trials=5, trials=10)


def test_round_rollouts_have_no_rest_ending_whatever_collection_defaults_to(tmp_path, monkeypatch):
    import teacher_drake.dataset.collect as collect_module
    from dcbf.evaluation import distill

    made = []
    real = collect_module.CollectConfig

    def collect_config(**kwargs):  # a collection default that ends rollouts after 3 s at rest (the one before issue 36)
        return real(**{"rest_stop_s": 3.0, **kwargs})

    def collect(config, folder, **kw):
        made.append(config)
        raise RuntimeError("stop")

    monkeypatch.setattr(collect_module, "CollectConfig", collect_config)
    monkeypatch.setattr(collect_module, "collect", collect)
    run = distill._Run(replace(BASE, seed=2), tmp_path, 1, None, True, None, None)
    current = {"from": "train", "checkpoint": "train/student/student.pt", "onnx": "train/filter.onnx"}
    with pytest.raises(RuntimeError, match="stop"):
        distill._round(run, tmp_path / "round1", 1, current, [tmp_path / "collect" / "data"])
    with pytest.raises(RuntimeError, match="stop"):
        run.collect(tmp_path / "collect" / "data", episodes=2)  # the initial collection keeps collection's default
    rounds, initial = made
    assert rounds.rollouts == ("student",) and rounds.student == f"onnx:{tmp_path / 'train' / 'filter.onnx'}"
    assert rounds.rest_stop_s is None
    assert (rounds.episodes, rounds.seed) == (3, 3)  # round_episodes per nominal, seed K + r
    assert initial.rest_stop_s == 3.0
