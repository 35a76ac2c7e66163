"""The privileged teacher (CasADi DP-CBF, exact CBF-QP) and its Drake-hosted world."""

from __future__ import annotations

import importlib
from typing import Any

# Exported lazily so that `import teacher_drake` (done by the `dcbf` CLI) does not import CasADi or numba.
_LAZY = {"Teacher": "teacher_drake.teacher", "TeacherConfig": "teacher_drake.teacher"}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'teacher_drake' has no attribute {name!r}")
