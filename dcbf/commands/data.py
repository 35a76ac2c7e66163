"""Inspect a dataset: counts and label statistics (info), or a contact sheet of samples (show).

  dcbf data info runs/data/lobby            # table; --json prints the JSON object
  dcbf data show runs/data/lobby --out sheet.png --samples 12

info's JSON: episodes, transitions, samples (after augmentation; equals feasible transitions
before it), feasible, infeasible, intervention_rate, visible_rate, at_rest_rate (share of steps with
the robot at rest; fractions), augmented, outcomes (at_rest: collection ended the rollout standing) and
per_source (one object per (nominal, rollout) with episodes, transitions, outcomes, at_rest_rate).
"""

from __future__ import annotations

import argparse
import json
import sys

HELP = "dataset statistics (info) or a contact sheet of sample histories with labels (show)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    info = sub.add_parser("info", help="counts and label statistics")
    info.add_argument("dir", help="dataset folder")
    info.add_argument("--json", action="store_true", help="print the statistics as one JSON object")
    show = sub.add_parser("show", help="contact sheet: history frames, labels and command arrows")
    show.add_argument("dir", help="dataset folder")
    show.add_argument("--out", required=True, help="PNG file to write")
    show.add_argument("--samples", type=int, default=12, help="rows on the sheet, half of them interventions where any (default 12)")
    show.add_argument("--seed", type=int, default=0, help="seed of the row choice (default 0)")


def run(args: argparse.Namespace) -> int:
    from teacher_drake.dataset.store import open_dataset

    try:
        ds = open_dataset(args.dir)
        if args.action == "info":
            from teacher_drake.dataset.info import dataset_info, info_table

            info = dataset_info(ds)
            print(json.dumps(info, indent=2) if args.json else info_table(info))
        else:
            from teacher_drake.dataset.sheet import contact_sheet

            if args.samples < 1:
                raise ValueError(f"--samples must be >= 1, got {args.samples}")
            print(f"wrote {contact_sheet(ds, args.out, n=args.samples, seed=args.seed)}")
    except ValueError as err:  # not a dataset, bad count: DatasetError is a ValueError
        print(f"dcbf data {args.action}: error: {err}", file=sys.stderr)
        return 2
    return 0
