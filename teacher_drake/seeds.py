"""Trial-seed namespaces: evaluation, dataset collection and nominal-policy training never share a trial.

A trial is fully determined by (scene, trial seed, index) (``scenarios.sample_trial``).
Each job that draws trials maps the seed its user gives into its own range of
trial seeds, so a collected episode can never be an evaluation trial:

- evaluation (``dcbf eval --seed K``, benchmarks): trial seed K, 0 <= K < ``EVAL_LIMIT``;
- dataset collection (``dcbf collect --seed K``): trial seed ``COLLECT_BASE + K``;
  the student's training and validation episodes are both collected episodes
  (validation holds out whole episodes), so both live here;
- nominal-policy training (IL's and SAC's training and validation trials):
  trial seeds at ``NOMINAL_TRAINING_BASE`` and above.
"""

from __future__ import annotations

EVAL_LIMIT = 1_000_000
"""Evaluation trial seeds lie in [0, EVAL_LIMIT)."""
COLLECT_BASE = 1_000_000
"""Collection seed K draws trial seed COLLECT_BASE + K."""
NOMINAL_TRAINING_BASE = 2_000_000
"""Nominal-policy training trial seeds lie at and above this."""
_SPAN = NOMINAL_TRAINING_BASE - COLLECT_BASE


def eval_trial_seed(seed: int) -> int:
    """The trial seed of evaluation seed ``seed`` (itself); ValueError outside [0, EVAL_LIMIT)."""
    seed = int(seed)
    if not 0 <= seed < EVAL_LIMIT:
        raise ValueError(f"evaluation seed must lie in [0, {EVAL_LIMIT}), got {seed}: larger trial seeds are reserved for training data")
    return seed


def collect_trial_seed(seed: int) -> int:
    """The trial seed of collection seed ``seed``: COLLECT_BASE + seed; ValueError outside [0, 1e6)."""
    seed = int(seed)
    if not 0 <= seed < _SPAN:
        raise ValueError(f"collection seed must lie in [0, {_SPAN}), got {seed}")
    return COLLECT_BASE + seed


def namespace(trial_seed: int) -> str:
    """'eval', 'collect' or 'nominal-training': which job a trial seed belongs to."""
    trial_seed = int(trial_seed)
    if trial_seed < 0:
        raise ValueError(f"trial seeds are >= 0, got {trial_seed}")
    if trial_seed < EVAL_LIMIT:
        return "eval"
    if trial_seed < NOMINAL_TRAINING_BASE:
        return "collect"
    return "nominal-training"
