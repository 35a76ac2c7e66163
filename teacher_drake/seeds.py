"""Trial-seed namespaces: evaluation, validation, dataset collection and nominal-policy training never share a trial.

A trial is fully determined by (scene, trial seed, index) (``scenarios.sample_trial``).
Each job that draws trials maps the seed its user gives into its own range of
trial seeds, so a collected episode can never be an evaluation trial:

- evaluation (``dcbf eval --seed K``, benchmarks, the tables we report): trial seed K,
  0 <= K < ``EVAL_LIMIT``;
- dataset collection (``dcbf collect --seed K``): trial seed ``COLLECT_BASE + K``;
  the student's training and held-out episodes are both collected episodes
  (validation of the loss holds out whole episodes), so both live here;
- nominal-policy training (IL's and SAC's training and validation trials):
  trial seeds in [``NOMINAL_TRAINING_BASE``, ``VALIDATION_BASE``);
- closed-loop validation (``dcbf distill`` choosing between DAgger rounds' students,
  seed K): trial seed ``VALIDATION_BASE + K``, so the student that ships is never chosen
  on the trials its table reports.

Trial seeds at and above ``VALIDATION_LIMIT`` belong to no job.
"""

from __future__ import annotations

EVAL_LIMIT = 1_000_000
"""Evaluation trial seeds lie in [0, EVAL_LIMIT)."""
COLLECT_BASE = 1_000_000
"""Collection seed K draws trial seed COLLECT_BASE + K."""
NOMINAL_TRAINING_BASE = 2_000_000
"""Nominal-policy training trial seeds lie in [NOMINAL_TRAINING_BASE, VALIDATION_BASE)."""
VALIDATION_BASE = 1_000_000_000
"""Validation seed K draws trial seed VALIDATION_BASE + K (far above SAC's offsets of a few million)."""
_SPAN = NOMINAL_TRAINING_BASE - COLLECT_BASE
VALIDATION_LIMIT = VALIDATION_BASE + _SPAN
"""Validation trial seeds lie in [VALIDATION_BASE, VALIDATION_LIMIT)."""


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


def validation_trial_seed(seed: int) -> int:
    """The trial seed of validation seed ``seed``: VALIDATION_BASE + seed; ValueError outside [0, 1e6)."""
    seed = int(seed)
    if not 0 <= seed < _SPAN:
        raise ValueError(f"validation seed must lie in [0, {_SPAN}), got {seed}")
    return VALIDATION_BASE + seed


def namespace(trial_seed: int) -> str:
    """'eval', 'collect', 'nominal-training' or 'validation': which job a trial seed belongs to."""
    trial_seed = int(trial_seed)
    if not 0 <= trial_seed < VALIDATION_LIMIT:
        raise ValueError(f"trial seeds lie in [0, {VALIDATION_LIMIT}), got {trial_seed}")
    if trial_seed < EVAL_LIMIT:
        return "eval"
    if trial_seed < NOMINAL_TRAINING_BASE:
        return "collect"
    if trial_seed < VALIDATION_BASE:
        return "nominal-training"
    return "validation"
