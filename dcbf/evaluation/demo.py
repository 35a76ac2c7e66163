"""``dcbf demo``: the product on one built-in scene, end to end.

``run_demo`` (about a minute on 2 cores): one nominal policy on seeded trials with no filter,
the privileged teacher and the RGB student (the one shipped for the scene, exported to the
single ONNX file a robot would run and evaluated through the robot runtime), then, for one
trial where the student intervened, the boundary figure at its strongest intervention and a
video of that trial (camera view with u_nom and u_safe drawn, beside the top-down map).

``run_full_demo``: the whole distillation chain at small scale, ``dcbf distill`` (collect -> augment ->
train -> a DAgger round -> export -> evaluate) into one folder.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dcbf.evaluation.closed_loop import EvalResult, evaluate, markdown_table, pick_intervention_trial, write_json
from dcbf.evaluation.distill import DistillConfig


@dataclass(frozen=True)
class DemoReport:
    """What a demo wrote."""

    folder: Path
    """Where everything was written."""
    table: str
    """The markdown table (also in ``folder/results.md``)."""
    results: list[EvalResult]
    filter_file: Path
    """The student's ONNX file (``folder/filter.onnx``)."""
    video_trial: int | None
    """Index of the filmed trial; None when the student never intervened."""
    video_interventions: int
    """Steps of that trial in which the student moved the command by more than the metrics' eps (``intervention_steps``)."""
    videos: list[Path]
    boundary: Path | None
    """The boundary figure at the filmed trial's strongest intervention (None without one)."""


def intervention_steps(episode) -> int:
    """Steps in which the filter moved the command by more than ``student_edge.metrics.EPS`` (||u_safe - u_nom||), the
    distillation metrics' threshold; the episode's own flags count any change above float32 rounding, i.e. every step."""
    from student_edge.metrics import moved

    return int(moved(episode.u_safe, episode.u_nom).sum())


def _student_result(result: EvalResult) -> EvalResult:
    return replace(result, filter="student")


def run_demo(
    scene: str = "outside",
    *,
    nominal: str = "expert",
    student: str | None = None,
    trials: int = 10,
    seed: int = 0,
    out: str | Path | None = None,
    num_workers: int | None = None,
    quiet: bool = False,
) -> DemoReport:
    """None / teacher / student for ``nominal`` on ``trials`` seeded trials of ``scene``.

    Args:
        scene: built-in scene name (or a scene folder with ``student`` given).
        nominal: the nominal policy spec (``nominal.registry``).
        student: student checkpoint spec (default ``student:<scene>``, the shipped one).
        trials, seed: the evaluation trials (identical for the three filters).
        out: output folder (default ``runs/demo/<scene>-seed<seed>``).
    Writes ``results.json``, ``results.md``, ``filter.onnx``, ``boundary.png`` and
    ``trial_<i>_student.mp4`` into ``out``.
    """
    from export.writer import export_student
    from student_edge.overlay import draw_commands
    from teacher_drake.limits import RobotLimits
    from teacher_drake.world.scene import load_scene
    from teacher_drake.world.video import write_episode_video

    load_scene(scene)  # a bad scene fails before anything is exported or written
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    spec = student or f"student:{Path(scene).name}"
    folder = Path(out) if out is not None else Path("runs") / "demo" / f"{Path(scene).name}-seed{seed}"
    filter_file = folder / "filter.onnx"
    folder.mkdir(parents=True, exist_ok=True)
    try:
        export_student(spec, filter_file)
        results = evaluate(scene, [nominal], ["none", "teacher", f"onnx:{filter_file}"], trials=trials, seed=seed, num_workers=num_workers, quiet=quiet)
    except Exception:
        if not any(p != filter_file for p in folder.iterdir()):
            filter_file.unlink(missing_ok=True)
            folder.rmdir()
        raise
    results = [*results[:2], _student_result(results[2])]
    table = markdown_table(results)
    write_json(results, folder / "results.json")
    (folder / "results.md").write_text(table + "\n")
    unfiltered, _, student_run = results
    index = pick_intervention_trial(unfiltered, student_run)
    videos: list[Path] = []
    boundary = None
    interventions = 0
    if index is not None:
        position = [t["index"] for t in student_run.per_trial].index(index)
        interventions = intervention_steps(student_run.episodes[position])
        episode, step = _replay_strongest_intervention(scene, nominal, filter_file, student_run.episodes[position].trial)
        scene_data, scene_folder = load_scene(scene)
        path = folder / f"trial_{index}_student.mp4"
        box = RobotLimits()

        def overlay(view, k, e=episode):
            return draw_commands(view, e.u_nom[k], e.u_safe[k], box.a_min, box.a_max, box.omega_max)

        videos.append(write_episode_video(replace(episode, filter="student"), scene_data, scene_folder, path, overlay=overlay))
        boundary = _boundary_png(spec, scene, episode, step, folder / "boundary.png")
    return DemoReport(folder, table, results, filter_file, index, interventions, videos, boundary)


def _replay_strongest_intervention(scene: str, nominal: str, filter_file: Path, trial):
    """Rerun ``trial`` with the student recording every step; returns (episode, step of the largest |u_safe - u_nom|)."""
    from dcbf.evaluation.filters import make_filter
    from teacher_drake.world.episode import run_episode
    from teacher_drake.nominal.registry import load_nominal
    from teacher_drake.world.simulation import World, WorldConfig

    world = World(scene, WorldConfig())
    episode = run_episode(world, trial, load_nominal(nominal, world), make_filter(f"onnx:{filter_file}", world), record=True)
    change = np.abs(episode.u_safe - episode.u_nom).max(axis=1)
    change[0] = -np.inf if len(change) > 1 else change[0]  # step 0 filtered the reset observation, which is not recorded
    return episode, int(np.argmax(change))


def _boundary_png(spec: str, scene: str, episode, step: int, out: Path) -> Path:
    """The boundary figure at the observation the student filtered in ``step`` of ``episode``."""
    from student_edge.checkpoint import load_student
    from student_edge.plots import boundary_figure_at
    from teacher_drake.cbf.teacher import teacher_config_for
    from teacher_drake.cbf.teacher import Teacher
    from teacher_drake.world.simulation import World, WorldConfig

    net, _ = load_student(spec)
    teacher = Teacher(teacher_config_for(World(scene, WorldConfig())))
    obs = episode.records[max(step - 1, 0)].observation
    title = f"{episode.policy} + student, trial {episode.trial.index}, t = {0.1 * step:.1f} s"
    return boundary_figure_at(net, teacher, obs, episode.u_nom[step], out, title=title)


# ------------------------------------------------------------------------------------------ the full chain


FULL = DistillConfig(scene="lobby", nominals=("expert", "forward"), episodes=12, per_state=8, epochs=4, rounds=1, round_episodes=4, round_epochs=2,
                     validation_trials=5, trials=10, time_limit_s=50.0)
"""The full demo's scale (``dcbf distill`` with one DAgger round; estimated at about 20 minutes on 2 cores with 2 workers)."""
TINY = replace(FULL, nominals=("forward",), episodes=1, per_state=2, epochs=1, round_episodes=2, round_epochs=1, validation_trials=1, trials=1, time_limit_s=6.0)
"""The scale the test tier runs the chain at."""


def run_full_demo(scene: str = "lobby", *, out: str | Path | None = None, config: DistillConfig = FULL, seed: int = 0, workers: int = 2, quiet: bool = False) -> DemoReport:
    """The whole chain, ``dcbf distill`` of ``scene`` at ``config``'s scale (its scene and seed replaced); returns what it wrote.

    Writes the distill run folder (``collect/``, ``train/``, ``round1/``, ..., ``filter.onnx``, ``report.md``,
    ``report.json``, ``boundary.png``) into ``out`` (default ``runs/demo/<scene>-full``); a rerun resumes it.
    """
    from dcbf.evaluation.closed_loop import from_json
    from dcbf.evaluation.distill import main

    folder = Path(out) if out is not None else Path("runs") / "demo" / f"{Path(scene).name}-full"
    report = json.loads(main(replace(config, scene=scene, seed=seed), folder, workers=workers, quiet=quiet).read_text())
    results = [from_json(r) for r in report["evaluation"]]
    boundary = folder / report["boundary"] if report["boundary"] else None
    return DemoReport(folder, markdown_table(results), results, folder / report["filter"]["path"], None, 0, [], boundary)
