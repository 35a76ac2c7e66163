"""The layer contract (``[tool.importlinter]`` in pyproject.toml) holds, and fails on a back-edge.

The contract is checked by import-linter, the tool, on this tree; then on a copy of the tree with one
deliberately added upward import each, so a contract that cannot fail (a layer missing, a lazy import
not seen) is caught here.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("dcbf", "teacher_drake", "student_edge", "export", "reconstruct")
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(root: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([str(LINT), str(root / "pyproject.toml"), "--no-cache"], cwd=root, env=env, capture_output=True, text=True)


def test_the_tree_keeps_every_contract():
    result = _lint(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "4 kept, 0 broken" in result.stdout


BACK_EDGES = {
    # (file, line appended, the contract it breaks)
    "cbf imports the world, lazily": ("teacher_drake/cbf/qp.py", "def _back_edge():\n    from teacher_drake.world import simulation\n", "Wings are layered"),
    "student imports export": ("student_edge/model.py", "def _back_edge():\n    import export.writer\n", "Wings are layered"),
    "dataset imports the filter registry": ("teacher_drake/dataset/collect.py", "from dcbf.evaluation import filters\n", "Wings are layered"),
    "dataset imports a baseline": ("teacher_drake/dataset/store.py", "def _back_edge():\n    import teacher_drake.baselines.ellipses\n", "independent"),
    "runtime imports torch": ("student_edge/runtime.py", "def _back_edge():\n    import torch\n", "installs without the simulator"),
    "bag replay imports the simulator's video": ("student_edge/replay.py", "def _back_edge():\n    import teacher_drake.world.video\n", "installs without the simulator"),
    "bag reader imports torch": ("student_edge/bag.py", "def _back_edge():\n    import torch\n", "installs without the simulator"),
    "cbf imports Drake": ("teacher_drake/cbf/barriers.py", "def _back_edge():\n    import pydrake\n", "mathematics is pure"),
    # between the top-level packages: dcbf > export > student_edge > teacher_drake, dcbf > reconstruct > teacher_drake
    "the teacher's root imports the application, lazily": ("teacher_drake/seeds.py", "def _back_edge():\n    from dcbf import cli\n", "Wings are layered"),
    "nominal imports the student": ("teacher_drake/nominal/registry.py", "def _back_edge():\n    import student_edge.checkpoint\n", "Wings are layered"),
    "reconstruct imports export": ("reconstruct/pipeline.py", "def _back_edge():\n    import export.writer\n", "Wings are layered"),
    "export imports the application": ("export/writer.py", "def _back_edge():\n    import dcbf.evaluation.filters\n", "Wings are layered"),
    "the robot runtime imports the application": ("student_edge/run.py", "def _back_edge():\n    import dcbf.evaluation.onnx_filter\n", "installs without the simulator"),
}


@pytest.fixture(scope="module")
def tree_copy(tmp_path_factory) -> Path:
    copy = tmp_path_factory.mktemp("tree")
    ignore = shutil.ignore_patterns("*.pt", "*.png", "*.onnx", "*.zip", "__pycache__", "pretrained", "scenes")
    for package in PACKAGES:
        shutil.copytree(ROOT / package, copy / package, ignore=ignore)
    shutil.copy(ROOT / "pyproject.toml", copy / "pyproject.toml")
    return copy


@pytest.mark.parametrize("name", sorted(BACK_EDGES))
def test_a_deliberate_back_edge_breaks_the_contract(tree_copy, name):
    file, line, contract = BACK_EDGES[name]
    path = tree_copy / file
    original = path.read_text()
    try:
        path.write_text(original + "\n\n" + line)
        result = _lint(tree_copy)
    finally:
        path.write_text(original)
    assert result.returncode != 0, f"{name}: lint-imports passed with the back-edge in place"
    broken = result.stdout.split("Broken contracts", 1)[-1]
    assert contract in broken, result.stdout
