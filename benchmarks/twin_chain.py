"""The real-to-sim chain on a digital twin: a phone-like video of an unseen room to the student evaluated in its twin.

Every stage is the documented ``dcbf`` command, run as a subprocess and printed before it runs,
so the commands below ARE the chain a user types (``python`` is the venv's interpreter):

  1. render   python -c 'from reconstruct.synthetic import family_case, render_case; render_case("OUT/video", *family_case(SEED), reuse=True)'
              (the stand-in for filming a room: OUT/video/room.mp4, and the true room's scene in OUT/video/room)
  2. reconstruct  dcbf reconstruct OUT/video/room.mp4 --out OUT/twin --aruco-size S --frames F --name twinSEED
  3. validate dcbf scene validate OUT/twin
  4. distill  dcbf distill OUT/twin --out OUT/distill --nominal expert,forward --episodes E --per-state K --epochs N --rounds R
               --round-episodes RE --round-epochs RN --validation-trials V --trials T --seed 0 --threads 1 --workers W
               (collect -> augment -> train -> R DAgger rounds validated on their own trials -> OUT/distill/filter.onnx ->
               none / teacher / student in the twin; its report is OUT/distill/report.md)
  5. truth    dcbf eval --scene OUT/video/room --nominal expert,forward --filter none,teacher,onnx:OUT/distill/filter.onnx --trials T
              --seed 0 --workers W: the true room, the student's "real world" (--no-truth skips it)

Baseline (same run, same trials): ``none`` (the nominal policy unfiltered) and ``teacher``
(the privileged DP-CBF filter, which knows the twin's geometry and the human exactly) beside
the student, which sees only the camera. In the true room the trials are drawn from the true
room's geometry, so they differ from the twin's; the teacher there knows the true geometry.
IL / RL nominal policies exist only for the built-in scenes: a twin gets ``expert`` and ``forward``.

Resumable: a stage whose recorded command (OUT/chain.json) matches and whose output exists is
skipped; ``dcbf distill`` resumes a partial run natively (stage, episode, epoch). A twin that the
reconstruction's quality gates refuse stops the chain with exit 2 and the gate's causes and
remedies (``--accept-low-quality`` goes on with it). Any other failing stage stops it with
exit 2, naming the stage and its log (OUT/logs/STAGE.log).

  python benchmarks/twin_chain.py                                  # room 228 (9 min before the DAgger round was added)
  python benchmarks/twin_chain.py --accept-low-quality --out runs/benchmarks/twin_chain_lq   # go on with a refused twin
  python benchmarks/twin_chain.py --episodes 1 --epochs 1 --rounds 1 --round-episodes 1 --round-epochs 1 --validation-trials 1 --trials 1 \
      --per-state 2 --workers 1 --no-truth   # the test tier's scale

Writes OUT/results.json (scale, stage commands and wall times, reconstruction quality, both
evaluations), OUT/results.md (the quality table, the eval's own markdown tables, stage times)
and prints the JSON and a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path, and benchmarks/reconstruct.py
# would shadow the ``reconstruct`` package: drop that entry.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

DEFAULT_ROOM_SEED = 228
"""A family room outside the family benchmark's seeds 0-7: 8.9 m x 5.6 m, loop walk, marker on a wall, 3 obstacles.
Most family rooms are too small for the trial sampler's human routes (crossing and overtaking need 6-12 m of clear
floor); in this one every behaviour shows up (of 20 trials in its twin: 9-10 head-on, 5 standing starts, 3-4 overtakings, 2 crossings)."""
NOMINALS = ("expert", "forward")
STUDENT = "student"
"""The name the student's ``onnx:PATH`` rows get in results.json."""


@dataclass(frozen=True)
class ChainScale:
    """How big the chain runs (the defaults without the DAgger round took 9 minutes on the 2 cores shared with other jobs)."""

    room_seed: int = DEFAULT_ROOM_SEED
    """reconstruct.synthetic.family_case seed of the room filmed."""
    frames: int = 48
    """Frames ``dcbf reconstruct`` keeps from the video."""
    episodes: int = 20
    """Collection episodes per (nominal, rollout type): 4 sources, so 4x this many."""
    per_state: int = 8
    """Augmented samples per state, the logged command included."""
    epochs: int = 6
    """Round-0 student training epochs."""
    rounds: int = 1
    """DAgger rounds of ``dcbf distill``."""
    round_episodes: int = 10
    """Student-rollout episodes per nominal per round."""
    round_epochs: int = 3
    """Fine-tuning epochs per round."""
    validation_trials: int = 10
    """Validation trials per nominal (the rounds' choice; never evaluation trials)."""
    trials: int = 20
    """Evaluation trials per (nominal, filter), identical for every filter."""
    workers: int = 2
    """Ray workers of collection and evaluation (1: in process)."""
    threads: int = 1
    """Torch threads of training (1 is fastest on a shared machine)."""
    seed: int = 0
    """Collection, augmentation, training and evaluation seed (collection trials are 1e6 + seed: never evaluation trials)."""
    truth: bool = True
    """Also evaluate in the true room's scene."""
    accept_low_quality: bool = False
    """Go on with a twin that fails the reconstruction's quality gates."""


@dataclass(frozen=True)
class Stage:
    """One documented command: its name, argv as printed (``dcbf ...`` / ``python ...``) and the file that marks it done."""

    name: str
    argv: tuple[str, ...]
    done: Path


class StageFailed(RuntimeError):
    """A stage exited non-zero; the message names it, the cause (the stage's own error) and a remedy."""


def marker_size_m(room_seed: int) -> float:
    """The family room's marker side, m (0 when it has none: the scale then comes from the camera height)."""
    from reconstruct.synthetic import family_case

    room, _ = family_case(room_seed)
    return 0.0 if room.marker == "none" else room.marker_size_m


def stages(scale: ChainScale, out: Path) -> list[Stage]:
    """The chain's commands for ``scale`` writing under ``out``, in order."""
    video, twin, distill, onnx = out / "video", out / "twin", out / "distill", out / "distill" / "filter.onnx"
    render = f"from reconstruct.synthetic import family_case, render_case; render_case({json.dumps(str(video))}, *family_case({scale.room_seed}), reuse=True)"
    reconstruct = ["dcbf", "reconstruct", str(video / "room.mp4"), "--out", str(twin), "--frames", str(scale.frames), "--name", f"twin{scale.room_seed}"]
    marker = marker_size_m(scale.room_seed)
    if marker > 0:
        reconstruct += ["--aruco-size", f"{marker:.4f}"]
    if scale.accept_low_quality:
        reconstruct.append("--accept-low-quality")
    nominals, filters = ",".join(NOMINALS), f"none,teacher,onnx:{onnx}"
    workers = ["--workers", str(scale.workers)]

    def evaluation(scene: Path, name: str) -> Stage:
        argv = ("dcbf", "eval", "--scene", str(scene), "--nominal", nominals, "--filter", filters, "--trials", str(scale.trials),
                "--seed", str(scale.seed), *workers, "--json", str(out / f"{name}.json"))
        return Stage(name, argv, out / f"{name}.json")

    chain = [
        Stage("render", ("python", "-c", render), video / "room.mp4"),
        Stage("reconstruct", tuple(reconstruct), twin / "reconstruction_report.json"),
        Stage("validate", ("dcbf", "scene", "validate", str(twin)), out / "logs" / "validate.log"),
        Stage("distill", ("dcbf", "distill", str(twin), "--out", str(distill), "--nominal", nominals, "--episodes", str(scale.episodes),
                          "--per-state", str(scale.per_state), "--epochs", str(scale.epochs), "--rounds", str(scale.rounds),
                          "--round-episodes", str(scale.round_episodes), "--round-epochs", str(scale.round_epochs),
                          "--validation-trials", str(scale.validation_trials), "--trials", str(scale.trials), "--seed", str(scale.seed),
                          "--threads", str(scale.threads), *workers), distill / "report.json"),
    ]
    if scale.truth:
        chain.append(evaluation(video / "room", "eval_truth"))
    return chain


def _executable(argv: tuple[str, ...]) -> list[str]:
    """``argv`` with ``python`` / ``dcbf`` replaced by this interpreter and the ``dcbf`` beside it."""
    if argv[0] == "python":
        return [sys.executable, *argv[1:]]
    dcbf = Path(sys.executable).parent / "dcbf"
    return [str(dcbf), *argv[1:]] if dcbf.is_file() else [sys.executable, "-m", "dcbf.cli", *argv[1:]]


def run_stage(stage: Stage, out: Path, record: dict) -> dict:
    """Run ``stage`` unless ``record`` (chain.json) says the same command finished and its output exists.

    Returns the stage's record: command (as printed), wall_s, skipped. Raises StageFailed on a non-zero exit.
    """
    argv = stage.argv
    command = shlex.join(argv)
    before = record.get(stage.name, {})
    if before.get("command") == command and stage.done.exists():
        print(f"[{stage.name}] done, skipping: {command}", flush=True)
        return {**before, "skipped": True}
    print(f"[{stage.name}] $ {shlex.join(argv)}", flush=True)
    log = out / "logs" / f"{stage.name}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with log.open("w") as f:
        proc = subprocess.run(_executable(argv), stdout=subprocess.PIPE, stderr=f, text=True)
        f.write(proc.stdout)
    wall = time.perf_counter() - start
    (out / "logs" / f"{stage.name}.stdout").write_text(proc.stdout)
    if proc.returncode != 0:
        raise StageFailed(_failure(stage, proc.returncode, log))
    return {"command": command, "wall_s": round(wall, 1), "skipped": False}


def _failure(stage: Stage, code: int, log: Path) -> str:
    """The message of a failed stage: the stage's own error lines, and what to do."""
    lines = [ln for ln in log.read_text().splitlines() if ln.strip() and not ln.startswith(("W20", "I20", "E20"))]  # glog lines of pycolmap
    first_error = next((k for k, ln in enumerate(lines) if " ERROR " in ln or "error:" in ln), max(len(lines) - 12, 0))
    tail = "\n".join(lines[first_error:][:30])
    if stage.name == "reconstruct" and "quality check" in tail:
        return (f"the twin was refused: dcbf reconstruct's quality gates failed (exit {code}):\n{tail}\n"
                "Film the room again as the remedies say (here: another --room-seed or more --frames), "
                "or go on with this twin with --accept-low-quality (its report's quality section says what failed).")
    if "no start, goal and clear human route" in tail:
        return (f"stage {stage.name} failed (exit {code}): the twin has no room for the trials' human routes:\n{tail}\n"
                "The trial sampler needs several metres of clear floor on both sides of the robot's route (most family rooms "
                "under about 8 m x 5 m have none): film a larger room, or pick another --room-seed.")
    return f"stage {stage.name} failed (exit {code}); its log is {log}:\n{tail}"


def reconstruction_quality(out: Path, room_seed: int) -> dict:
    """The twin's quality: registered fraction, scale source, gates, and against the true room camera and footprint accuracy.

    Footprint IoU per true obstacle (after the similarity that maps the reconstructed cameras onto the true ones);
    ``found`` counts the true obstacles with IoU >= 0.5.
    """
    from reconstruct.evaluate import compare
    from reconstruct.synthetic import family_case, walk_poses
    from teacher_drake.world.scene import load_scene
    from teacher_drake.world.scene_geometry import footprint_polygon

    report = json.loads((out / "twin" / "reconstruction_report.json").read_text())
    room, walk = family_case(room_seed)
    true_scene, _ = load_scene(out / "video" / "room")
    names = {ob.name for ob in room.objects}
    truth = {ob.name: footprint_polygon(ob) for ob in true_scene.obstacles if ob.name in names}
    acc = compare(report, walk_poses(walk, room), truth)
    ious = {k: round(v, 3) for k, v in acc["obstacle_iou"].items()}
    return {
        "room": {"seed": room_seed, "size_m": [round(2 * room.half_x, 2), round(2 * room.half_y, 2)], "walk": walk.pattern, "marker": room.marker,
                 "frames_rendered": walk.num_frames, "obstacles": len(room.objects)},
        "frames_kept": report["frames"]["kept"],
        "frames_registered": report["frames"]["registered"],
        "registered_fraction": round(report["frames"]["registered"] / report["frames"]["kept"], 3),
        "scale_source": report["scale"]["source"],
        "scale_rel_uncertainty": round(report["scale"]["rel_uncertainty"], 4),
        "scale_error": round(acc["scale_error"], 4),
        "center_error_median_m": round(acc["center_error_median_m"], 4),
        "up_error_deg": round(acc["floor_normal_error_deg"], 2),
        "gates_passed": report["quality"]["passed"],
        "failed_checks": [c["name"] for c in report["quality"]["checks"] if not c["passed"]],
        "twin_objects": sum(ob["kind"] == "object" for ob in report["obstacles"]),
        "twin_walls": len(report["walls"]),
        "free_area_m2": round(report["free_area_m2"], 1),
        "footprint_iou": ious,
        "found": sum(v >= 0.5 for v in ious.values()),
        "reconstruct_s": {k: round(v, 1) for k, v in report["timings_s"].items()},
    }


def eval_rows(rows: list[dict], onnx: Path) -> list[dict]:
    """Eval JSON rows, one per (nominal, filter), per-trial records dropped, the student's filter named ``student``."""
    return [{k: v for k, v in r.items() if k not in ("per_trial", "nominal_file")} | {"filter": STUDENT if r["filter"] == f"onnx:{onnx}" else r["filter"]} for r in rows]


def _table_of(stdout_file: Path) -> str:
    """The markdown table ``dcbf eval`` printed."""
    return "\n".join(ln for ln in stdout_file.read_text().splitlines() if ln.startswith("|"))


def markdown(summary: dict, out: Path) -> str:
    """results.md: reconstruction quality, the eval tables as ``dcbf eval`` printed them, stage commands and wall times."""
    q = summary["reconstruction"]
    room = q["room"]
    ious = ", ".join(f"{k} {v:.2f}" for k, v in q["footprint_iou"].items())
    lines = [
        f"# Real-to-sim chain on twin {room['seed']}",
        "",
        f"Room {room['seed']} of the family: {room['size_m'][0]} m x {room['size_m'][1]} m, {room['obstacles']} obstacles, {room['walk']} walk, marker {room['marker']}, "
        f"{room['frames_rendered']} frames rendered.",
        "",
        "| registered | scale (source, +-, error vs truth) | camera error (median) | up error | gates | twin obstacles / walls | true obstacles found (IoU >= 0.5) | footprint IoU per true obstacle |",
        "|---|---|---|---|---|---|---|---|",
        f"| {q['frames_registered']}/{q['frames_kept']} ({100 * q['registered_fraction']:.0f} %) | {q['scale_source']}, +-{100 * q['scale_rel_uncertainty']:.1f} %, "
        f"{100 * q['scale_error']:.1f} % | {100 * q['center_error_median_m']:.1f} cm | {q['up_error_deg']:.2f} deg | "
        f"{'passed' if q['gates_passed'] else 'failed: ' + ', '.join(q['failed_checks'])} | {q['twin_objects']} / {q['twin_walls']} | "
        f"{q['found']}/{room['obstacles']} | {ious} |",
        "",
        f"## In the twin (`dcbf distill`'s evaluation, student = onnx:{out / 'distill' / 'filter.onnx'}; its report: {out / 'distill' / 'report.md'})",
        "",
        (out / "distill" / "evaluate" / "results.md").read_text().strip(),
        "",
        "DAgger rounds on the twin's validation trials: "
        + ("; ".join(f"round {r['round']} SR {100 * r['SR']:.0f} % CFR {100 * r['CFR']:.0f} % ({'kept' if r['kept'] else 'dropped'})" for r in summary["rounds"]) or "none"),
    ]
    if "eval_truth" in summary:
        lines += ["", "## In the true room (the student's 'real world'; trials drawn from the true geometry)", "", _table_of(out / "logs" / "eval_truth.stdout")]
    lines += ["", "## Stages", "", "| stage | wall (s) | command |", "|---|---:|---|"]
    for name, s in summary["stages"].items():
        lines.append(f"| {name} | {s['wall_s']:.0f}{' (earlier run)' if s['skipped'] else ''} | `{s['command']}` |")
    return "\n".join(lines) + "\n"


def run_chain(scale: ChainScale, out: Path) -> dict:
    """Run (or resume) the chain into ``out``; returns the summary written to results.json. Raises StageFailed."""
    out.mkdir(parents=True, exist_ok=True)
    chain_file = out / "chain.json"
    record = json.loads(chain_file.read_text()) if chain_file.is_file() else {}
    start = time.perf_counter()
    done: dict[str, dict] = {}
    rerun = False  # once a stage runs, every later one does: its input may have changed
    for stage in stages(scale, out):
        done[stage.name] = run_stage(stage, out, {} if rerun else record)
        rerun = rerun or not done[stage.name]["skipped"]
        record[stage.name] = done[stage.name]
        chain_file.write_text(json.dumps(record, indent=1))
    onnx = out / "distill" / "filter.onnx"
    distilled = json.loads((out / "distill" / "report.json").read_text())
    summary = {
        "scale": asdict(scale),
        "out": str(out),
        "wall_s": round(time.perf_counter() - start, 1),
        "chain_s": round(sum(s["wall_s"] for s in done.values()), 1),
        "stages": done,
        "reconstruction": reconstruction_quality(out, scale.room_seed),
        "collect": distilled["data"]["collect"],
        "distill_stages_s": distilled["stages"],
        "rounds": distilled["rounds"],
        "held_out": distilled["held_out"],
        "eval_twin": eval_rows(distilled["evaluation"], onnx),
    }
    if scale.truth:
        summary["eval_truth"] = eval_rows(json.loads((out / "eval_truth.json").read_text()), onnx)
    (out / "results.json").write_text(json.dumps(summary, indent=1))
    (out / "results.md").write_text(markdown(summary, out))
    return summary


def one_line(summary: dict) -> str:
    """The one-line summary: twin quality, SR / CFR of none / teacher / student per nominal in the twin (and the true room), times."""
    q = summary["reconstruction"]

    def cells(rows: list[dict]) -> str:
        by = {(r["nominal"], r["filter"]): r for r in rows}

        def rates(n: str, key: str) -> str:
            return "/".join(f"{100 * by[(n, f)][key]:.0f}" for f in ("none", "teacher", STUDENT))

        return "; ".join(f"{n} SR {rates(n, 'SR')} CFR {rates(n, 'CFR')}" for n in NOMINALS)

    line = (f"twin chain, room {q['room']['seed']}: {q['frames_registered']}/{q['frames_kept']} registered, scale from {q['scale_source']}, "
            f"{q['found']}/{q['room']['obstacles']} obstacles found | twin (none/teacher/student): {cells(summary['eval_twin'])}")
    if "eval_truth" in summary:
        line += f" | true room: {cells(summary['eval_truth'])}"
    return line + f" | chain {summary['chain_s']:.0f} s"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    d = ChainScale()
    parser.add_argument("--room-seed", type=int, default=d.room_seed, help=f"family room filmed (default {d.room_seed})")
    parser.add_argument("--frames", type=int, default=d.frames, help=f"frames dcbf reconstruct keeps (default {d.frames})")
    parser.add_argument("--episodes", type=int, default=d.episodes, help=f"collection episodes per (nominal, rollout) (default {d.episodes})")
    parser.add_argument("--per-state", type=int, default=d.per_state, help=f"augmented samples per state (default {d.per_state})")
    parser.add_argument("--epochs", type=int, default=d.epochs, help=f"round-0 training epochs (default {d.epochs})")
    parser.add_argument("--rounds", type=int, default=d.rounds, help=f"DAgger rounds (default {d.rounds})")
    parser.add_argument("--round-episodes", type=int, default=d.round_episodes, help=f"student-rollout episodes per nominal per round (default {d.round_episodes})")
    parser.add_argument("--round-epochs", type=int, default=d.round_epochs, help=f"fine-tuning epochs per round (default {d.round_epochs})")
    parser.add_argument("--validation-trials", type=int, default=d.validation_trials, help=f"validation trials per nominal (default {d.validation_trials})")
    parser.add_argument("--trials", type=int, default=d.trials, help=f"evaluation trials per (nominal, filter) (default {d.trials})")
    parser.add_argument("--workers", type=int, default=d.workers, help=f"collection and evaluation workers (default {d.workers})")
    parser.add_argument("--threads", type=int, default=d.threads, help=f"training threads (default {d.threads})")
    parser.add_argument("--seed", type=int, default=d.seed, help="collection / augmentation / training / evaluation seed (default 0)")
    parser.add_argument("--no-truth", action="store_true", help="skip the evaluation in the true room")
    parser.add_argument("--accept-low-quality", action="store_true", help="go on with a twin the quality gates refuse")
    parser.add_argument("--out", type=Path, default=Path("runs/benchmarks/twin_chain"), help="output folder (a rerun resumes it)")
    args = parser.parse_args(argv)
    scale = ChainScale(room_seed=args.room_seed, frames=args.frames, episodes=args.episodes, per_state=args.per_state, epochs=args.epochs, rounds=args.rounds,
                       round_episodes=args.round_episodes, round_epochs=args.round_epochs, validation_trials=args.validation_trials, trials=args.trials,
                       workers=args.workers, threads=args.threads, seed=args.seed, truth=not args.no_truth, accept_low_quality=args.accept_low_quality)
    try:
        summary = run_chain(scale, args.out)
    except StageFailed as err:
        print(f"twin_chain: error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=1))
    print(f"wrote {args.out / 'results.md'} and {args.out / 'results.json'}")
    print(one_line(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
