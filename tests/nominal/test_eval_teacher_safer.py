"""Default tier: the teacher makes closed-loop episodes safer (three fixed trials, a few seconds).

The full claim, 20 trials on every built-in scene, is ``test_eval_expensive.py``. These three
lobby trials (seed 5) are ones the expert alone ends on the human in (D, D, D when written)
and the teacher turns into collision-free episodes (three successes).
"""

from dcbf.evaluation.closed_loop import evaluate

SCENE = "lobby"


def test_teacher_turns_human_collisions_of_the_expert_into_safe_episodes():
    none, teacher = evaluate(SCENE, ["expert"], ["none", "teacher"], trials=3, seed=5, num_workers=1, quiet=True)
    assert none.metrics["D"] >= 2 / 3, none.per_trial  # the expert ignores the human
    assert teacher.metrics["CFR"] >= none.metrics["CFR"] + 2 / 3, teacher.per_trial
    assert teacher.metrics["D"] <= 1 / 3
    assert teacher.metrics["margin_m"] > none.metrics["margin_m"] + 0.1
    assert sum(t["interventions"] for t in teacher.per_trial) > 0
