"""The tests that compare a stored golden or a measured value with a threshold hold under torch's other kernels.

Floating point is not portable: torch picks its convolution (oneDNN), matrix product (MKL) and
elementwise (ATen) kernels by CPU, and the last bit of their answers differs between machines. A
test that holds only on the developer's CPU fails on a user's first ``pytest``. Here the tests
marked ``portable`` run again in a subprocess with each kernel family forced to another code path,
so such a test fails on the developer's own machine:

- ``ATEN_CPU_CAPABILITY=default``: ATen's scalar kernels instead of AVX2/AVX-512;
- ``MKL_CBWR=COMPATIBLE``: MKL's code path for any x86-64 CPU;
- ``ONEDNN_MAX_CPU_ISA=SSE41``: oneDNN's SSE4.1 kernels.

Measured on an AVX2 AMD EPYC: MKL's or oneDNN's other path alone moves the IL policy's closed loop by
1e-3 within two steps (the golden's old 1e-9 comparison failed under each, as it failed on another
machine of the same kind); ATen's alone left it unchanged. ``OPENBLAS_CORETYPE`` is left as the machine
sets it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
OTHER_KERNELS = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE", "ONEDNN_MAX_CPU_ISA": "SSE41"}


def test_other_kernels_really_change_the_arithmetic():
    """The forced kernels are not a no-op: a float32 convolution's last bits differ from the default's."""
    code = (
        "import torch, hashlib; g = torch.Generator().manual_seed(0);"
        "x = torch.randn(4, 9, 40, 80, generator=g); w = torch.randn(16, 9, 3, 3, generator=g);"
        "y = torch.nn.functional.conv2d(x, w, padding=1); l = torch.randn(64, 300, generator=g) @ torch.randn(300, 64, generator=g);"
        "print(hashlib.sha256(y.numpy().tobytes() + l.numpy().tobytes()).hexdigest())"
    )
    run = lambda env: subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout  # noqa: E731
    assert run({**os.environ, **OTHER_KERNELS}) != run({k: v for k, v in os.environ.items() if k not in OTHER_KERNELS})


def test_portable_tests_pass_under_the_other_kernels():
    if all(os.environ.get(k) == v for k, v in OTHER_KERNELS.items()):
        pytest.skip("already running under the other kernels (this is the subprocess)")
    env = {**os.environ, **OTHER_KERNELS}
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "portable and not expensive", str(ROOT / "tests")],
        cwd=ROOT, env=env, capture_output=True, text=True,
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    assert " passed" in result.stdout and " failed" not in result.stdout
