"""The baseline commit beside this tree in one benchmark run: a temporary ``git worktree`` of it, and a
measurement run in a fresh process whose packages are a given tree's (its own PYTHONPATH).

Used by ``collect.py``, ``world_step.py`` and ``evaluate.py``, which time the same work at ``BASELINE``
(the commit before the throughput work) and at this tree, alternating, in the same run.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

BASELINE = "dd8e449"
"""The commit every throughput benchmark measures as its baseline."""
ROOT = Path(__file__).resolve().parents[1]


def head_commit() -> str:
    """This tree's short commit hash."""
    return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()


@contextlib.contextmanager
def baseline_worktree(commit: str) -> Iterator[Path]:
    """A detached ``git worktree`` of ``commit`` in a temporary folder, removed afterwards."""
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / f"baseline-{commit}"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), commit], check=True, capture_output=True)
        try:
            yield tree
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)


def run_in(script: str | Path, tree: Path, spec: dict, env: dict | None = None) -> dict:
    """``script --measure SPEC`` in a fresh process whose ``teacher_drake`` is ``tree``'s; its last stdout line as JSON."""
    done = subprocess.run([sys.executable, str(script), "--measure", json.dumps(spec)], env={**os.environ, "PYTHONPATH": str(tree), **(env or {})},
                          capture_output=True, text=True, cwd=tree)
    if done.returncode != 0:
        raise RuntimeError(f"measurement in {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])
