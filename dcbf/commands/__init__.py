"""The `dcbf` sub-commands, one module each (see ``dcbf.cli``), and the argument types they share. A sub-command
may import ``dcbf.evaluation`` and every stage below it, never ``dcbf.cli``."""

from __future__ import annotations

import argparse


def comma_names(text: str) -> list[str]:
    """argparse type of a non-empty comma-separated list of names ('expert, il' -> ['expert', 'il'])."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("expected a comma-separated list of names")
    return names
