"""Closed-loop evaluation of nominal policies with and without a safety filter on identical seeded trials.

Every (nominal, filter) pair runs the same trials, sampled from (scene, seed); episodes
run in parallel through Ray (one worker per core by default). Prints a markdown table:
SR (reached within 1 m without collision within 50 s), CFR (no collision), m (mean
minimum distance to any obstacle, failed trials as 0, m), T (mean time to goal, failed
trials at 50 s), and the failure shares S (static), D (human), TO (timeout). --validation draws
the validation trials of the seed (``teacher_drake.seeds``: never a reported trial) to choose between
filters on.

  dcbf eval --scene lobby --nominal expert,forward --filter none,teacher --trials 20 --seed 0 --json out.json
  dcbf eval --scene lobby --nominal il --filter student,onnx:new.onnx --trials 40 --validation   # choose between two
"""

from __future__ import annotations

import argparse
import sys

from dcbf.commands import comma_names

HELP = "evaluate nominal policies with/without a safety filter on seeded trials"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", required=True, help="built-in scene name or scene folder/file")
    parser.add_argument("--nominal", type=comma_names, required=True, help="nominal policies, comma-separated: expert, forward, random, il, rl, a policy file, vint:MODEL")
    parser.add_argument("--filter", type=comma_names, default=["none"], help="safety filters, comma-separated: none, teacher, teacher-nomargin, student (the one shipped for the scene), onnx:PATH (an exported filter file), safer-splat, nerf-cbf (default none)")
    parser.add_argument("--trials", type=int, default=20, help="trials per (nominal, filter) pair (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="trial seed (default 0)")
    parser.add_argument("--validation", action="store_true",
                        help="draw the validation trials of --seed instead of the evaluation trials: choose the filter that ships on these, report on the others")
    parser.add_argument("--json", default=None, help="write the results here: a JSON list, one object per pair")
    parser.add_argument("--workers", type=int, default=None, help="parallel episode workers (default: all cores; 1 = no Ray)")
    parser.add_argument("--address", default=None, help="Ray cluster address (e.g. auto or head:6379): run the episodes on that cluster's workers; default local")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def run(args: argparse.Namespace) -> int:
    from dcbf.evaluation.closed_loop import evaluate, markdown_table, write_json

    try:
        results = evaluate(args.scene, args.nominal, args.filter, trials=args.trials, seed=args.seed, num_workers=args.workers, quiet=args.quiet,
                           address=args.address, trial_set="validation" if args.validation else "eval")
    except ValueError as err:  # bad scene, policy, filter or count: SceneError and ConfigError are ValueErrors too
        print(f"dcbf eval: error: {err}", file=sys.stderr)
        return 2
    print(markdown_table(results))
    if args.json:
        print(f"wrote {write_json(results, args.json)}")
    return 0
