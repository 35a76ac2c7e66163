"""Augment a collected dataset offline: more candidate commands per logged state, labelled by the teacher.

Per state K - 1 candidates (K counts the logged u_nom; default 8, the published 8 samples per
state): Gaussian around u_nom, uniform over the action box, and, where a CBF row cuts the box,
samples inside that row's half-plane within the box. Each is labelled with the teacher's batched
path (rows once per state, all candidates against them). No simulation. Rerunning with the same
settings does nothing more (or resumes a killed run); other settings replace the augmentation.

  dcbf augment runs/data/lobby --per-state 8 --seed 0
"""

from __future__ import annotations

import argparse
import json
import sys

HELP = "add teacher-labelled candidate commands to every state of a dataset (offline, idempotent)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", help="dataset folder (a `dcbf collect` output)")
    parser.add_argument("--per-state", type=int, default=8, help="samples per logged state, the logged command included (default 8)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the candidate draws (default 0)")
    parser.add_argument("--json", default=None, help="also write the report here as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def run(args: argparse.Namespace) -> int:
    from teacher_drake.dataset.augment import AugmentConfig, augment

    try:
        report = augment(args.dir, AugmentConfig(per_state=args.per_state, seed=args.seed), quiet=args.quiet)
    except ValueError as err:  # not a dataset, bad settings: DatasetError is a ValueError
        print(f"dcbf augment: error: {err}", file=sys.stderr)
        return 2
    r = report
    print(
        f"{r.folder}: {r.states} states, {r.samples} augmented samples ({r.new_samples} new, {r.feasible} feasible), "
        f"{r.time_s:.1f} s, {r.samples_per_s:.0f} samples/s"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(r.to_json(), f, indent=2)
    return 0
