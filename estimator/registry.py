"""Estimators by name, with their settings: the one entry point for the rig and the CLI."""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from estimator.base import Estimate, Estimator, canonical_names
from estimator.fdls import FiniteDifference
from estimator.kalman import MotionKalman
from estimator.models import MotionModel
from estimator.smo import SlidingModeObserver
from estimator.supertwisting import SuperTwistingObserver

ESTIMATORS = {cls.name: cls for cls in (SlidingModeObserver, FiniteDifference, MotionKalman, SuperTwistingObserver)}


def _lookup(name: str) -> type:
    try:
        return ESTIMATORS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown estimator '{name}' (known: {', '.join(ESTIMATORS)})") from None


def make_estimator(name: str, model: str | MotionModel, **settings: Any) -> Estimator:
    """A fresh estimator; settings may be strings (from `--set KEY=VALUE`), coerced to the default's type."""
    return _lookup(name)(model, **settings)


def canonical_settings(name: str, settings: dict[str, Any]) -> dict[str, Any]:
    """settings with aliases (smo's `gain`, `rho` for M) under the names the estimator lists."""
    return canonical_names(name, settings, _lookup(name).ALIASES)


def list_settings(name: str) -> dict[str, Any]:
    """Every setting of an estimator with its default."""
    return dict(_lookup(name).DEFAULTS)


def run_batch(estimator: Estimator, times: Sequence[float], points_list: Sequence[np.ndarray | None],
              seqs: Sequence[int] | None = None) -> list[Estimate]:
    """Feed recorded frames in order: by construction identical to streaming them through update()."""
    seqs = [None] * len(times) if seqs is None else seqs
    if not len(times) == len(points_list) == len(seqs):
        raise ValueError(f"{len(times)} times, {len(points_list)} point sets and {len(seqs)} seqs")
    return [estimator.update(t, p, s) for t, p, s in zip(times, points_list, seqs)]
