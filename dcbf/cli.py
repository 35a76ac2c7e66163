"""The `dcbf` console script: one sub-command per job.

Each sub-command lives in its own module exposing ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. Those modules import only
``argparse``-level things at import time, so ``dcbf --help`` stays fast; heavy
libraries (Drake, torch, Ray) are imported inside ``run``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

# name -> module. A job appears here only once it is built.
COMMANDS: dict[str, str] = {
    "verify-barrier": "dcbf.commands.verify_barrier",
    "scene": "dcbf.commands.scene",
    "train-nominal": "dcbf.commands.train_nominal",
    "eval": "dcbf.commands.eval",
    "demo": "dcbf.commands.demo",
    "collect": "dcbf.commands.collect",
    "augment": "dcbf.commands.augment",
    "data": "dcbf.commands.data",
    "train": "dcbf.commands.train",
    "student": "dcbf.commands.student",
    "plot": "dcbf.commands.plot",
    "export": "dcbf.commands.export",
    "distill": "dcbf.commands.distill",
    "reconstruct": "dcbf.commands.reconstruct",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dcbf",
        description=(
            "Distil a privileged DP-CBF safety filter into an RGB-only safety filter. "
            "Units are SI throughout: metres, seconds, radians (degrees only where a flag says so)."
        ),
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        command = sub.add_parser(
            name,
            help=module.HELP,
            description=(module.__doc__ or module.HELP).strip(),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    level = logging.WARNING - 10 * args.verbose
    if not getattr(args, "quiet", False) and args.verbose == 0:
        level = logging.INFO
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    return int(args._run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
