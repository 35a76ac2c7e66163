"""Inspect a trained student: `dcbf student report CKPT DATASET` scores it against its teacher on held-out episodes.

The held-out episodes are the ones the checkpoint's training held out when DATASET is the
dataset it was trained on (same split seed and fraction); for any other dataset every
episode is held out. The table puts the student beside the pass-through filter (no
filtering) and the teacher relabelling the same states (the reference: ~0 error when the
dataset's recorded teacher config is the one that labelled it).

  dcbf student report student:lobby runs/data/lobby
  dcbf student report runs/student/lobby/student.pt runs/data/lobby --json
  dcbf student ship runs/student/lobby lobby runs/data/lobby      # -> student_edge/pretrained/lobby.{pt,json}
"""

from __future__ import annotations

import argparse
import sys

HELP = "held-out metrics of a trained student (intervention P/R, action error, boundary IoU); ship it as student:SCENE"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    report = sub.add_parser("report", help="held-out metrics of CKPT on DATASET beside pass-through and the teacher")
    report.add_argument("checkpoint", metavar="CKPT", help="student checkpoint file or student:SCENE (shipped)")
    report.add_argument("dataset", metavar="DATASET", help="dataset folder")
    report.add_argument("--json", action="store_true", help="print JSON only")
    report.add_argument("--boundary-states", type=int, default=128, help="held-out states scored on the (a, omega) grid (default 128)")
    report.add_argument("--grid", type=int, default=21, help="grid points per action axis (default 21)")
    report.add_argument("--filters", default="student,passthrough,teacher", help="rows of the table (default student,passthrough,teacher)")
    ship = sub.add_parser("ship", help="copy RUN/student.pt to student_edge/pretrained/SCENE.pt and write SCENE.json (report + held-out table)")
    ship.add_argument("run", metavar="RUN", help="a `dcbf train --out` folder")
    ship.add_argument("scene", metavar="SCENE", help="name of the shipped student (student:SCENE)")
    ship.add_argument("dataset", metavar="DATASET", help="the dataset it was trained on (for the held-out table)")


def run(args: argparse.Namespace) -> int:
    import json

    from student_edge.report import held_out_report, markdown, ship

    if args.action == "ship":
        try:
            pt, js = ship(args.run, args.scene, args.dataset)
        except ValueError as err:
            print(f"dcbf student: error: {err}", file=sys.stderr)
            return 2
        print(f"wrote {pt} and {js}")
        return 0
    try:
        rows = held_out_report(args.checkpoint, args.dataset, filters=[f.strip() for f in args.filters.split(",") if f.strip()], boundary_states=args.boundary_states, grid=args.grid)
    except ValueError as err:
        print(f"dcbf student: error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(rows, indent=2) if args.json else markdown(rows))
    return 0
