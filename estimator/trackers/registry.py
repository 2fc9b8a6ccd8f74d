"""Trackers by name, built from a settings dict (a protocol's or a log's `features`, `--set` strings).

`features` dicts written before trackers existed hold FeatureExtractor settings and no `tracker`
key: they mean `marks`, so old logs re-analyse exactly as before.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ground.registry import Entry, help_text, lookup

if TYPE_CHECKING:  # the table stays light (the parser lists its names): classes load when chosen
    from estimator.models import MotionModel
    from estimator.trackers.base import Tracker

TRACKERS: dict[str, Entry] = {
    "marks": Entry("estimator.trackers.marks", "MarksTracker", "bright or dark marks"),
    "tip": Entry("estimator.trackers.tip", "TipTracker", "a probe tip's apex"),
    "texture": Entry("estimator.trackers.texture", "TextureTracker", "the image's texture, as virtual points"),
    "dense": Entry("estimator.trackers.dense", "DenseTracker", "a region aligned whole to a keyframe, as virtual points"),
    "auto": Entry("estimator.trackers.auto", "AutoTracker", "chooses one of these at the first frame"),
}
DEFAULT = "auto"  # for new runs and analyses
LEGACY = "marks"  # for a features dict without a `tracker` key


def tracker_class(name: str) -> type[Tracker]:
    """The class registered as `name`; an unknown name is a BadInput naming the known ones."""
    return lookup(TRACKERS, name, "tracker").load()


def tracker_help() -> str:
    """The --features help, from the table."""
    return help_text(TRACKERS)


def make_tracker(name: str, n_points: int | None = None, principal_point: tuple[float, float] | None = None,
                 model: str | MotionModel | None = None, **settings: Any) -> Tracker:
    """A fresh tracker; unknown names or settings, bad values -> ValueError; a model the tracker
    cannot support -> UnsupportedModel (a ValueError)."""
    return tracker_class(name)(n_points, principal_point, model, **settings)


def from_features(features: dict[str, Any], n_points: int | None = None,
                  principal_point: tuple[float, float] | None = None,
                  model: str | MotionModel | None = None) -> Tracker:
    """The tracker a `features` dict describes: {"tracker": NAME, **settings}; no name: marks."""
    settings = dict(features)
    name = settings.pop("tracker", LEGACY)
    return make_tracker(name, n_points, principal_point, model, **settings)


def list_settings(name: str) -> dict[str, Any]:
    """Every setting of a tracker with its default (auto: its own and every candidate's)."""
    return dict(tracker_class(name).DEFAULTS)
