"""The end-to-end demo on one built-in scene: no filter, the privileged teacher and the RGB student.

Runs one nominal policy (default: the expert, a shortest path on the static map that ignores
the human) on seeded trials three times, unfiltered, through the privileged teacher and
through the student shipped for the scene (exported to one ONNX file and run through the
robot runtime, exactly as on a robot), prints the table and writes into the output folder:

  results.json               one object per (nominal, filter) pair (as `dcbf eval --json`)
  results.md                 the table
  filter.onnx                the student's deployable filter file
  boundary.png               teacher's admissible set vs the student's boundary at its strongest intervention
  trial_<i>_student.mp4      a trial where the student intervenes: camera view with u_nom / u_safe, top-down map

About a minute on two cores at the defaults.

  --full   the whole chain at small scale instead: `dcbf distill` (collect -> augment -> train ->
           one DAgger round -> export -> evaluate; about 20 minutes on two cores, estimated) into <out>;
           a rerun resumes it
"""

from __future__ import annotations

import argparse
import sys

HELP = "none / teacher / student on a built-in scene: table, filter.onnx, boundary figure, video (--full: the whole chain)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", default="outside", help="built-in scene name (default outside)")
    parser.add_argument("--nominal", default="expert", help="nominal policy (default expert)")
    parser.add_argument("--student", default=None, help="student checkpoint (default student:<scene>, the shipped one)")
    parser.add_argument("--trials", type=int, default=10, help="trials per filter (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="trial seed (default 0)")
    parser.add_argument("--workers", type=int, default=None, help="parallel episode workers (default: all cores)")
    parser.add_argument("--out", default=None, help="output folder (default runs/demo/<scene>-seed<seed>, or <scene>-full)")
    parser.add_argument("--full", action="store_true", help="run dcbf distill (collect -> augment -> train -> a DAgger round -> export -> eval) at small scale (~20 min)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def run(args: argparse.Namespace) -> int:
    from dcbf.evaluation import demo

    try:
        if args.full:
            print("dcbf demo --full: dcbf distill (collect -> augment -> train -> a DAgger round -> export -> eval) at small scale; about 20 minutes on 2 cores", flush=True)
            report = demo.run_full_demo(args.scene, out=args.out, seed=args.seed, workers=args.workers or 2, quiet=args.quiet)
        else:
            report = demo.run_demo(
                args.scene, nominal=args.nominal, student=args.student, trials=args.trials, seed=args.seed, out=args.out, num_workers=args.workers, quiet=args.quiet
            )
    except ValueError as err:
        print(f"dcbf demo: error: {err}", file=sys.stderr)
        return 2
    print(report.table)
    if report.videos:
        print(f"trial {report.video_trial}: the student intervened in {report.video_interventions} steps; video: {report.videos[0].name}; boundary figure: {report.boundary.name}")
    elif not args.full:
        print("the student intervened in no trial: no video or boundary figure written")
    print(f"filter file: {report.filter_file.resolve()}")
    print(f"output folder: {report.folder.resolve()}")
    return 0
