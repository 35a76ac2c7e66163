"""Trial-seed namespaces: evaluation trials are never training trials."""

import pytest

from teacher_drake import seeds
from teacher_drake.nominal.il import ILConfig
from teacher_drake.nominal.rl import DEMO_SEED_OFFSET, VALIDATION_SEED_OFFSET, RLConfig


def test_namespaces_are_disjoint_at_their_borders():
    assert seeds.namespace(0) == "eval"
    assert seeds.namespace(seeds.EVAL_LIMIT - 1) == "eval"
    assert seeds.namespace(seeds.collect_trial_seed(0)) == "collect"
    assert seeds.namespace(seeds.collect_trial_seed(999_999)) == "collect"
    assert seeds.namespace(seeds.NOMINAL_TRAINING_BASE) == "nominal-training"


def test_out_of_range_seeds_are_refused():
    with pytest.raises(ValueError, match="reserved for training data"):
        seeds.eval_trial_seed(seeds.EVAL_LIMIT)
    with pytest.raises(ValueError):
        seeds.eval_trial_seed(-1)
    with pytest.raises(ValueError):
        seeds.collect_trial_seed(seeds.NOMINAL_TRAINING_BASE - seeds.COLLECT_BASE)


def test_nominal_policy_training_trials_lie_outside_evaluation_and_collection():
    # IL draws trials at trial_seed; SAC at trial_seed + reset seed (demonstrations and validation offset it further).
    for trial_seed in (ILConfig().trial_seed, RLConfig().trial_seed, RLConfig().trial_seed + DEMO_SEED_OFFSET, RLConfig().trial_seed + VALIDATION_SEED_OFFSET):
        assert seeds.namespace(trial_seed) == "nominal-training"


def test_evaluate_refuses_a_training_seed():
    from dcbf.evaluation.closed_loop import evaluate

    with pytest.raises(ValueError, match="reserved for training data"):
        evaluate("lobby", ["forward"], ["none"], trials=1, seed=seeds.COLLECT_BASE, num_workers=1, quiet=True)


def test_validation_trials_have_their_own_namespace():
    assert seeds.namespace(seeds.validation_trial_seed(0)) == "validation"
    assert seeds.namespace(seeds.validation_trial_seed(999_999)) == "validation"
    assert seeds.namespace(seeds.VALIDATION_BASE - 1) == "nominal-training"
    for k in (0, 1, 999_999):  # never an evaluation, collection or nominal-training trial seed
        assert seeds.validation_trial_seed(k) not in {seeds.eval_trial_seed(k), seeds.collect_trial_seed(k)}
        assert seeds.validation_trial_seed(k) >= seeds.VALIDATION_BASE > RLConfig().trial_seed + VALIDATION_SEED_OFFSET + 10**6
    with pytest.raises(ValueError):
        seeds.validation_trial_seed(seeds.VALIDATION_LIMIT - seeds.VALIDATION_BASE)
    with pytest.raises(ValueError):
        seeds.namespace(seeds.VALIDATION_LIMIT)
