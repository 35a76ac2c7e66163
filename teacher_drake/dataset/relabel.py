"""A dataset seen through another teacher: labels recomputed from the stored privileged state.

The store keeps every state's privileged observation, so a student can be distilled from a
teacher with other settings without collecting again (the margin ablation: ``beta = 0``).
``Relabelled`` wraps a ``store.Dataset`` and answers ``samples`` and the label columns
(``u_safe``, ``feasible``, ``intervened``) with ``Teacher.relabel`` under ``TeacherConfig``
overrides; everything else (frames, commands, episodes) is the wrapped dataset's.

Which samples: the wrapped dataset's feasible samples (logged and augmented), relabelled; a
sample infeasible for the new teacher is dropped. For overrides that only relax the rows
(``beta = 0`` removes the human's uncertainty margin) every such sample stays feasible; states
that only the relaxed teacher could solve are not added.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np

LABEL_COLUMNS = ("u_safe", "feasible", "intervened")
"""Per-step arrays that depend on the teacher."""


def parse_overrides(text: str) -> dict[str, float]:
    """'beta=0,gamma=2' -> {'beta': 0.0, 'gamma': 2.0}; ValueError for a malformed entry or an unknown field."""
    from dataclasses import fields

    from teacher_drake.cbf.teacher import TeacherConfig

    known = {f.name for f in fields(TeacherConfig)}
    out: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep or key not in known:
            raise ValueError(f"teacher override {part!r}: expected FIELD=NUMBER with FIELD a TeacherConfig field ({', '.join(sorted(known))})")
        try:
            out[key] = float(value)
        except ValueError:
            raise ValueError(f"teacher override {part!r}: {value!r} is not a number") from None
    return out


class Relabelled:
    """``ds`` with labels from its recorded teacher config updated by ``overrides`` (see the module docstring)."""

    def __init__(self, ds, overrides: dict[str, Any]) -> None:
        from dataclasses import replace

        from teacher_drake.config import to_dict
        from teacher_drake.cbf.teacher import Teacher, recorded_teacher_config

        if not overrides:
            raise ValueError("Relabelled needs at least one teacher override")
        recorded = recorded_teacher_config(ds.meta["config"]["teacher"], source=f"{ds.folder}/dataset.json teacher")
        self.base = ds
        self.teacher = Teacher(replace(recorded, **overrides))
        self.overrides = dict(overrides)
        meta = json.loads(json.dumps(ds.meta))
        meta["config"]["teacher"] = to_dict(self.teacher.config)
        meta["config"]["relabelled"] = self.overrides
        key = json.dumps({"base": ds.config_hash, "overrides": self.overrides}, sort_keys=True)
        meta["config_hash"] = hashlib.sha256(key.encode()).hexdigest()
        self.meta = meta

    def __getattr__(self, name: str):
        return getattr(self.base, name)

    @property
    def config_hash(self) -> str:
        return str(self.meta["config_hash"])

    def _relabel(self, state: np.ndarray, u: np.ndarray):
        unique, index = np.unique(state, return_inverse=True)
        constraints = self.teacher.constraints(self.base.privileged(unique))
        return self.teacher.relabel(constraints, np.asarray(u, dtype=np.float64), state_index=index)

    def samples(self, rows: Any) -> dict[str, np.ndarray]:
        """``Dataset.samples`` with the new teacher's labels (samples it finds infeasible dropped)."""
        s = self.base.samples(rows)
        if not s["state"].size:
            return s
        res = self._relabel(s["state"], s["u"])
        keep = res.feasible
        return {
            "state": s["state"][keep],
            "u": s["u"][keep],
            "u_safe": res.u_safe[keep].astype(np.float32),
            "intervened": res.intervened[keep],
        }

    def read(self, name: str, rows: Any) -> np.ndarray:
        """``Dataset.read``; the label columns for the logged u_nom come from the new teacher (u_safe NaN where infeasible)."""
        if name not in LABEL_COLUMNS:
            return self.base.read(name, rows)
        index = self.base._rows(rows, self.base.n_transitions)
        feasible = self.base.read("feasible", index)
        res = self._relabel(index, self.base.read("u_nom", index))
        ok = res.feasible & feasible
        if name == "feasible":
            return ok
        if name == "intervened":
            return res.intervened & ok
        return np.where(ok[:, None], res.u_safe, np.nan).astype(np.float32)
