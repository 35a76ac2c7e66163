"""The interfaces an episode runs: a nominal navigation policy, a safety filter, and a source of filters by spec.

Both are black boxes to the world. A nominal policy maps an observation to
u_nom = (a m/s^2, omega rad/s); RGB policies must read only ``obs.robot``
(the privileged part is there for the expert planner alone). A safety filter
maps (observation, u_nom) to u_safe; the teacher reads ``obs.privileged``, the
student only ``obs.robot.frames`` and ``obs.robot.speed``. Either may declare
``reads_frames = False`` (it never reads ``obs.robot.frames``): an episode in which
nothing reads them is not rendered (``reads_frames``). A ``FilterSource`` builds
filters from specs (``dcbf.evaluation.filters.REGISTRY``); a lower layer that must run
a filter it is handed by spec (collection's student rollouts) takes one as an argument.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from teacher_drake.observation import Observation


@runtime_checkable
class NominalPolicy(Protocol):
    name: str

    def reset(self, trial: Any) -> None:
        """Start a new episode (``trial`` is a ``teacher_drake.world.scenarios.Trial``)."""

    def act(self, obs: Observation) -> np.ndarray:
        """(2,) nominal command (a, omega)."""


@runtime_checkable
class SafetyFilter(Protocol):
    name: str

    def reset(self, trial: Any) -> None:
        """Start a new episode."""

    def filter(self, obs: Observation, u_nom: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """(2,) safe command and per-step info (at least ``intervened: bool``, ``feasible: bool``)."""


@runtime_checkable
class FilterSource(Protocol):
    """Safety filters by spec (``none``, ``teacher``, ``student``, ``onnx:PATH``, ...)."""

    def check_for_scene(self, spec: str, scene_name: str) -> None:
        """ValueError unless ``spec`` names a filter that exists for the scene ``scene_name``."""

    def make(self, spec: str, world: Any) -> SafetyFilter | None:
        """The filter ``spec`` names, matched to ``world`` (None for 'none')."""

    def file(self, spec: str, scene_name: str) -> Path | None:
        """The file the filter ``spec`` runs for ``scene_name`` (None when it runs none)."""


def reads_frames(policy_or_filter: Any) -> bool:
    """Whether ``policy_or_filter`` reads ``obs.robot.frames``: its ``reads_frames`` attribute, True when it has none.

    Only an explicit ``reads_frames = False`` lets an episode skip rendering; anything that does not say
    (a wrapper that records observations, a user's policy) gets its frames. None (no filter) reads nothing.
    """
    return policy_or_filter is not None and bool(getattr(policy_or_filter, "reads_frames", True))
