"""The end-to-end demo: the privileged expert with and without the teacher on one built-in scene.

Runs the expert nominal policy (a shortest path on the static map that ignores the
human) on seeded trials twice, unfiltered and through the privileged teacher filter,
prints the evaluation table, and writes into the output folder:

  results.json          one object per (nominal, filter) pair (as `dcbf eval --json`)
  results.md            the table
  trial_<i>_none.mp4    one trial where the teacher intervenes, without the filter
  trial_<i>_teacher.mp4 the same trial with the teacher (camera view beside a top-down map)

About two minutes on two cores at the defaults.
"""

from __future__ import annotations

import argparse
import sys

HELP = "expert with and without the teacher on a built-in scene: table + video"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", default="outside", help="built-in scene name or scene folder (default outside)")
    parser.add_argument("--trials", type=int, default=20, help="trials per filter (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="trial seed (default 0)")
    parser.add_argument("--workers", type=int, default=None, help="parallel episode workers (default: all cores)")
    parser.add_argument("--out", default=None, help="output folder (default runs/demo/<scene>-seed<seed>)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def run(args: argparse.Namespace) -> int:
    from teacher_drake.evaluation import run_demo

    try:
        report = run_demo(args.scene, trials=args.trials, seed=args.seed, out=args.out, num_workers=args.workers, quiet=args.quiet)
    except ValueError as err:
        print(f"dcbf demo: error: {err}", file=sys.stderr)
        return 2
    print(report.table)
    if report.videos:
        print(f"trial {report.video_trial}: the teacher intervened in {report.video_interventions} steps; videos: {', '.join(p.name for p in report.videos)}")
    else:
        print("the teacher intervened in no trial: no video written")
    print(f"output folder: {report.folder.resolve()}")
    return 0
