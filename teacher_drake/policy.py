"""The two interfaces an episode runs: a nominal navigation policy and a safety filter.

Both are black boxes to the world. A nominal policy maps an observation to
u_nom = (a m/s^2, omega rad/s); RGB policies must read only ``obs.robot``
(the privileged part is there for the expert planner alone). A safety filter
maps (observation, u_nom) to u_safe; the teacher reads ``obs.privileged``, the
student only ``obs.robot.frames`` and ``obs.robot.speed``.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from teacher_drake.observation import Observation


@runtime_checkable
class NominalPolicy(Protocol):
    name: str

    def reset(self, trial: Any) -> None:
        """Start a new episode (``trial`` is a ``teacher_drake.scenarios.Trial``)."""

    def act(self, obs: Observation) -> np.ndarray:
        """(2,) nominal command (a, omega)."""


@runtime_checkable
class SafetyFilter(Protocol):
    name: str

    def reset(self, trial: Any) -> None:
        """Start a new episode."""

    def filter(self, obs: Observation, u_nom: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """(2,) safe command and per-step info (at least ``intervened: bool``, ``feasible: bool``)."""
