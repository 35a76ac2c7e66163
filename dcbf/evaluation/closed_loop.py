"""Closed-loop evaluation: every (nominal policy, safety filter) pair on one identical, seeded trial set.

The trials are ``scenarios.sample_trials(scene, seed, trials)``, drawn once and
run by every pair, so differences between rows come from the policies alone.
Episodes run in parallel through Ray, one actor per worker, each holding its
own world (``num_workers = 1`` runs in this process, without Ray).

Metrics per pair (``episode.episode_metrics``): SR (reached within 1 m, no
collision, within 50 s), CFR (no collision, goal or not), margin_m (minimum
surface-to-surface distance to any obstacle per trial, failed trials counted as
0, averaged, m), T_s (mean time to goal with failed trials at the world's time
limit ``WorldConfig.time_limit_s``, 50 s by default, s) and the failure shares
S (static collision), D (human collision), TO (timeout). Rates are fractions
in [0, 1]; the markdown table shows percent. Every rate (SR, CFR, S, D, TO) carries its 95 %
Wilson interval (``metrics.wilson_interval``): ``ci95`` in the JSON, ``[lower, upper]`` beside
the value in the table.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dcbf.evaluation.filters import check_filter, check_filter_for_scene, make_filter
from dcbf.evaluation.metrics import RATE_KEYS, format_rate, rate_intervals
from teacher_drake.parallel import one_torch_thread
from teacher_drake.progress import progress
from teacher_drake.seeds import eval_trial_seed, validation_trial_seed

_log = logging.getLogger(__name__)

METRIC_KEYS = ("SR", "CFR", "margin_m", "T_s", "S", "D", "TO")
TRIAL_SETS = {"eval": eval_trial_seed, "validation": validation_trial_seed}
"""Trial sets ``evaluate`` draws from: the seed's trial seed in the evaluation or the validation namespace (``teacher_drake.seeds``)."""


@dataclass(frozen=True)
class EvalResult:
    """One (nominal, filter) pair on one trial set."""

    scene: str
    nominal: str
    """The nominal policy's spec as given (name or path)."""
    filter: str
    trials: int
    seed: int
    metrics: dict[str, float]
    """``METRIC_KEYS`` -> value (rates in [0, 1], margin in m, time in s)."""
    per_trial: list[dict[str, Any]]
    """One summary per trial, in trial-index order (see ``trial_summary``)."""
    episodes: tuple = field(default=(), repr=False, compare=False)
    """The ``episode.EpisodeResult`` of every trial, in trial-index order (paths for videos and plots; not in the JSON)."""
    nominal_file: dict[str, str] | None = None
    """Which policy file the nominal ran (``nominal.registry.nominal_provenance``: file, sha256, source); None for expert, forward, random."""
    trial_set: str = "eval"
    """Whose trials ``seed`` drew (``TRIAL_SETS``): 'eval', the trials tables report, or 'validation', the ones a filter is chosen on."""

    @property
    def intervals(self) -> dict[str, tuple[float, float]]:
        """95 % Wilson interval (lower, upper) of each rate in ``metrics`` (``metrics.RATE_KEYS``), fractions."""
        return rate_intervals(self.metrics, self.trials) if self.trials > 0 else {}

    def to_json(self) -> dict[str, Any]:
        """The JSON object: scene, nominal, nominal_file, filter, trials, seed, trial_set, the metrics at top level,
        ``ci95`` (rate -> [lower, upper], the 95 % Wilson interval), per_trial."""
        head = {"scene": self.scene, "nominal": self.nominal, "nominal_file": self.nominal_file, "filter": self.filter, "trials": self.trials, "seed": self.seed,
                "trial_set": self.trial_set}
        ci95 = {key: list(bounds) for key, bounds in self.intervals.items()}
        return {**head, **self.metrics, "ci95": ci95, "per_trial": self.per_trial}


def trial_summary(result) -> dict[str, Any]:
    """JSON-ready summary of one ``episode.EpisodeResult``."""
    interventions = np.asarray(result.interventions, dtype=bool)
    return {
        "index": int(result.trial.index),
        "start": [float(v) for v in result.trial.start],
        "goal": [float(v) for v in result.trial.goal],
        "behaviour": result.trial.human.kind,
        "outcome": result.outcome,
        "time_s": float(result.time_s),
        "min_distance_m": float(result.min_distance_m),
        "min_static_m": float(result.min_static_m),
        "min_human_m": float(result.min_human_m),
        "steps": int(len(interventions)),
        "interventions": int(interventions.sum()),
    }


class TrialRunner:
    """Runs trials of one scene for any (nominal, filter) pair; the policies are built once and reused."""

    def __init__(self, scene: str, world_config=None):
        from teacher_drake.world.simulation import World, WorldConfig

        self.scene = scene
        self.world = World(scene, world_config if world_config is not None else WorldConfig())
        self._nominals: dict[str, Any] = {}
        self._filters: dict[str, Any] = {}

    def nominal(self, spec: str):
        if spec not in self._nominals:
            from teacher_drake.nominal.registry import load_nominal

            self._nominals[spec] = load_nominal(spec, self.world)
        return self._nominals[spec]

    def safety_filter(self, name: str):
        if name not in self._filters:
            self._filters[name] = make_filter(name, self.world)
        return self._filters[name]

    def run(self, nominal: str, filter_name: str, trial) -> tuple[str, str, int, Any]:
        """One episode: (nominal, filter, trial index, ``episode.EpisodeResult``), keyed for collecting parallel results."""
        from teacher_drake.world.episode import run_episode

        with one_torch_thread():
            return nominal, filter_name, trial.index, run_episode(self.world, trial, self.nominal(nominal), self.safety_filter(filter_name))


def _check_names(nominals: Sequence[str], filters: Sequence[str]) -> None:
    if not nominals or not filters:
        raise ValueError("evaluate needs at least one nominal policy and one filter")
    for name in filters:
        check_filter(name)


def evaluate(
    scene: str,
    nominals: Sequence[str],
    filters: Sequence[str] = ("none",),
    *,
    trials: int = 20,
    seed: int = 0,
    num_workers: int | None = None,
    world_config=None,
    quiet: bool = False,
    address: str | None = None,
    trial_set: str = "eval",
) -> list[EvalResult]:
    """Run every (nominal, filter) pair on ``trials`` seeded trials of ``scene``.

    Args:
        scene: built-in scene name or scene path.
        nominals: nominal policy specs (``nominal.registry.load_nominal``).
        filters: safety filter specs (``filters.make_filter``: 'none', 'teacher', ...).
        trials: trials per pair.
        seed: trial seed (the same seed gives the same trials for every pair).
        num_workers: parallel episode workers (default: all cores); 1 runs here, without Ray.
        world_config: ``world.WorldConfig`` (default config when None).
        quiet: no progress output.
        address: a Ray cluster address (``ray.init(address=...)``, e.g. ``auto`` or ``head:6379``): episodes run on its
            workers (``num_workers`` actors) even with one worker; None runs locally (Ray only for > 1 worker).
        trial_set: 'eval' draws the evaluation trials of ``seed`` (``seeds.eval_trial_seed``: what tables report),
            'validation' the validation trials (``seeds.validation_trial_seed``: what a filter that ships is chosen on).

    Returns one ``EvalResult`` per pair, in the order nominals x filters.
    """
    from dataclasses import replace

    from teacher_drake.nominal.registry import check_nominal, nominal_provenance
    from teacher_drake.world.scenarios import sample_trials
    from teacher_drake.world.simulation import WorldConfig

    _check_names(nominals, filters)
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    workers = num_workers if num_workers is not None else os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f"num_workers must be >= 1, got {workers}")
    if trial_set not in TRIAL_SETS:
        raise ValueError(f"trial_set must be one of {sorted(TRIAL_SETS)}, got {trial_set!r}")
    trial_list = sample_trials(scene, TRIAL_SETS[trial_set](seed), trials)
    for nominal in nominals:  # fail here, not inside a worker
        check_nominal(nominal, scene)
    for name in filters:
        check_filter_for_scene(name, trial_list[0].scene)
    provenance = {nominal: nominal_provenance(nominal, scene) for nominal in nominals}
    # Trial-major: consecutive episodes share the trial's human, whose body meshes the world then keeps
    # (``DrakeScene.set_human_body``: rebuilding them cost as much as ~30 control steps). Results are keyed, not ordered.
    jobs = [(n, f, t) for t in trial_list for n in nominals for f in filters]
    outputs = run_trials(scene, world_config, jobs, workers, desc=f"eval {scene}", quiet=quiet, address=address)
    by_pair: dict[tuple[str, str], dict[int, Any]] = {}
    for nominal, filter_name, index, result in outputs:
        by_pair.setdefault((nominal, filter_name), {})[index] = result
    time_limit_s = (world_config if world_config is not None else WorldConfig()).time_limit_s
    return [
        replace(
            pair_result(str(scene), nominal, filter_name, seed, [by_pair[(nominal, filter_name)][t.index] for t in trial_list], time_limit_s, trial_set),
            nominal_file=provenance[nominal],
        )
        for nominal in nominals
        for filter_name in filters
    ]


def pair_result(scene: str, nominal: str, filter_name: str, seed: int, episodes: Sequence, time_limit_s: float, trial_set: str = "eval") -> EvalResult:
    """The ``EvalResult`` of one pair from its episodes (``episode.EpisodeResult``, in trial-index order).

    ``time_limit_s``: the episodes' world time limit, s; failed trials count at it in T_s. ``trial_set``: whose
    trials they were (``TRIAL_SETS``).
    """
    from teacher_drake.world.episode import episode_metrics

    metrics = episode_metrics(episodes, time_limit_s)
    summary = {key: float(metrics[key]) for key in METRIC_KEYS}
    return EvalResult(scene, nominal, filter_name, len(episodes), seed, summary, [trial_summary(e) for e in episodes], tuple(episodes), trial_set=trial_set)


def run_trials(scene, world_config, jobs: list, workers: int, *, desc: str, quiet: bool = False, address: str | None = None) -> list:
    """``TrialRunner.run(*job)`` of every job, in this process (one worker, no cluster) or on ``workers`` Ray actors
    (local, or the cluster at ``address``); outputs in no particular order (each names its nominal, filter and trial)."""
    workers = min(workers, len(jobs))
    if workers == 1 and address is None:
        runner = TrialRunner(scene, world_config)
        return [runner.run(*job) for job in progress(jobs, desc=desc, quiet=quiet)]
    import ray
    from ray.util import ActorPool

    from teacher_drake.parallel import ray_session

    with ray_session(workers, address):
        remote_runner = ray.remote(num_cpus=1)(TrialRunner)
        pool = ActorPool([remote_runner.remote(scene, world_config) for _ in range(workers)])
        stream = pool.map_unordered(lambda actor, job: actor.run.remote(*job), jobs)
        return list(progress(stream, total=len(jobs), desc=f"{desc} ({workers} workers)", quiet=quiet))


def markdown_table(results: Sequence[EvalResult]) -> str:
    """The published table's layout: one row per (nominal, filter); rates in percent with their 95 % Wilson
    interval in brackets, m in metres, T in seconds."""
    lines = [
        "| Scene | Nominal | Filter | Trials | SR (%) | CFR (%) | m (m) | T (s) | S (%) | D (%) | TO (%) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        m, ci = r.metrics, r.intervals
        sr, cfr, s, d, to = (format_rate(m[key], ci[key]) for key in RATE_KEYS)
        lines.append(f"| {r.scene} | {r.nominal} | {r.filter} | {r.trials} | {sr} | {cfr} | {m['margin_m']:.2f} | {m['T_s']:.1f} | {s} | {d} | {to} |")
    return "\n".join(lines)


def write_json(results: Sequence[EvalResult], path: str | Path) -> Path:
    """Write the results as a JSON list of ``EvalResult.to_json`` objects, one per pair; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([r.to_json() for r in results], indent=2))
    return path


def from_json(record: dict[str, Any]) -> EvalResult:
    """The ``EvalResult`` of one ``EvalResult.to_json`` object (without the episodes, which the JSON does not hold)."""
    return EvalResult(record["scene"], record["nominal"], record["filter"], record["trials"], record["seed"], {k: record[k] for k in METRIC_KEYS},
                      record["per_trial"], nominal_file=record["nominal_file"], trial_set=record.get("trial_set", "eval"))


def read_json(path: str | Path) -> list[EvalResult]:
    """The results ``write_json`` wrote to ``path``, in its order."""
    return [from_json(record) for record in json.loads(Path(path).read_text())]


def pick_intervention_trial(unfiltered: EvalResult, filtered: EvalResult) -> int | None:
    """The trial to film: one where the filter intervened, preferring a human collision it turned into a success.

    Ranks by (unfiltered 'D' and filtered success, unfiltered failure and filtered success, intervention steps);
    None when the filter never intervened.
    """
    best, best_key = None, None
    for a, b in zip(unfiltered.per_trial, filtered.per_trial, strict=True):
        if b["interventions"] == 0:
            continue
        saved = b["outcome"] == "success"
        key = (a["outcome"] == "D" and saved, a["outcome"] != "success" and saved, b["interventions"])
        if best_key is None or key > best_key:
            best, best_key = b["index"], key
    return best
