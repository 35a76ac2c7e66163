"""The input check both baselines apply before filtering (pure numpy)."""

from __future__ import annotations

import numpy as np


def invalid_field(u_nom: np.ndarray, x: np.ndarray, p_WH: np.ndarray, human_radius: float) -> str:
    """Name of the first input a baseline cannot use ('' when all are usable): a non-finite command
    ``u_nom``, robot state ``x`` (W) or human position ``human_track`` (W, m), or a human radius that
    is not a finite positive number (m)."""
    for name, value in (("u_nom", u_nom), ("x", x), ("human_track", p_WH)):
        if not np.all(np.isfinite(value)):
            return name
    return "" if np.isfinite(human_radius) and human_radius > 0.0 else "human_radius"
