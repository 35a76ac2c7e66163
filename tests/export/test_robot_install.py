"""The robot side installs without the simulator: `pip install dcbf` (no extras) in a fresh venv runs an exported filter.

Needs the package registry (numpy, onnxruntime, opencv-python-headless and the build backend are
downloaded, or taken from pip's cache); about 35 s on the 2-core development machine.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("dcbf", "teacher_drake", "student_edge", "export", "reconstruct")


def test_install_without_extras_runs_the_robot_script(untrained_file, tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in PACKAGES:  # a copy, so building never writes into the working tree
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    venv = tmp_path / "robot-venv"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120, env=env)
    py = venv / "bin" / "python"
    install = subprocess.run([str(py), "-m", "pip", "install", "-q", str(src)], capture_output=True, text=True, timeout=600, env=env)
    assert install.returncode == 0, install.stdout[-3000:] + install.stderr[-3000:]

    listed = subprocess.run([str(py), "-m", "pip", "list", "--format=freeze"], capture_output=True, text=True, timeout=120, env=env).stdout.lower()
    installed = {line.split("==")[0] for line in listed.split()}
    assert {"dcbf", "numpy", "onnxruntime", "opencv-python-headless"} <= installed
    assert not installed & {"torch", "drake", "casadi", "pycolmap", "ray", "onnx", "zarr"}, sorted(installed)

    video = tmp_path / "in.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (160, 80))
    rng = np.random.default_rng(0)
    for _ in range(8):
        writer.write(rng.integers(0, 256, (80, 160, 3), dtype=np.uint8))
    writer.release()
    run = subprocess.run(
        [str(py), "-m", "student_edge.run", "--model", str(untrained_file), "--video", str(video), "--u-nom", "0.3,0.1"],
        capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path,  # cwd outside the source tree: the installed package runs
    )
    assert run.returncode == 0, run.stderr[-3000:]
    lines = run.stdout.strip().splitlines()
    assert sum(line.startswith("step ") for line in lines) == 8
    assert lines[-1].startswith("8 steps") and "p50" in lines[-1] and "fail-safes 0" in lines[-1]
    # the untrained student is the pass-through filter: the nominal command comes back (in float32)
    assert all("u_safe=(+0.300, +0.100)" in line for line in lines if line.startswith("step "))
    # a bag without the ros extra: a start-up error that says what to install
    bag = subprocess.run(
        [str(py), "-m", "student_edge.run", "--model", str(untrained_file), "--bag", str(video), "--out", str(tmp_path / "replay")],
        capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path,
    )
    assert bag.returncode == 2 and 'pip install "dcbf[ros]"' in bag.stderr, bag.stderr[-3000:]
