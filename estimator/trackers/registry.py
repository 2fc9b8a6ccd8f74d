"""Trackers by name, built from a settings dict (a protocol's or a log's `features`, `--set` strings).

`features` dicts written before trackers existed hold FeatureExtractor settings and no `tracker`
key: they mean `marks`, so old logs re-analyse exactly as before.
"""
from __future__ import annotations

from typing import Any

from estimator.models import MotionModel
from estimator.trackers.auto import AutoTracker
from estimator.trackers.base import Tracker
from estimator.trackers.dense import DenseTracker
from estimator.trackers.marks import MarksTracker
from estimator.trackers.texture import TextureTracker
from estimator.trackers.tip import TipTracker

TRACKERS: dict[str, type[Tracker]] = {cls.name: cls for cls in (MarksTracker, TipTracker, TextureTracker, DenseTracker, AutoTracker)}
DEFAULT = "auto"  # for new runs and analyses
LEGACY = "marks"  # for a features dict without a `tracker` key


def _lookup(name: str) -> type[Tracker]:
    try:
        return TRACKERS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown tracker '{name}' (known: {', '.join(TRACKERS)})") from None


def make_tracker(name: str, n_points: int | None = None, principal_point: tuple[float, float] | None = None,
                 model: str | MotionModel | None = None, **settings: Any) -> Tracker:
    """A fresh tracker; unknown names or settings, bad values -> ValueError; a model the tracker
    cannot support -> UnsupportedModel (a ValueError)."""
    return _lookup(name)(n_points, principal_point, model, **settings)


def from_features(features: dict[str, Any], n_points: int | None = None,
                  principal_point: tuple[float, float] | None = None,
                  model: str | MotionModel | None = None) -> Tracker:
    """The tracker a `features` dict describes: {"tracker": NAME, **settings}; no name: marks."""
    settings = dict(features)
    name = settings.pop("tracker", LEGACY)
    return make_tracker(name, n_points, principal_point, model, **settings)


def list_settings(name: str) -> dict[str, Any]:
    """Every setting of a tracker with its default (auto: its own and every candidate's)."""
    return dict(_lookup(name).DEFAULTS)
