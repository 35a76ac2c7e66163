"""One scene (built-in or a `dcbf reconstruct` twin) to one checked ONNX safety filter, DAgger rounds included.

Stages, each a folder under --out with its config and a done-marker, reused only when the same
stage version and config made it:

  collect (nominal + teacher rollouts) -> augment -> train -> R rounds of (student rollouts of the
  current student -> augment -> fine-tune on the aggregate -> validate against the current student
  on the validation trials, keep the better) -> export (DIR/filter.onnx, checked) ->
  evaluate (none / teacher / student on the evaluation trials)

then DIR/report.md, DIR/report.json (data sizes, per-round validation, closed-loop table with 95 %
intervals, held-out metrics, wall time per stage) and DIR/boundary.png. Killed at any moment, the
same command resumes where it stopped (stage, episode, epoch) and ends with the files of an
uninterrupted run; another config in the same --out is refused, naming what differs.

--budget-minutes M measures a probe (one episode per source, one epoch) and sizes the episodes and
epochs to about M minutes of wall time; sizes given explicitly (--episodes, --epochs, ...) win.
The plan is printed before the run starts.

  dcbf distill lobby --out runs/distill/lobby --budget-minutes 120 --workers 2
  dcbf distill runs/twin --out runs/distill/twin --nominal expert,forward --rounds 2 --workers 2
  dcbf distill lobby --out /tmp/tiny --nominal forward --episodes 1 --epochs 1 --rounds 1 --round-episodes 1 \\
      --round-epochs 1 --per-state 2 --validation-trials 1 --trials 1 --time-limit 6   # a tiny run
"""

from __future__ import annotations

import argparse
import sys

from dcbf.commands import comma_names

HELP = "one scene or twin to a checked ONNX filter: collect -> augment -> train -> DAgger rounds -> export -> eval, resumable"

_SIZES = {
    "episodes": ("--episodes", int, "initial collection episodes per (nominal, rollout) source"),
    "epochs": ("--epochs", int, "training epochs of the round-0 student"),
    "round_episodes": ("--round-episodes", int, "student-rollout episodes per nominal per DAgger round"),
    "round_epochs": ("--round-epochs", int, "fine-tuning epochs per DAgger round"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dcbf.evaluation.distill import DistillConfig

    d = DistillConfig(scene="")
    parser.add_argument("scene", metavar="SCENE", help="built-in scene name or scene folder (a `dcbf reconstruct` twin included)")
    parser.add_argument("--out", required=True, help="run folder DIR (created, or resumed when it holds the same config)")
    parser.add_argument("--nominal", type=comma_names, default=None,
                        help="nominal policies, comma-separated (default expert,il,rl,forward on a built-in scene, expert,forward on a twin)")
    parser.add_argument("--budget-minutes", type=float, default=None, help="size the episodes and epochs not given to about this much wall time, min")
    parser.add_argument("--rounds", type=int, default=d.rounds, help=f"DAgger rounds (default {d.rounds})")
    for name, (flag, kind, text) in _SIZES.items():
        parser.add_argument(flag, type=kind, default=None, help=f"{text} (default {getattr(d, name)}, or planned from --budget-minutes)")
    parser.add_argument("--per-state", type=int, default=d.per_state, help=f"augmented samples per state, the logged command included (default {d.per_state})")
    parser.add_argument("--lr", type=float, default=d.lr, help=f"learning rate of the round-0 student (default {d.lr:g})")
    parser.add_argument("--round-lr", type=float, default=d.round_lr, help=f"fine-tuning learning rate of the rounds (default {d.round_lr:g})")
    parser.add_argument("--validation-trials", type=int, default=d.validation_trials, help=f"validation trials per nominal (default {d.validation_trials})")
    parser.add_argument("--trials", type=int, default=d.trials, help=f"evaluation trials per (nominal, filter) (default {d.trials})")
    parser.add_argument("--time-limit", type=float, default=d.time_limit_s, help=f"episode time limit, s (default {d.time_limit_s:g})")
    parser.add_argument("--seed", type=int, default=d.seed, help="collection / augmentation / training / validation / evaluation seed (default 0)")
    parser.add_argument("--threads", type=int, default=d.threads, help=f"torch threads of training (default {d.threads})")
    parser.add_argument("--head", choices=("mlp", "safe-set"), default=d.head, help=f"the student's action head (default {d.head})")
    parser.add_argument("--grid-stride", type=int, default=d.grid_stride, help=f"the encoder's last-grid stride, px (default {d.grid_stride}; 4 keeps a far person)")
    parser.add_argument("--rest-hold", type=float, default=d.rest_hold, help="hold at rest of the deployed output: below 0.05 m/s an acceleration under this brakes to rest, m/s^2 (default 0 = off)")
    parser.add_argument("--patience", type=int, default=d.patience, help=f"stop each training after this many epochs without a better held-out score; --epochs and --round-epochs are the budgets (default {d.patience}; 0 = every epoch)")
    parser.add_argument("--workers", type=int, default=1, help="parallel episode workers through Ray (default 1 = this process, no Ray)")
    parser.add_argument("--compile", action="store_true", help="train through torch.compile of the frame encoder (about a minute to compile per training; on CPU needs g++ or clang++; a run may be resumed with or without it)")
    parser.add_argument("--address", default=None, help="Ray cluster address for collection (default a local Ray)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def config_from_args(args: argparse.Namespace):
    """(the ``DistillConfig`` of the parsed arguments, the sizes given explicitly); ValueError for bad values."""
    from dcbf.evaluation import distill

    given = [name for name in _SIZES if getattr(args, name) is not None]
    base = distill.DistillConfig(scene="")
    config = distill.DistillConfig(
        scene=args.scene,
        nominals=tuple(args.nominal) if args.nominal else distill.default_nominals(args.scene),
        **{name: getattr(args, name) if getattr(args, name) is not None else getattr(base, name) for name in _SIZES},
        per_state=args.per_state, lr=args.lr, rounds=args.rounds, round_lr=args.round_lr, validation_trials=args.validation_trials,
        trials=args.trials, time_limit_s=args.time_limit, seed=args.seed, threads=args.threads, head=args.head, budget_minutes=args.budget_minutes,
        patience=args.patience, grid_stride=args.grid_stride, rest_hold=args.rest_hold,
    )
    return config, given


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from dcbf.evaluation import distill

    try:
        config, given = config_from_args(args)
        path = distill.main(config, args.out, given=given, workers=args.workers, address=args.address, quiet=args.quiet, compile=args.compile)
    except ValueError as err:
        print(f"dcbf distill: error: {err}", file=sys.stderr)
        return 2
    report = json.loads(Path(path).read_text())
    print((Path(args.out) / "report.md").read_text())
    print(f"filter file: {(Path(args.out) / report['filter']['path']).resolve()}")
    print(f"report: {Path(path).resolve()}")
    return 0
