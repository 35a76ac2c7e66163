"""Expensive tier: on every built-in scene the teacher makes the expert safer (``pytest -m expensive``)."""

import pytest

from dcbf.evaluation.closed_loop import evaluate
from teacher_drake.world.scene import builtin_scenes


@pytest.mark.expensive
@pytest.mark.parametrize("scene", builtin_scenes())
def test_teacher_raises_cfr_and_margin_of_the_expert(scene):
    results = {r.filter: r for r in evaluate(scene, ["expert"], ["none", "teacher"], trials=20, seed=0, num_workers=1, quiet=True)}
    none, teacher = results["none"].metrics, results["teacher"].metrics
    assert none["SR"] >= 0.25 and none["D"] >= 0.15  # unfiltered: reaches goals often, hits the human often
    assert teacher["CFR"] >= none["CFR"] + 0.15
    assert teacher["margin_m"] > none["margin_m"]
