"""The tracker of a run or a re-analysis, as its `features` dict names it, and what it says.

A `features` dict is {"tracker": NAME, **settings} (estimator.trackers.registry). New runs and
analyses name their tracker (default `auto`); a dict without `tracker` (logs written before
trackers existed) means the marks tracker, so those logs re-analyse exactly as before. Both `rig
run` and `rig analyze` build trackers and merge their state into the estimate's flags here, so the
two cannot drift apart.
"""
from __future__ import annotations

from typing import Any, Iterable

import numpy as np

from estimator.trackers.registry import DEFAULT, LEGACY, TRACKERS, from_features, tracker_class
from estimator.trackers.state import TrackState

TRACKER_KEY = "tracker"


def tracker_name(features: dict) -> str:
    """The tracker a features dict means (none named: the legacy marks tracker)."""
    return str(features.get(TRACKER_KEY, LEGACY))


def for_new_run(features: dict) -> dict:
    """A protocol's features with the tracker named (unnamed: the default, `auto`)."""
    return {TRACKER_KEY: DEFAULT, **features} if TRACKER_KEY not in features else dict(features)


def points_asked(features: dict, n_markers: int) -> int | None:
    """Rows to ask the tracker for: the marks (marks, auto); tip, texture and dense give their own."""
    return n_markers if tracker_name(features) in ("marks", "auto") else None


def build_tracker(features: dict, n_markers: int, principal_point: tuple[float, float] | None,
                  model: str | None):
    """The tracker, checked: unknown name or setting, bad value, unsupported model -> ValueError."""
    return from_features(features, n_points=points_asked(features, n_markers), principal_point=principal_point,
                         model=model or None)


def tracker_keys() -> set[str]:
    """Every setting of any tracker (what `--set` routes to the tracker rather than the estimator)."""
    return {key for row in TRACKERS.values() for key in row.load().DEFAULTS}


def split_settings(assignments: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """KEY=VALUE settings -> (the tracker's, the estimator's), by the keys trackers know."""
    keys = tracker_keys()
    return ({k: v for k, v in assignments.items() if k in keys},
            {k: v for k, v in assignments.items() if k not in keys})


def with_tracker(features: dict, name: str | None, settings: dict | None) -> dict:
    """`features` switched to tracker `name` (its own settings kept only if it is the same tracker)
    with `settings` on top."""
    out = dict(features)
    if name and name != tracker_name(out):
        out = {TRACKER_KEY: name}
    elif name:
        out[TRACKER_KEY] = name
    return {**out, **(settings or {})}


def merged_flags(estimator_flags: Iterable[str], state: TrackState | None) -> tuple[str, ...]:
    """The estimator's flags, then the tracker's (tracking_lost, tracking_reacquired,
    too_few_points), each once."""
    out = list(estimator_flags)
    for flag in (state.flags if state is not None else ()):
        if flag not in out:
            out.append(flag)
    return tuple(out)


def chosen(tracker) -> tuple[str, str] | None:
    """(name, why) of the tracker `auto` chose, once it has; None before, or for another tracker."""
    picked = getattr(tracker, "chosen", None)
    return None if picked is None else (picked.name, getattr(tracker, "why", ""))


def gain_points(features: dict, markers: np.ndarray, width: int, height: int) -> np.ndarray:
    """Image-plane points (px, y up, origin at the principal point) of a tracker's output points
    at the start, where it has points of its own (texture's and dense's virtual points); empty otherwise.
    The SMO gain must cover the speed of every point the estimator will be given."""
    name = tracker_name(features)
    if name not in ("texture", "dense", "auto"):
        return np.zeros((0, 2))
    cls = tracker_class("dense" if name == "dense" else "texture")
    settings = {k: v for k, v in features.items() if k in cls.DEFAULTS}
    return cls(None, None, None, **settings).virtual_points((height, width))

