"""Collect a distillation dataset: roll out nominal policies, label every step with the teacher, store whole episodes.

For each nominal policy and rollout type, N episodes on the seeded collection trials
(trial seed 1e6 + K, never an evaluation trial): 'nominal' rollouts execute u_nom and record
the teacher's answer as a counterfactual label, 'teacher' rollouts execute the teacher's output,
'student' rollouts execute a student filter (--student) and the teacher labels the states it reaches (DAgger).
Every step logs the RGB frame (once), the history index (t-2D, t-D, t), v, u_nom, the label,
feasibility, intervention, the human-visibility label and the privileged state for relabelling.

With --rest-stop S a rollout whose robot has stood still for S seconds ends there (outcome at_rest); by default every
rollout runs to its world ending, as evaluation does (training caps a long rest's total weight instead).

Crash safe: a killed run keeps every committed episode (finished episodes are committed together at
least every 10 s, each whole or not at all); the same command resumes it and ends with
exactly the dataset an uninterrupted run writes. Another config in the same --out is refused.

  dcbf collect --scene lobby --nominal expert,il,rl,forward --rollouts nominal,teacher --episodes 25 --seed 0 --out runs/data/lobby --workers 2
  dcbf collect --scene lobby --nominal il,rl,forward --rollouts student --student student --episodes 20 --seed 2 --out runs/data/lobby-dagger
"""

from __future__ import annotations

import argparse
import json
import sys

from dcbf.commands import comma_names

HELP = "collect a teacher-labelled dataset (RGB histories, commands, labels) into a crash-safe store"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", required=True, help="built-in scene name or scene folder/file (a `dcbf reconstruct` twin included)")
    parser.add_argument("--nominal", type=comma_names, required=True, help="nominal policies, comma-separated: expert, il, rl, forward, a policy file, vint:MODEL")
    parser.add_argument("--rollouts", type=comma_names, default=["nominal", "teacher"], help="rollout types, comma-separated: nominal, teacher, student (default nominal,teacher)")
    parser.add_argument("--student", default=None, help="filter executed by 'student' rollouts: student (the shipped one for the scene) or onnx:PATH")
    parser.add_argument("--episodes", type=int, required=True, help="episodes per (nominal, rollout) pair")
    parser.add_argument("--seed", type=int, default=0, help="collection seed K: trial seed 1e6 + K, disjoint from evaluation (default 0)")
    parser.add_argument("--out", required=True, help="dataset folder (created, or resumed when it holds the same config)")
    parser.add_argument("--rest-stop", type=float, default=0.0, help="end a rollout once the robot has been at rest this long, s (outcome at_rest; default 0 = never, run to the world's ending as evaluation does)")
    parser.add_argument("--workers", type=int, default=1, help="parallel episode workers through Ray (default 1 = this process, no Ray)")
    parser.add_argument("--address", default=None, help="Ray cluster address (e.g. ray://head:10001 or auto); default a local Ray")
    parser.add_argument("--json", default=None, help="also write the final report here as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def run(args: argparse.Namespace) -> int:
    from dcbf.evaluation.filters import REGISTRY
    from teacher_drake.dataset.collect import CollectConfig, collect

    try:
        config = CollectConfig(scene=args.scene, nominals=tuple(args.nominal), rollouts=tuple(args.rollouts), episodes=args.episodes, seed=args.seed, student=args.student,
                               rest_stop_s=args.rest_stop if args.rest_stop != 0 else None)
        report = collect(config, args.out, workers=args.workers, address=args.address, quiet=args.quiet, filters=REGISTRY)
    except ValueError as err:  # bad scene, policy or count, another config in --out: DatasetError and SceneError are ValueErrors
        print(f"dcbf collect: error: {err}", file=sys.stderr)
        return 2
    r = report
    print(
        f"{r.folder}: {r.episodes} episodes ({r.new_episodes} new), {r.transitions} transitions ({r.new_transitions} new), "
        f"intervention rate {100 * r.intervention_rate:.1f} %, infeasible steps {r.infeasible}, "
        f"{r.time_s:.1f} s, {r.transitions_per_s:.1f} transitions/s"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(r.to_json(), f, indent=2)
    return 0
