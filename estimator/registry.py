"""Estimators by name, with their settings: the one entry point for the rig and the CLI.

Adding an estimator is one module (a BaseEstimator subclass declaring its DEFAULTS, and where it
has them its smoothing KNOB and its DERIVED settings) plus one line in ESTIMATORS. The table names
modules rather than importing them, so listing names (for --help) loads no compiled kernels.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

from ground.registry import Entry, help_text, lookup

if TYPE_CHECKING:  # the table itself must stay light to import (numba kernels load with the classes)
    import numpy as np

    from estimator.base import Estimate, Estimator
    from estimator.models import MotionModel

# name: its module and class, and the variants `rig compare` runs by default (extra["lineup"])
ESTIMATORS: dict[str, Entry] = {
    "smo": Entry("estimator.smo", "SlidingModeObserver",
                 extra={"lineup": ("smo", "smo:D=100")}),  # thesis; + combined control
    "stsmo": Entry("estimator.supertwisting", "SuperTwistingObserver", extra={"lineup": ("stsmo",)}),
    "kalman": Entry("estimator.kalman", "MotionKalman", extra={"lineup": ("kalman",)}),
    "fdls": Entry("estimator.fdls", "FiniteDifference", extra={"lineup": ("fdls",)}),  # the floor: least lag
}


def estimator_class(name: str) -> type:
    """The class registered as `name`; an unknown name is a BadInput naming the known ones."""
    return lookup(ESTIMATORS, name, "estimator").load()


def estimator_help(default: str | None = None) -> str:
    """The --estimator help, from the table."""
    return help_text(ESTIMATORS, default)


def default_lineup() -> str:
    """`rig compare`'s default line-up, from the table: "smo,smo:D=100,stsmo,...\""""
    return ",".join(v for row in ESTIMATORS.values() for v in row.extra.get("lineup", ()))


def make_estimator(name: str, model: str | MotionModel, **settings: Any) -> Estimator:
    """A fresh estimator; settings may be strings (from `--set KEY=VALUE`), coerced to the default's type."""
    return estimator_class(name)(model, **settings)


def canonical_settings(name: str, settings: dict[str, Any]) -> dict[str, Any]:
    """settings with aliases (smo's `gain`, `rho` for M) under the names the estimator lists."""
    from estimator.base import canonical_names

    return canonical_names(name, settings, estimator_class(name).ALIASES)


def list_settings(name: str) -> dict[str, Any]:
    """Every setting of an estimator with its default."""
    return dict(estimator_class(name).DEFAULTS)


def knob(name: str) -> tuple[str, tuple] | None:
    """The estimator's one setting that trades noise against lag, and the values `compare --plot`
    sweeps; None for an estimator without one."""
    return estimator_class(name).KNOB


def derived_settings(name: str) -> dict[str, str]:
    """Settings the rig derives from the motion when not given: {setting: kind}, kind "gain" (a
    switching gain above the fastest mark's image speed) or "random_walk" (a Kalman intensity)."""
    return dict(estimator_class(name).DERIVED)


def run_batch(estimator: Estimator, times: Sequence[float], points_list: Sequence[np.ndarray | None],
              seqs: Sequence[int] | None = None) -> list[Estimate]:
    """Feed recorded frames in order: by construction identical to streaming them through update()."""
    seqs = [None] * len(times) if seqs is None else seqs
    if not len(times) == len(points_list) == len(seqs):
        raise ValueError(f"{len(times)} times, {len(points_list)} point sets and {len(seqs)} seqs")
    return [estimator.update(t, p, s) for t, p, s in zip(times, points_list, seqs)]
