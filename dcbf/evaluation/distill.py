"""``dcbf distill``: one scene (built-in or a twin) to one checked ONNX filter, DAgger rounds included.

Stages, each a folder under DIR with ``stage.json`` (its version and config) and a done-marker
``done.json`` (its result and wall time), chained by library calls only (``dataset.collect``,
``dataset.augment``, ``student_edge.train``, ``export.writer``, ``evaluation.closed_loop``):

  probe      (only with a budget) one episode per source, augmented and trained for one epoch:
             the measured rates that size the run (``plan``)
  collect    nominal + teacher rollouts of every nominal policy           -> collect/data
  augment    teacher-labelled candidate commands per state (in place)
  train      the round-0 student from fresh weights                        -> train/student
  round1..R  DAgger: student rollouts of the current student (its ONNX file through the robot
             runtime), augmented, the current student fine-tuned on the aggregate of every dataset
             so far, then validated against the current one on the validation trials
             (``seeds.validation_trial_seed``, never the evaluation trials); the better is kept
  export     the kept student -> DIR/filter.onnx, checked by ``check_student_onnx``
  evaluate   none / teacher / student with every nominal on the evaluation trials -> evaluate/results.json

then DIR/report.json, DIR/report.md, DIR/boundary.png and DIR/curves.png (the learning curve of every training stage). A stage is reused only when its
``done.json`` was written by the same stage version and config (which includes its inputs' records);
a stage that was started and not finished is resumed (collection by episode, augmentation by block,
training mid-epoch: those resume natively), so a run killed at any moment and run again ends with the
files of an uninterrupted run. DIR/distill.json holds the request and the resolved config: another
config in the same DIR is refused, naming what differs.

Trials. Initial collection seed K (trial seed 1e6 + K), round r's student rollouts seed K + r; the
validation trials are validation seed K; the evaluation trials evaluation seed K. The four sets are
disjoint (``teacher_drake.seeds``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from dcbf.evaluation.metrics import wilson_interval
from teacher_drake.progress import progress

_log = logging.getLogger(__name__)

STAGE_VERSIONS = {"probe": 1, "collect": 2, "augment": 1, "train": 5, "round": 5, "export": 1, "evaluate": 1}
"""Bump a stage's version when its code changes what it writes: the next run redoes it and every later stage."""
STAGE_JSON = "stage.json"
DONE_JSON = "done.json"
CONFIG_JSON = "distill.json"
FILTER_ONNX = "filter.onnx"
STUDENT_NAME = "student"
"""The name the student's ``onnx:PATH`` rows get in results and reports."""
DATA_SHARE = 0.55
"""Share of a budget (after the fixed evaluation and validation episodes) given to collection + augmentation."""
VAL_FRACTION = 0.15
"""Held-out share of episodes (``TrainConfig.val_fraction``'s default), for sizing training."""


@dataclass(frozen=True)
class DistillConfig:
    """What a distillation run produces (DIR/distill.json; a rerun with another config is refused). Units SI."""

    scene: str
    """Built-in scene name or scene folder (a ``dcbf reconstruct`` twin included)."""
    nominals: tuple[str, ...] = ("expert", "forward")
    """Nominal policies of collection, student rollouts, validation and evaluation."""
    episodes: int = 20
    """Initial collection episodes per (nominal, rollout) source (rollouts nominal and teacher)."""
    per_state: int = 8
    """Augmented samples per logged state, the logged command included."""
    epochs: int = 10
    """Epochs of the round-0 student (fresh weights)."""
    lr: float = 1e-3
    """Learning rate of the round-0 student."""
    rounds: int = 1
    """DAgger rounds."""
    round_episodes: int = 10
    """Student-rollout episodes per nominal policy per round."""
    round_epochs: int = 4
    """Fine-tuning epochs per round (on the aggregate of every dataset so far)."""
    round_lr: float = 5e-4
    """Fine-tuning learning rate."""
    validation_trials: int = 10
    """Validation trials per nominal policy (validation seed ``seed``)."""
    trials: int = 20
    """Evaluation trials per (nominal, filter) (evaluation seed ``seed``)."""
    time_limit_s: float = 50.0
    """Episode time limit of collection, validation and evaluation, s."""
    seed: int = 0
    """Collection, augmentation, training, validation and evaluation seed."""
    threads: int = 1
    """Torch threads of training (1 is fastest on a shared machine)."""
    head: str = "mlp"
    """The student's action head (``StudentConfig.head``): 'mlp' (published) or 'safe-set' (half-planes + exact projection)."""
    budget_minutes: float | None = None
    """The wall-time budget the sizes were planned for, min (None: sizes as given)."""
    patience: int = 2
    """Stopping rule of every training (round 0 and each round): stop after this many epochs without a better held-out
    selection score (``TrainConfig.patience``); ``epochs`` and ``round_epochs`` are the budgets. 0 = every epoch."""
    grid_stride: int = 8
    """The encoder's last-grid stride in pixels (``StudentConfig.grid_stride``): 8 (published) or 4 (a finer grid that keeps a
    far person, issue 37)."""
    rest_hold: float = 0.0
    """Hold at rest of the deployed output, m/s^2 (``StudentConfig.rest_hold``, issue 36); from round 0 on, so the rounds'
    student rollouts, the validation and the export drive what ships. 0 = off."""

    def __post_init__(self) -> None:
        for name in ("episodes", "per_state", "epochs", "round_episodes", "round_epochs", "validation_trials", "trials", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"distill: {name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.rounds < 0 or self.patience < 0:
            raise ValueError(f"distill: rounds and patience must be >= 0, got {self.rounds}, {self.patience}")
        if self.rounds and len(self.nominals) * self.round_episodes < 2:
            raise ValueError(f"distill: a round's dataset needs >= 2 episodes (training holds one out): {len(self.nominals)} nominal(s) x "
                             f"{self.round_episodes} round-episodes; raise --round-episodes")
        if self.head not in ("mlp", "safe-set"):
            raise ValueError(f"distill: head must be 'mlp' or 'safe-set', got {self.head!r}")
        if not self.nominals or len(set(self.nominals)) != len(self.nominals):
            raise ValueError(f"distill: nominal policies must be given once each, got {self.nominals}")
        if not (self.lr > 0 and self.round_lr > 0 and self.time_limit_s > 0):
            raise ValueError(f"distill: lr, round-lr and time-limit must be > 0, got {self.lr}, {self.round_lr}, {self.time_limit_s}")
        from teacher_drake.seeds import collect_trial_seed, eval_trial_seed, validation_trial_seed

        eval_trial_seed(self.seed)
        collect_trial_seed(self.seed + self.rounds)
        validation_trial_seed(self.seed)

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "nominals": list(self.nominals)}


SIZE_FIELDS = ("episodes", "epochs", "round_episodes", "round_epochs")
"""The sizes ``plan`` chooses from a budget (each one given explicitly is kept)."""


def default_nominals(scene: str) -> tuple[str, ...]:
    """expert, il, rl, forward on a built-in scene (they ship IL and SAC policies); expert, forward elsewhere."""
    from teacher_drake.world.scene import builtin_scenes

    return ("expert", "il", "rl", "forward") if str(scene) in builtin_scenes() else ("expert", "forward")


# ------------------------------------------------------------------------------------------ budget plan


@dataclass(frozen=True)
class Rates:
    """Measured speeds that size a run (one worker unless noted)."""

    episode_s: float
    """Wall time of one collection episode on one worker, s."""
    steps_per_episode: float
    """Logged steps (states) per episode."""
    augment_s_per_state: float
    """Augmentation time per logged state at the run's ``per_state``, s."""
    train_s_per_state: float
    """Training time per state per epoch (held-out metrics included), s."""


@dataclass(frozen=True)
class Plan:
    """A run's sizes and its estimated wall time per part, s."""

    config: DistillConfig
    estimate_s: dict[str, float]

    def text(self) -> str:
        c = self.config
        lines = [
            f"plan: {len(c.nominals)} nominal(s) {','.join(c.nominals)}; collect {c.episodes} episodes per source x {2 * len(c.nominals)} sources, "
            f"{c.per_state} samples per state; train {c.epochs} epochs; {c.rounds} DAgger round(s) of {c.round_episodes} student episodes per nominal "
            f"and {c.round_epochs} fine-tuning epochs; {c.validation_trials} validation and {c.trials} evaluation trials per nominal"
        ]
        if self.estimate_s:
            parts = ", ".join(f"{k} {v / 60:.1f}" for k, v in self.estimate_s.items())
            lines.append(f"estimated minutes: {parts}; total {sum(self.estimate_s.values()) / 60:.1f}" + (f" of a {c.budget_minutes:g}-minute budget" if c.budget_minutes else ""))
        return "\n".join(lines)


def estimate(config: DistillConfig, rates: Rates, workers: int) -> dict[str, float]:
    """Estimated wall time (s) of ``config`` at ``rates`` with ``workers`` episode workers: data (collection and
    augmentation, the rounds' student rollouts included), train (the rounds' fine-tuning included), validate, evaluate.

    Episodes parallelise perfectly over workers in this model; training is one process.
    """
    n = len(config.nominals)
    episode = rates.episode_s / workers
    per_episode = episode + rates.steps_per_episode * rates.augment_s_per_state
    initial, per_round = 2 * n * config.episodes, n * config.round_episodes
    states0 = (1 - VAL_FRACTION) * initial * rates.steps_per_episode
    round_states = (1 - VAL_FRACTION) * per_round * rates.steps_per_episode
    state_epochs = config.epochs * states0 + sum(config.round_epochs * (states0 + r * round_states) for r in range(1, config.rounds + 1))
    return {
        "data": (initial + config.rounds * per_round) * per_episode,
        "train": state_epochs * rates.train_s_per_state,
        "validate": (config.rounds + 1) * n * config.validation_trials * episode if config.rounds else 0.0,
        "evaluate": 3 * n * config.trials * episode,
    }


def plan(base: DistillConfig, given: Sequence[str], rates: Rates | None, budget_s: float | None, workers: int) -> Plan:
    """Size ``base`` for ``budget_s`` of wall time at ``rates``: the sizes in ``SIZE_FIELDS`` not in ``given`` are chosen.

    With both free, ``episodes`` is the largest count whose data stay within ``DATA_SHARE`` of what validation
    and evaluation leave, then ``epochs`` the largest whose total fits; with one free, the largest that fits.
    Free round sizes are half the initial ones (rounded up). Without a budget ``base`` is kept (and estimated
    when rates are known). Raises ValueError when even the smallest run does not fit the budget.
    """
    if budget_s is None or rates is None:
        return Plan(base, estimate(base, rates, workers) if rates is not None else {})
    free = [f for f in SIZE_FIELDS if f not in given]

    def sized(episodes: int, epochs: int) -> DistillConfig:
        values = {"episodes": episodes, "epochs": epochs, "round_episodes": math.ceil(episodes / 2), "round_epochs": math.ceil(epochs / 2)}
        return replace(base, **{f: values[f] for f in free})

    def total(c: DistillConfig) -> float:
        return sum(estimate(c, rates, workers).values())

    smallest = sized(1, 1)
    if total(smallest) > budget_s:
        raise ValueError(f"--budget-minutes {budget_s / 60:g}: the smallest run needs {total(smallest) / 60:.1f} minutes at the measured rates "
                         f"({Plan(smallest, {}).text()}); give more minutes, or fewer trials, validation trials or rounds")

    def largest(fits: Callable[[int], bool]) -> int:
        """The largest k >= 1 with fits(k), for fits true at 1 and monotone."""
        hi = 2
        while fits(hi) and hi < 10**6:
            hi *= 2
        lo = hi // 2
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if fits(mid) else (lo, mid)
        return lo

    episodes, epochs = base.episodes, base.epochs
    if "episodes" in free and "epochs" in free:
        fixed = estimate(smallest, rates, workers)
        share = DATA_SHARE * (budget_s - fixed["validate"] - fixed["evaluate"])
        episodes = largest(lambda e: estimate(sized(e, 1), rates, workers)["data"] <= share and total(sized(e, 1)) <= budget_s)
        epochs = largest(lambda k: total(sized(episodes, k)) <= budget_s)
    elif "episodes" in free:
        episodes = largest(lambda e: total(sized(e, epochs)) <= budget_s)
    elif "epochs" in free:
        epochs = largest(lambda k: total(sized(episodes, k)) <= budget_s)
    config = sized(episodes, epochs)
    return Plan(config, estimate(config, rates, workers))


# ------------------------------------------------------------------------------------------ stages on disk


class ConfigMismatch(ValueError):
    """DIR holds a run of another config (the message names every difference)."""


def _digest(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()[:16]


def _write_json(path: Path, value: Any) -> Path:
    """Write JSON atomically (a kill leaves the old file or the new one, never half of one)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(value, indent=1, default=str))
    os.replace(tmp, path)
    return path


def _differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        return [d for k in sorted(set(old) | set(new)) for d in _differences(old.get(k), new.get(k), f"{prefix}{k}.")]
    return [] if old == new else [f"{prefix.rstrip('.')}: {old!r} in DIR, {new!r} now"]


@dataclass
class Stage:
    """One stage folder: ``stage.json`` is written when it starts, ``done.json`` (its result, wall time) when it ends."""

    name: str
    folder: Path
    record: dict
    """{stage, version, config}: what made (or makes) this folder's contents."""

    @property
    def key(self) -> str:
        return _digest(self.record)

    def done(self) -> dict | None:
        """The finished result when this folder was finished by the same record, else None."""
        path = self.folder / DONE_JSON
        if path.is_file():
            done = json.loads(path.read_text())
            if done["record"] == self.record:
                return done
        return None

    def start(self) -> None:
        """Keep a started folder of the same record (to resume); clear one made by another version or config."""
        path = self.folder / STAGE_JSON
        if self.folder.exists() and (not path.is_file() or json.loads(path.read_text()) != self.record):
            _log.info("distill: %s was made by another stage version or input; redoing it", self.folder)
            shutil.rmtree(self.folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        _write_json(path, self.record)

    def finish(self, result: dict, wall_s: float) -> dict:
        done = {"record": self.record, "result": result, "wall_s": wall_s}
        _write_json(self.folder / DONE_JSON, done)
        return done


Hook = Callable[[str, str], None]
"""Called with (stage name, 'start' | 'end') around every stage (tests kill the process there)."""
Validator = Callable[[Path, DistillConfig, int], dict]
"""Validates the ONNX file of a round's student (round 0: the first one) on the validation trials:
returns {'SR', 'CFR', 'rows'} (rates in [0, 1])."""


# ------------------------------------------------------------------------------------------ validation


def validate_on_trials(onnx_file: Path, config: DistillConfig, round_index: int, *, workers: int = 1, quiet: bool = False) -> dict:
    """SR and CFR of ``onnx:onnx_file`` with every nominal on ``config.validation_trials`` validation trials each.

    The trials are ``scenarios.sample_trials(scene, seeds.validation_trial_seed(seed), n)``: never an
    evaluation or collection trial. Returns {'SR', 'CFR' (pooled over nominals, in [0, 1]), 'rows' (one
    ``EvalResult.to_json`` per nominal, per-trial records kept)}.
    """
    from dcbf.evaluation.closed_loop import pair_result, run_trials
    from teacher_drake.seeds import validation_trial_seed
    from teacher_drake.world.scenarios import sample_trials
    from teacher_drake.world.simulation import WorldConfig

    world = WorldConfig(time_limit_s=config.time_limit_s)
    spec = f"onnx:{onnx_file}"
    trials = sample_trials(config.scene, validation_trial_seed(config.seed), config.validation_trials, world.limits)
    jobs = [(n, spec, t) for n in config.nominals for t in trials]
    desc = f"validate round {round_index}"
    outputs = run_trials(config.scene, world, jobs, workers, desc=desc, quiet=quiet)
    by = {(n, i): r for n, _, i, r in outputs}
    rows = [pair_result(str(config.scene), n, STUDENT_NAME, config.seed, [by[(n, t.index)] for t in trials], world.time_limit_s, "validation")
            for n in config.nominals]
    k = len(rows)
    return {
        "SR": sum(r.metrics["SR"] for r in rows) / k,
        "CFR": sum(r.metrics["CFR"] for r in rows) / k,
        "trials": k * config.validation_trials,
        "rows": [{key: v for key, v in r.to_json().items() if key != "nominal_file"} for r in rows],
    }


def better(candidate: dict, previous: dict) -> bool:
    """Whether a round's student replaces the current one: a higher SR + CFR on the validation trials (a tie keeps the candidate,
    which was trained on more of the states the students drive into)."""
    return candidate["SR"] + candidate["CFR"] >= previous["SR"] + previous["CFR"]


# ------------------------------------------------------------------------------------------ the run


@dataclass
class _Run:
    """The state of one invocation: where, how, and the stages finished so far."""

    config: DistillConfig
    out: Path
    workers: int
    address: str | None
    quiet: bool
    hook: Hook | None
    validator: Validator
    compile: bool = False
    """Train through ``torch.compile`` (``TrainConfig.compile``): how, not what, so no stage's record names it."""
    stages: dict[str, dict] = field(default_factory=dict)
    """Stage name -> its done.json, in order."""

    @property
    def world(self):
        from teacher_drake.world.simulation import WorldConfig

        return WorldConfig(time_limit_s=self.config.time_limit_s)

    def stage(self, name: str, kind: str, config: dict, make: Callable[[Path], dict]) -> dict:
        """Reuse stage ``name`` when finished by the same record, else (re)run ``make(folder)``; returns its result."""
        after = [Stage(n, self.out / n, d["record"]).key for n, d in self.stages.items()][-1:]
        stage = Stage(name, self.out / name, {"stage": kind, "version": STAGE_VERSIONS[kind], "config": config, "after": after})
        done = stage.done()
        if done is not None:
            _log.info("distill: %s done by an earlier run, reusing it", name)
        else:
            if self.hook:
                self.hook(name, "start")
            stage.start()
            started = time.perf_counter()
            done = stage.finish(make(stage.folder), time.perf_counter() - started)
            if self.hook:
                self.hook(name, "end")
        self.stages[name] = done
        return done["result"]

    def collect(self, folder: Path, **kwargs) -> dict:
        from dcbf.evaluation.filters import REGISTRY
        from teacher_drake.dataset.collect import CollectConfig, collect

        config = CollectConfig(**{"scene": self.config.scene, "nominals": self.config.nominals, "seed": self.config.seed, "world": self.world, **kwargs})
        report = collect(config, folder, workers=self.workers, address=self.address, quiet=self.quiet, filters=REGISTRY if config.student else None)
        return _totals(report.to_json())

    def augment(self, data: Path) -> dict:
        from teacher_drake.dataset.augment import AugmentConfig, augment

        return _totals(augment(data, AugmentConfig(per_state=self.config.per_state, seed=self.config.seed), quiet=self.quiet).to_json())

    def train(self, datasets: list[Path], folder: Path, **kwargs) -> dict:
        from student_edge.train import TrainConfig, train

        config = TrainConfig(seed=self.config.seed, threads=self.config.threads, compile=self.compile, model=_model(self.config), patience=self.config.patience, **kwargs)
        if not (folder / "report.json").is_file():  # train writes it last, after student.pt
            train(datasets, folder, config, resume=(folder / "last.pt").is_file(), quiet=self.quiet)
        report = json.loads((folder / "report.json").read_text())
        return {k: report[k] for k in ("train_episodes", "val_episodes", "train_states", "val_states", "train_samples", "val_samples", "epochs_done", "best_epoch", "stopped", "held_out")}

    def export(self, checkpoint: Path, onnx_file: Path, dataset: Path) -> dict:
        """Export ``checkpoint`` to ``onnx_file`` (kept only once checked) unless a finished export is there."""
        from export.check import check_student_onnx
        from export.writer import export_student

        if not onnx_file.is_file():
            export_student(checkpoint, onnx_file, dataset=dataset, seed=self.config.seed)
        return check_student_onnx(onnx_file, checkpoint, dataset=dataset, seed=self.config.seed).to_dict()

    def validate(self, onnx_file: Path, folder: Path, round_index: int) -> dict:
        path = folder / "validation.json"
        if not path.is_file():
            _write_json(path, self.validator(onnx_file, self.config, round_index))
        return json.loads(path.read_text())


def main(
    config: DistillConfig,
    out: str | Path,
    *,
    given: Sequence[str] = SIZE_FIELDS,
    workers: int = 1,
    address: str | None = None,
    quiet: bool = False,
    hook: Hook | None = None,
    validator: Validator | None = None,
    compile: bool = False,
) -> Path:
    """Run (or resume) the distillation of ``config`` into ``out``; returns ``out/report.json``.

    Args:
        config: what to distil; with ``budget_minutes`` its sizes not in ``given`` are replaced by ``plan``'s.
        out: the run folder DIR (see the module docstring).
        given: the sizes (``SIZE_FIELDS``) the user set explicitly; they win over the budget plan.
        workers: parallel episode workers of collection, validation and evaluation (1: in process, no Ray).
        address: a Ray cluster address for collection and the final evaluation (None: a local Ray with ``workers``
            CPUs); validation trials run on a local Ray.
        quiet: no progress output (the plan is still printed).
        hook: called with (stage, 'start' | 'end') around every stage that runs.
        validator: replaces ``validate_on_trials`` (tests inject one to build a worse round).
        compile: train through ``torch.compile`` (``TrainConfig.compile``); a run may be resumed with it switched.
    Raises:
        ConfigMismatch (a ValueError) when ``out`` holds a run of another config; ValueError for bad input.
    """
    from student_edge.model import StudentConfig
    from teacher_drake.nominal.registry import check_nominal
    from teacher_drake.world.scene import load_scene

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    load_scene(config.scene)  # a bad scene, policy or model setting fails before anything is written
    StudentConfig(**_model(config))
    for spec in config.nominals:
        check_nominal(spec, config.scene)
    out = Path(out)
    run = _Run(config, out, workers, address, quiet, hook, validator or (lambda f, c, r: validate_on_trials(f, c, r, workers=workers, quiet=quiet)), compile)
    request = {"config": config.to_json(), "given": sorted(given), **({"workers": workers} if config.budget_minutes is not None else {})}
    _check_same(out, "request", request)
    out.mkdir(parents=True, exist_ok=True)
    for stale in [*out.glob(".*.tmp*"), *out.glob("*/.*.tmp*")]:  # what a kill left of an atomic write (ours, export's)
        stale.unlink()
    started = time.perf_counter()
    rates = None
    budget_s = None
    if config.budget_minutes is not None:
        if config.budget_minutes <= 0:
            raise ValueError(f"--budget-minutes must be > 0, got {config.budget_minutes}")
        probe = run.stage("probe", "probe", {k: request["config"][k] for k in ("scene", "nominals", "per_state", "time_limit_s", "seed", "threads")}, lambda f: _probe(run, f))
        rates = Rates(**probe["rates"])
        budget_s = 60.0 * config.budget_minutes - run.stages["probe"]["wall_s"]
    the_plan = plan(config, given, rates, budget_s, workers)
    config = run.config = the_plan.config
    print(the_plan.text(), flush=True)
    _check_same(out, "config", config.to_json())
    _write_json(out / CONFIG_JSON, {"request": request, "config": config.to_json(), "plan": {"estimate_s": the_plan.estimate_s, "rates": asdict(rates) if rates else None}})

    c = config.to_json()
    data = out / "collect" / "data"
    names = ["collect", "augment", "train", *(f"round{r}" for r in range(1, config.rounds + 1)), "export", "evaluate"]
    datasets = [data]
    current: dict[str, Any] = {}

    def do(name: str) -> None:
        nonlocal current
        if name == "collect":
            run.stage(name, name, _pick(c, "scene", "nominals", "episodes", "seed", "time_limit_s"), lambda f: run.collect(f / "data", episodes=config.episodes))
        elif name == "augment":
            run.stage(name, name, _pick(c, "per_state", "seed"), lambda f: run.augment(data))
        elif name == "train":
            keys = ("epochs", "lr", "seed", "threads", "head", "rounds", "validation_trials", "patience")
            current = run.stage(name, name, {**_pick(c, *keys), **_model_fields(c)}, lambda f: _train0(run, f, data))
        elif name.startswith("round"):
            r = int(name.removeprefix("round"))
            keys = ("round_episodes", "round_epochs", "round_lr", "per_state", "validation_trials", "seed", "threads", "patience")
            result = run.stage(name, "round", {"round": r, **_pick(c, *keys)}, lambda f: _round(run, f, r, current, list(datasets)))
            datasets.append(out / name / "data")
            current = result["current"]
        elif name == "export":
            run.stage(name, name, {"from": current["from"]}, lambda f: {"from": current["from"], "check": run.export(out / current["checkpoint"], out / FILTER_ONNX, data)})
        else:
            run.stage(name, name, _pick(c, "trials", "seed", "nominals"), lambda f: _evaluate(run, f))

    for name in progress(names, desc="distill", quiet=quiet):
        do(name)
    return _report(run, time.perf_counter() - started, current)


def _totals(report: dict) -> dict:
    """A collection or augmentation report without what only this invocation did (``new_*``): a resumed stage records what an uninterrupted one does."""
    return {k: v for k, v in report.items() if not k.startswith("new_")}


def _pick(d: dict, *keys: str) -> dict:
    return {k: d[k] for k in keys}


MODEL_FIELDS = ("grid_stride", "rest_hold")
"""``DistillConfig`` fields that are ``StudentConfig`` fields of every student the run trains."""


def _model_fields(c: dict) -> dict:
    """The ``MODEL_FIELDS`` of config ``c`` that differ from their defaults: the train stage's record and the model overrides.
    Defaults are left out, so a run recorded before these fields existed keeps its finished stages."""
    base = DistillConfig(scene="")
    return {k: c[k] for k in MODEL_FIELDS if c[k] != getattr(base, k)}


def _model(config: DistillConfig) -> dict:
    """The ``StudentConfig`` overrides of every student ``config`` trains (``TrainConfig.model``)."""
    return {"head": config.head, **_model_fields(config.to_json())}


def _with_defaults(stored: dict) -> dict:
    """A stored request or config with every ``DistillConfig`` field it predates set to that field's default (a run
    started before the field existed resumes as the default's run)."""
    from dataclasses import MISSING, fields

    config = stored.get("config", stored)
    filled = {**{f.name: f.default for f in fields(DistillConfig) if f.default is not MISSING}, **config}
    return {**stored, "config": filled} if "config" in stored else filled


def _check_same(out: Path, part: str, value: dict) -> None:
    """Refuse ``out`` when its distill.json records another ``part`` (request or resolved config)."""
    path = out / CONFIG_JSON
    if not path.is_file():
        return
    diff = _differences(_with_defaults(json.loads(path.read_text())[part]), value)
    if diff:
        raise ConfigMismatch(f"{out} holds a distillation of another config ({'; '.join(diff)}): rerun with the same arguments to resume it, or choose another --out")


def _probe(run: _Run, folder: Path) -> dict:
    """One episode per source, augmented, one training epoch: the rates ``plan`` sizes the run with."""
    collected = run.collect(folder / "data", episodes=1)
    aug = run.augment(folder / "data")
    started = time.perf_counter()
    run.train([folder / "data"], folder / "student", epochs=1, lr=run.config.lr)
    train_s = time.perf_counter() - started
    report = json.loads((folder / "student" / "report.json").read_text())
    episodes, steps = collected["episodes"], collected["transitions"]
    rates = Rates(
        episode_s=collected["time_s"] * run.workers / max(1, episodes),
        steps_per_episode=steps / max(1, episodes),
        augment_s_per_state=aug["time_s"] / max(1, aug["states"]),
        train_s_per_state=train_s / max(1, report["train_states"]),
    )
    return {"rates": asdict(rates), "collect": collected, "augment": aug}


def _train0(run: _Run, folder: Path, data: Path) -> dict:
    """The round-0 student from fresh weights; its ONNX file (for the first round's rollouts) and its validation when rounds follow."""
    trained = run.train([data], folder / "student", epochs=run.config.epochs, lr=run.config.lr)
    current = {"from": "train", "checkpoint": "train/student/student.pt", "onnx": "train/filter.onnx"}
    if run.config.rounds:
        run.export(folder / "student" / "student.pt", folder / FILTER_ONNX, data)
        current["validation"] = _summary(run.validate(folder / FILTER_ONNX, folder, 0))
    return {**current, "train": trained, "current": current}


def _summary(validation: dict) -> dict:
    return {"SR": validation["SR"], "CFR": validation["CFR"], "trials": validation["trials"]}


def _round(run: _Run, folder: Path, r: int, current: dict, datasets: list[Path]) -> dict:
    """DAgger round ``r``: student rollouts of ``current``, augmentation, fine-tuning on the aggregate, validation, the better kept."""
    out, c = run.out, run.config
    data = folder / "data"
    # Like evaluation, no at-rest ending: the student's own long rests, yaws and hovers before a wall get labels.
    collected = run.collect(data, rollouts=("student",), episodes=c.round_episodes, seed=c.seed + r, student=f"onnx:{out / current['onnx']}", rest_stop_s=None)
    aug = run.augment(data)
    trained = run.train([*datasets, data], folder / "student", epochs=c.round_epochs, lr=c.round_lr, init=str(out / current["checkpoint"]))
    run.export(folder / "student" / "student.pt", folder / FILTER_ONNX, data)
    validation = _summary(run.validate(folder / FILTER_ONNX, folder, r))
    kept = better(validation, current["validation"])
    candidate = {"from": folder.name, "checkpoint": f"{folder.name}/student/student.pt", "onnx": f"{folder.name}/{FILTER_ONNX}", "validation": validation}
    return {"round": r, "collect": collected, "augment": aug, "train": trained, "validation": validation, "previous": current, "kept": kept,
            "current": candidate if kept else current}


def _evaluate(run: _Run, folder: Path) -> dict:
    """none / teacher / the exported student with every nominal on the evaluation trials; results.json rows as ``dcbf eval --json``."""
    from dcbf.evaluation.closed_loop import evaluate, markdown_table, write_json

    c = run.config
    spec = f"onnx:{run.out / FILTER_ONNX}"
    results = evaluate(c.scene, list(c.nominals), ["none", "teacher", spec], trials=c.trials, seed=c.seed, num_workers=run.workers, world_config=run.world, quiet=run.quiet, address=run.address)
    results = [replace(r, filter=STUDENT_NAME) if r.filter == spec else r for r in results]
    write_json(results, folder / "results.json")
    (folder / "results.md").write_text(markdown_table(results) + "\n")
    return {"results": "evaluate/results.json"}


# ------------------------------------------------------------------------------------------ report


def _report(run: _Run, wall_s: float, current: dict) -> Path:
    """DIR/report.json, DIR/report.md and DIR/boundary.png from the finished stages; returns report.json."""
    out, c = run.out, run.config
    evaluation = json.loads((out / "evaluate" / "results.json").read_text())
    done = run.stages
    kept_train = done["train"]["result"]["train"] if current["from"] == "train" else done[current["from"]]["result"]["train"]
    rounds = []
    for r in range(1, c.rounds + 1):
        res = done[f"round{r}"]["result"]
        v = res["validation"]
        rounds.append({"round": r, "SR": v["SR"], "CFR": v["CFR"], "trials": v["trials"], "SR_95": wilson_interval(round(v["SR"] * v["trials"]), v["trials"]),
                       "CFR_95": wilson_interval(round(v["CFR"] * v["trials"]), v["trials"]), "previous": {k: res["previous"]["validation"][k] for k in ("SR", "CFR")},
                       "previous_from": res["previous"]["from"], "kept": res["kept"], "student_episodes": res["collect"]["episodes"],
                       "student_transitions": res["collect"]["transitions"], "samples": res["augment"]["samples"], "train_states": res["train"]["train_states"]})
    data = {"collect": _pick(done["collect"]["result"], "episodes", "transitions", "infeasible", "intervention_rate"),
            "augment": _pick(done["augment"]["result"], "states", "samples", "feasible"),
            "train": {k: v for k, v in kept_train.items() if k != "held_out"}}
    boundary = _boundary(out, current)
    from student_edge.curves import stages_of
    from student_edge.plots import curves_figure

    curves_figure(stages_of(out), out / "curves.png", title=f"dcbf distill {c.scene}: learning curves per training stage")
    stopping = {name: {"reason": d["result"]["train"]["stopped"]["reason"], "after_epoch": d["result"]["train"]["stopped"]["after_epoch"],
                       "best_epoch": d["result"]["train"]["best_epoch"], "max_epochs": d["result"]["train"]["stopped"]["max_epochs"]}
                for name, d in done.items() if name == "train" or name.startswith("round")}
    report = {
        "config": c.to_json(),
        "out": str(out),
        "stages": {name: round(d["wall_s"], 2) for name, d in done.items()},
        "wall_s": round(wall_s, 2),
        "data": data,
        "round0": done["train"]["result"].get("validation"),
        "rounds": rounds,
        "kept": current["from"],
        "student": current["checkpoint"],
        "held_out": kept_train["held_out"],
        "filter": {"path": FILTER_ONNX, "check": done["export"]["result"]["check"]},
        "evaluation": evaluation,
        "evaluation_95": [{"nominal": r["nominal"], "filter": r["filter"], "SR_95": wilson_interval(round(r["SR"] * r["trials"]), r["trials"]),
                           "CFR_95": wilson_interval(round(r["CFR"] * r["trials"]), r["trials"])} for r in evaluation],
        "boundary": boundary,
        "stopping": stopping,
        "curves": "curves.png",
    }
    (out / "report.md").write_text(markdown(report))
    return _write_json(out / "report.json", report)


def _boundary(out: Path, current: dict) -> str | None:
    """The kept student's boundary figure at the held-out state (of the first dataset) where the teacher moves the command most."""
    import numpy as np

    from student_edge.plots import boundary_figure
    from teacher_drake.dataset.store import open_dataset

    run_folder = (out / current["checkpoint"]).parent
    val_episodes = json.loads((run_folder / "config.json").read_text())["split"]["val_episodes"][0]
    ds = open_dataset(out / "collect" / "data")
    rows = np.concatenate([np.arange(ds.episode_slice(e).start, ds.episode_slice(e).stop) for e in val_episodes]) if val_episodes else np.arange(ds.n_transitions)
    feasible = ds.read("feasible", rows).astype(bool)
    if not feasible.any():
        return None
    change = np.abs(ds.read("u_safe", rows) - ds.read("u_nom", rows)).max(axis=1)
    change[~feasible] = -1.0
    boundary_figure(str(out / current["checkpoint"]), str(out / "collect" / "data"), int(rows[int(np.argmax(change))]), out / "boundary.png")
    return "boundary.png"


def _pct(x: float) -> str:
    return f"{100 * x:.0f}"


def markdown(report: dict) -> str:
    """report.md: data sizes, per-round validation, the closed-loop table with 95 % intervals, held-out metrics, wall time per stage."""
    c, d = report["config"], report["data"]
    lines = [f"# dcbf distill: {c['scene']}", "",
             f"Nominal policies {', '.join(c['nominals'])}; seed {c['seed']}; kept student: `{report['kept']}`; filter `{report['filter']['path']}` "
             f"(checked: max |onnxruntime - pytorch| {max(report['filter']['check']['max_abs_err'].values()):.1e}).", "",
             "## Data", "", "| dataset | episodes | states | augmented samples |", "|---|---:|---:|---:|",
             f"| collect (nominal + teacher rollouts) | {d['collect']['episodes']} | {d['collect']['transitions']} | {d['augment']['samples']} |"]
    for r in report["rounds"]:
        lines.append(f"| round {r['round']} (student rollouts) | {r['student_episodes']} | {r['student_transitions']} | {r['samples']} |")
    t = d["train"]
    lines += ["", f"Kept student's training: {t['train_episodes']} episodes / {t['train_states']} states / {t['train_samples']} samples, "
              f"held out {t['val_episodes']} episodes / {t['val_states']} states; best epoch {t['best_epoch']} of {t['epochs_done']}.", "",
              f"Stopping rule: no better held-out selection score for {c['patience']} epochs, or the stage's epochs. "
              + "; ".join(f"{name}: stopped after epoch {s['after_epoch']} of {s['max_epochs']} ({s['reason']}), best {s['best_epoch']}" for name, s in report["stopping"].items())
              + ". Learning curves: `curves.png`.", ""]
    if report["rounds"]:
        r0 = report["round0"]
        lines += ["## DAgger rounds (validation trials, never evaluation trials)", "",
                  f"Round-0 student: SR {_pct(r0['SR'])} %, CFR {_pct(r0['CFR'])} % on {r0['trials']} validation trials.", "",
                  "| round | SR (%) [95 %] | CFR (%) [95 %] | previous SR / CFR (%) | trials | kept |", "|---:|---|---|---|---:|---|"]
        for r in report["rounds"]:
            lines.append(f"| {r['round']} | {_pct(r['SR'])} [{_pct(r['SR_95'][0])}, {_pct(r['SR_95'][1])}] | {_pct(r['CFR'])} [{_pct(r['CFR_95'][0])}, {_pct(r['CFR_95'][1])}] "
                         f"| {_pct(r['previous']['SR'])} / {_pct(r['previous']['CFR'])} ({r['previous_from']}) | {r['trials']} | {'yes' if r['kept'] else 'no'} |")
        lines.append("")
    lines += ["## Closed loop on the evaluation trials", "", "| nominal | filter | trials | SR (%) [95 %] | CFR (%) [95 %] | m (m) | T (s) | S (%) | D (%) | TO (%) |",
              "|---|---|---:|---|---|---:|---:|---:|---:|---:|"]
    for r, ci in zip(report["evaluation"], report["evaluation_95"]):
        lines.append(f"| {r['nominal']} | {r['filter']} | {r['trials']} | {_pct(r['SR'])} [{_pct(ci['SR_95'][0])}, {_pct(ci['SR_95'][1])}] | "
                     f"{_pct(r['CFR'])} [{_pct(ci['CFR_95'][0])}, {_pct(ci['CFR_95'][1])}] | {r['margin_m']:.2f} | {r['T_s']:.1f} | {_pct(r['S'])} | {_pct(r['D'])} | {_pct(r['TO'])} |")
    h = report["held_out"]
    lines += ["", "## Held-out metrics of the kept student", "", "| P | R | err. interv. | err. untouched | MSE | vis. acc. | boundary IoU |", "|---:|---:|---:|---:|---:|---:|---:|",
              "| " + " | ".join("n/a" if h.get(k) is None else f"{h[k]:.3f}" for k in ("precision", "recall", "action_error_intervened", "action_error_untouched", "mse", "visibility_accuracy", "boundary_iou")) + " |",
              "", "## Wall time per stage", "", "| stage | wall (s) |", "|---|---:|"]
    lines += [f"| {name} | {s:.0f} |" for name, s in report["stages"].items()]
    lines += ["", f"Boundary figure: `{report['boundary']}`." if report["boundary"] else "No feasible held-out state: no boundary figure."]
    return "\n".join(lines) + "\n"
