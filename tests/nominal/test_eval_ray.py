"""Ray workers give exactly the episodes the local runner gives."""

from dcbf.evaluation.closed_loop import evaluate

SCENE = "lobby"  # the built-in scene of the conftest fixtures


def test_eval_ray_workers_match_the_local_run():
    kwargs = dict(trials=2, seed=8, quiet=True)
    local = evaluate(SCENE, ["forward", "expert"], ["teacher"], num_workers=1, **kwargs)
    parallel = evaluate(SCENE, ["forward", "expert"], ["teacher"], num_workers=2, **kwargs)
    assert [r.to_json() for r in parallel] == [r.to_json() for r in local]
