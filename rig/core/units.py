"""Micrometre helpers for the edges (protocol scripts, reports); everything inside is SI."""
from __future__ import annotations

import numpy as np

UM = 1e-6


def um(*values: float) -> np.ndarray | float:
    """Micrometres -> metres: um(6) == 6e-6; um(50, 50, 50) -> array of three."""
    if len(values) == 1:
        return float(values[0]) * UM
    return np.asarray(values, dtype=float) * UM


def um_s(*values: float) -> np.ndarray | float:
    """Micrometres per second -> m/s (same shape rules as um)."""
    return um(*values)
