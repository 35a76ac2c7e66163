"""Collection: roll out nominal policies in the world, label every step with the teacher, store whole episodes.

For each nominal policy P and rollout type R (``store.ROLLOUTS``) N episodes run:
``nominal`` rollouts execute u_nom and record the teacher's answer as a counterfactual label,
``teacher`` rollouts execute the teacher's output (its braking fallback where the QP is
infeasible), ``student`` rollouts execute a student filter's output (``CollectConfig.student``, run
through the robot runtime) so the teacher labels the states the student itself drives into
(DAgger-style: the cure for a student that drifts off the teacher's state distribution). Every step is logged, infeasible ones included (so histories stay whole) but
flagged; they are no training samples.

Standing still. A rollout whose robot has been at rest (speed below ``limits.STOPPED_SPEED_MPS``)
for ``CollectConfig.rest_stop_s`` (3 s by default) ends there, outcome 'at_rest' (a store outcome,
never an evaluation one): a teacher that stops in front of a wall would otherwise log the same
standing, mostly infeasible state until the time limit. Evaluation episodes run unchanged.

Trials. Collection seed K draws trial seed ``seeds.collect_trial_seed(K)`` = 1e6 + K, a
namespace evaluation (seeds < 1e6) and nominal-policy training (>= 2e6) never use. Every
episode gets its own trial: job j = e * S + s (episode e of source s, S sources) runs trial
index j. Jobs are committed in this order, so a partial dataset is balanced over sources and a
resumed run continues exactly where the committed prefix ends. The student's validation data
are held-out collected episodes (whole episodes, e.g. by ``trial_index``), so training,
validation and evaluation never share a trial.

Exactness of the stored labels: the teacher labels the values as stored (u_nom, ray ranges and
the human radius rounded to float32 first), so relabelling a stored state offline
(``Dataset.privileged`` + ``Teacher.relabel``) reproduces the logged label bit for bit.

Episodes run in parallel through Ray (one actor per worker, each with its own world);
``workers = 1`` runs in this process without Ray. Only this process writes the store.
"""

from __future__ import annotations

import importlib.metadata
import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from teacher_drake.cbf.perception import human_seen
from teacher_drake.config import to_dict
from teacher_drake.dataset.store import OUTCOMES, ROLLOUTS, DatasetWriter, EpisodeData, open_dataset
from teacher_drake.limits import STOPPED_SPEED_MPS
from teacher_drake.observation import HISTORY_LENGTH
from teacher_drake.parallel import one_torch_thread
from teacher_drake.policy import FilterSource
from teacher_drake.progress import progress
from teacher_drake.world.simulation import WorldConfig

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CollectConfig:
    """What a collection run produces (its hash guards the output folder). Units SI."""

    scene: str
    """Built-in scene name or scene folder / scene.yaml (a ``dcbf reconstruct`` twin included)."""
    nominals: tuple[str, ...] = ("expert",)
    """Nominal policy specs (``nominal.registry.load_nominal``)."""
    rollouts: tuple[str, ...] = ("nominal", "teacher")
    """Rollout types, from ``store.ROLLOUTS`` (default: the published two; 'student' needs ``student``)."""
    episodes: int = 10
    """Episodes per (nominal, rollout) source."""
    seed: int = 0
    """Collection seed K (trial seed 1e6 + K)."""
    world: WorldConfig = field(default_factory=WorldConfig)
    """World settings (the teacher is ``cbf.teacher.teacher_config_for`` of this world)."""
    student: str | None = None
    """Filter spec executed by ``student`` rollouts (``student``: the shipped one for the scene, or ``onnx:PATH``);
    required by, and only allowed with, the ``student`` rollout type."""
    rest_stop_s: float | None = None
    """End a rollout once the robot has been at rest (speed < ``limits.STOPPED_SPEED_MPS``) for this long, s;
    its outcome is 'at_rest'. None (default) runs every rollout to the world's own ending (goal, collision, time
    limit), as evaluation does: the closed loop parks before a wall for hundreds of steps, and training balances
    those long rests by weight (``TrainConfig.rest_run_steps``), not by ending the rollout."""

    def __post_init__(self) -> None:
        if not self.nominals:
            raise ValueError("CollectConfig.nominals: need at least one nominal policy")
        if len(set(self.nominals)) != len(self.nominals) or len(set(self.rollouts)) != len(self.rollouts):
            raise ValueError(f"CollectConfig: nominals {self.nominals} and rollouts {self.rollouts} must not repeat")
        bad = [r for r in self.rollouts if r not in ROLLOUTS]
        if bad or not self.rollouts:
            raise ValueError(f"CollectConfig.rollouts: {bad or 'none given'}; choose from {', '.join(ROLLOUTS)}")
        if self.episodes < 1:
            raise ValueError(f"CollectConfig.episodes must be >= 1, got {self.episodes}")
        if ("student" in self.rollouts) != (self.student is not None):
            raise ValueError(
                "CollectConfig: 'student' rollouts need a student filter (--student student or onnx:PATH), and --student needs the 'student' rollout type"
                if self.student is None
                else f"CollectConfig: --student {self.student} is only used by 'student' rollouts; add 'student' to the rollout types"
            )
        if self.student is not None and not (self.student == "student" or self.student.startswith("onnx:")):
            raise ValueError(f"CollectConfig.student must be 'student' or 'onnx:PATH', got {self.student!r}")
        if self.rest_stop_s is not None and not self.rest_stop_s > 0.0:
            raise ValueError(f"CollectConfig.rest_stop_s (--rest-stop) must be > 0 s, or None (--rest-stop 0) never to end at rest; got {self.rest_stop_s}")
        from teacher_drake.seeds import collect_trial_seed

        collect_trial_seed(self.seed)  # ValueError outside the collection namespace

    @property
    def sources(self) -> list[tuple[str, str]]:
        """(nominal, rollout) pairs in job order."""
        return [(n, r) for n in self.nominals for r in self.rollouts]

    def jobs(self) -> list[tuple[int, str, str]]:
        """(trial index, nominal, rollout) of every episode, in commit order (episode-major)."""
        sources = self.sources
        return [(e * len(sources) + s, *sources[s]) for e in range(self.episodes) for s in range(len(sources))]


@dataclass(frozen=True)
class CollectReport:
    """What a collection run did (``dcbf collect`` prints it)."""

    folder: Path
    episodes: int
    """Committed episodes in the folder (all runs)."""
    new_episodes: int
    """Episodes this run added (0 when the folder was complete)."""
    transitions: int
    new_transitions: int
    infeasible: int
    """Logged steps whose QP was infeasible (all runs)."""
    intervention_rate: float
    """Share of feasible logged steps whose label differs from u_nom (all runs)."""
    time_s: float
    """Wall time of this run, s."""
    startup_s: float = 0.0
    """Wall time until each worker's first episode was committed (start-up: worlds, Ray, compiled code), s."""
    startup_transitions: int = 0
    """Transitions committed by then."""

    @property
    def transitions_per_s(self) -> float:
        """New transitions per second of wall time, start-up included."""
        return self.new_transitions / self.time_s if self.time_s > 0 else 0.0

    @property
    def steady_transitions_per_s(self) -> float:
        """New transitions per second after the start-up (``startup_s``): the rate a long run approaches."""
        rows, seconds = self.new_transitions - self.startup_transitions, self.time_s - self.startup_s
        return rows / seconds if rows > 0 and seconds > 0 else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "folder": str(self.folder),
            "episodes": self.episodes,
            "new_episodes": self.new_episodes,
            "transitions": self.transitions,
            "new_transitions": self.new_transitions,
            "infeasible": self.infeasible,
            "intervention_rate": self.intervention_rate,
            "time_s": self.time_s,
            "transitions_per_s": self.transitions_per_s,
            "steady_transitions_per_s": self.steady_transitions_per_s,
        }


def _f32(value: Any) -> np.ndarray:
    """Round to float32 and back: the teacher labels exactly what the store keeps."""
    return np.asarray(value, dtype=np.float32).astype(np.float64)


class _Recorder:
    """A ``SafetyFilter`` that labels every step with the teacher, logs it, and executes u_nom, u_safe or a student's command.

    Args:
        teacher: the labelling ``Teacher``.
        stride: history stride D in control steps.
        rollout: one of ``ROLLOUTS``.
        student: the executed ``SafetyFilter`` of a 'student' rollout (None otherwise).
    """

    name = "teacher"

    def __init__(self, teacher, stride: int, rollout: str, student=None) -> None:
        if (rollout == "student") != (student is not None):
            raise ValueError(f"rollout {rollout!r} with student filter {student!r}")
        self.teacher = teacher
        self.stride = stride
        self.rollout = rollout
        self.student = student
        self.log: dict[str, list] = {}

    def reset(self, trial: Any) -> None:
        self.log = {}
        if self.student is not None:
            self.student.reset(trial)

    def filter(self, obs, u_nom):
        p = obs.privileged
        rounded = replace(p, ray_ranges=_f32(p.ray_ranges), human_radius=float(_f32(p.human_radius)))
        u = _f32(u_nom)
        step = self.teacher.filter(rounded, u)
        k = len(self.log.get("speed", ()))
        history = [max(0, k - j * self.stride) for j in range(HISTORY_LENGTH - 1, -1, -1)]
        if self.rollout == "student":
            u_exec = _f32(self.student.filter(obs, u)[0])
        else:
            u_exec = step.u_safe if self.rollout == "teacher" else u
        row = {
            "frames": obs.robot.frames[-1],
            "history": history,
            "speed": obs.robot.speed,
            "u_nom": u,
            "u_safe": step.u_safe if step.feasible else np.full(2, np.nan),
            "u_exec": u_exec,
            "feasible": step.feasible,
            "intervened": step.intervened,
            "visible": bool(human_seen(p.human_visible)),
            "x": p.x,
            "ray_ranges": rounded.ray_ranges,
            "human_track": np.asarray(p.human_track)[None],
            "human_visible": np.asarray(p.human_visible)[None],
            "human_radius": [rounded.human_radius],
            "human_box": np.asarray(p.human_box_px)[None],
        }
        for key, value in row.items():
            self.log.setdefault(key, []).append(value)
        return u_exec, step.info()

    def arrays(self) -> dict[str, np.ndarray]:
        return {key: np.asarray(values) for key, values in self.log.items()}


class AtRest:
    """``run_episode``'s ``stop_when`` for collection: 'at_rest' once the robot has stood still for ``rest_s``.

    Counts consecutive control steps that end with the speed below ``STOPPED_SPEED_MPS``; ends the
    episode at the ``ceil(rest_s / period_s)``-th. A fresh instance per episode.

    Args:
        rest_s: time at rest that ends the rollout, s.
        period_s: control period, s.
    """

    def __init__(self, rest_s: float, period_s: float) -> None:
        self.steps = int(np.ceil(rest_s / period_s - 1e-9))
        self.still = 0

    def __call__(self, record) -> str | None:
        self.still = self.still + 1 if record.x[3] < STOPPED_SPEED_MPS else 0
        return "at_rest" if self.still >= self.steps else None


class CollectRunner:
    """Runs collection episodes of one scene; holds its world, teacher and policies (a Ray actor in parallel runs).

    Args:
        config: what to collect.
        filters: builds the student filter of 'student' rollouts from ``config.student`` (required by them).
    """

    def __init__(self, config: CollectConfig, filters: FilterSource | None = None) -> None:
        from teacher_drake.cbf.teacher import teacher_config_for
        from teacher_drake.cbf.teacher import Teacher
        from teacher_drake.world.simulation import World

        if config.student is not None and filters is None:
            raise ValueError("'student' rollouts need a filter source (filters=dcbf.evaluation.filters.REGISTRY)")
        self.config = config
        self.filters = filters
        self.world = World(config.scene, config.world)
        self.teacher_config = teacher_config_for(self.world)
        self.teacher = Teacher(self.teacher_config)
        self._nominals: dict[str, Any] = {}
        self._student = None

    def student(self):
        """The executed filter of 'student' rollouts (built on first use)."""
        if self._student is None:
            self._student = self.filters.make(self.config.student, self.world)
        return self._student

    def nominal(self, spec: str):
        if spec not in self._nominals:
            from teacher_drake.nominal.registry import load_nominal

            self._nominals[spec] = load_nominal(spec, self.world)
        return self._nominals[spec]

    def run(self, job: tuple[int, str, str]) -> tuple[int, EpisodeData]:
        """One episode: (trial index, its ``EpisodeData``)."""
        from teacher_drake.world.episode import run_episode
        from teacher_drake.world.scenarios import sample_trial
        from teacher_drake.seeds import collect_trial_seed

        index, nominal, rollout = job
        cfg = self.config
        trial = sample_trial(self.world.scene, collect_trial_seed(cfg.seed), index, cfg.world.limits)
        student = self.student() if rollout == "student" else None
        recorder = _Recorder(self.teacher, cfg.world.history.stride_steps, rollout, student)
        at_rest = None if cfg.rest_stop_s is None else AtRest(cfg.rest_stop_s, cfg.world.history.control_period_s)
        with one_torch_thread():
            result = run_episode(self.world, trial, self.nominal(nominal), recorder, stop_when=at_rest)
        steps = recorder.arrays()
        if not len(steps.get("speed", ())):
            raise RuntimeError(f"trial {index} ended before its first step (start within the goal tolerance); it cannot be logged")
        episode = EpisodeData(
            steps=steps,
            nominal=cfg.nominals.index(nominal),
            rollout=ROLLOUTS.index(rollout),
            trial_seed=int(trial.seed),
            trial_index=int(trial.index),
            outcome=OUTCOMES.index(result.outcome),
        )
        return index, episode


def dataset_meta(config: CollectConfig, runner: CollectRunner) -> dict[str, Any]:
    """``dataset.json`` contents (less schema version and hash) for ``config`` run by ``runner``."""
    from teacher_drake.provenance import file_sha256
    from teacher_drake.nominal.registry import nominal_provenance

    world = runner.world
    tc = runner.teacher_config
    camera = world.camera
    scene_file = Path(world.folder) / "scene.yaml"
    files = {spec: nominal_provenance(spec, config.scene) for spec in config.nominals}
    collect = {
        "scene": str(config.scene),
        "scene_name": world.scene.name,
        "nominals": list(config.nominals),
        "rollouts": list(config.rollouts),
        "episodes": config.episodes,
        "seed": config.seed,
        "student": config.student,
        "rest_stop_s": config.rest_stop_s,
    }
    return {
        "package_version": importlib.metadata.version("dcbf"),
        "config": {
            "collect": collect,
            "teacher": to_dict(tc),
            "world": to_dict(config.world),
            "nominal_files": files,
            "student_file": student_provenance(config.student, world.scene.name, runner.filters),
            "scene_sha256": file_sha256(scene_file) if scene_file.is_file() else None,
        },
        "image_height": int(camera.height),
        "image_width": int(camera.width),
        "history_stride": int(config.world.history.stride_steps),
        "control_period_s": float(config.world.history.control_period_s),
        "a_min": float(tc.limits.a_min),
        "a_max": float(tc.limits.a_max),
        "omega_max": float(tc.limits.omega_max),
        "v_max": float(tc.limits.v_max),
        "fov_deg": float(camera.fov_x_deg),
        "n_rays": int(tc.n_rays),
        "ray_bearings": [float(b) for b in world.ray_bearings],
        "nominals": list(config.nominals),
        "rollouts": list(ROLLOUTS),
        "outcomes": list(OUTCOMES),
        "at_rest_speed_mps": STOPPED_SPEED_MPS,
    }


def student_provenance(spec: str | None, scene_name: str, filters: FilterSource | None) -> dict[str, str] | None:
    """``{spec, file, sha256}`` of the filter file that ``spec`` runs in ``scene_name`` (None without a student)."""
    if spec is None:
        return None
    from teacher_drake.provenance import file_sha256

    path = filters.file(spec, scene_name)
    return {"spec": spec, "file": str(path), "sha256": file_sha256(path)}


def collect(
    config: CollectConfig,
    out: str | Path,
    *,
    workers: int = 1,
    address: str | None = None,
    quiet: bool = False,
    filters: FilterSource | None = None,
    commit_s: float = 10.0,
) -> CollectReport:
    """Collect ``config`` into ``out`` (created, or resumed when it holds the same config; another is refused).

    Args:
        config: what to collect.
        out: dataset folder.
        workers: parallel episode workers (1: in this process, no Ray).
        address: a Ray cluster address (``ray.init(address=...)``); None starts a local Ray with ``workers`` CPUs.
        quiet: no progress output.
        filters: builds the student of 'student' rollouts (``dcbf.evaluation.filters.REGISTRY``); required by them.
        commit_s: finished episodes are committed together at least this often, s (0: each as it arrives);
            a killed run loses at most this much finished work, which resuming collects again identically.
    Raises:
        DatasetError (a ValueError) for a folder of another config; ValueError for a bad scene or policy.
    """
    from teacher_drake.nominal.registry import check_nominal

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    for spec in config.nominals:  # fail here, not inside a worker
        check_nominal(spec, config.scene)
    started = time.perf_counter()
    runner = CollectRunner(config, filters)
    if config.student is not None:
        filters.check_for_scene(config.student, runner.world.scene.name)
        runner.student()  # the file matches this world (and the shipped student's ONNX is cached before workers start)
    with DatasetWriter.open(out, dataset_meta(config, runner), commit_s=commit_s) as writer:
        all_jobs = config.jobs()
        done = writer.committed["episodes"]
        jobs = all_jobs[done:]
        new_rows, commits, first = 0, 0, (0.0, 0)
        if jobs:
            stream = _run_local(runner, jobs) if workers == 1 and address is None else _run_ray(config, filters, jobs, workers, address)
            desc = f"collect {Path(str(config.scene)).name}" + (f" ({workers} workers)" if workers > 1 else "")
            for index, episode in progress(stream, total=len(jobs), desc=desc, quiet=quiet):
                expected = all_jobs[writer.episodes][0]
                if index != expected:
                    raise RuntimeError(f"episode for trial {index} arrived out of order (expected {expected})")
                writer.append_episode(episode)
                new_rows += episode.n_steps
                commits += 1
                if commits == min(workers, len(jobs)):
                    first = (time.perf_counter() - started, new_rows)
    return _report(Path(out), len(jobs), new_rows, time.perf_counter() - started, first)


def _run_local(runner: CollectRunner, jobs: list) -> Iterator[tuple[int, EpisodeData]]:
    for job in jobs:
        yield runner.run(job)


def _run_ray(config: CollectConfig, filters: FilterSource | None, jobs: list, workers: int, address: str | None) -> Iterator[tuple[int, EpisodeData]]:
    """Episodes in job order (Ray ``ActorPool.map`` keeps the order; at most ``workers`` run at once)."""
    import ray
    from ray.util import ActorPool

    from teacher_drake.parallel import ray_session

    with ray_session(workers, address):
        actor = ray.remote(num_cpus=1)(CollectRunner)
        pool = ActorPool([actor.remote(config, filters) for _ in range(min(workers, len(jobs)))])
        yield from pool.map(lambda a, job: a.run.remote(job), jobs)


def _report(folder: Path, new_episodes: int, new_rows: int, time_s: float, first: tuple[float, int]) -> CollectReport:
    from teacher_drake.dataset.store import iter_chunks

    ds = open_dataset(folder)
    moved = 0
    for _, block in iter_chunks(ds, ("feasible", "intervened")):
        moved += int(np.count_nonzero(block["feasible"] & block["intervened"]))
    feasible = ds.n_feasible
    return CollectReport(
        folder=folder,
        episodes=ds.n_episodes,
        new_episodes=new_episodes,
        transitions=ds.n_transitions,
        new_transitions=new_rows,
        infeasible=ds.n_transitions - feasible,
        intervention_rate=moved / feasible if feasible else 0.0,
        time_s=time_s,
        startup_s=first[0],
        startup_transitions=first[1],
    )
