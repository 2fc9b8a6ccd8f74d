"""Build the feature extractor and estimator a protocol (or a logged run) asks for.

The one place that turns settings into estimator objects, so `rig run` and `rig analyze` cannot
drift apart: analyze starts from the settings a run logged and applies overrides on top.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ground.errors import BadInput
from estimator.models import get_model
from estimator.registry import canonical_settings, derived_settings, list_settings, make_estimator
from rig.core.calibration import Calibration
from rig.core.expected import expected_params, max_image_speed
from rig.core.tracking import build_tracker

GAIN_MARGIN = 1.5  # a switching gain must exceed the fastest mark's image speed, with margin
# Rig defaults where the estimator's own (thesis) default suits a simulation, not a lab camera:
# feeding the interpolator a ramp between frames keeps a dropped frame from kicking the observer
# (docs/findings.md).
RIG_DEFAULTS = {"ramp": True}


@dataclass(frozen=True)
class EstimatorConfig:
    """Everything needed to rebuild the estimation chain; logged as the `estimator` metadata."""

    name: str
    model: str
    settings: dict
    features: dict

    def as_dict(self) -> dict:
        return {"name": self.name, "model": self.model, "settings": self.settings, "features": self.features}

    @classmethod
    def from_dict(cls, d: dict) -> "EstimatorConfig":
        return cls(d["name"], d["model"], dict(d.get("settings", {})), dict(d.get("features", {})))


MAX_DERIVED_FRAMES = 100_000  # frames sampled to derive settings from a profile (a long one: fewer)
Q_FLOOR = 1e-4  # smallest derived Kalman random-walk intensity: a motionless profile still adapts


def random_walk_intensity(expected: np.ndarray, t: np.ndarray) -> float:
    """The Kalman filter's q for a motion: the expected parameters' quadratic variation per second,
    sum (delta theta)^2 / duration over the frames, the largest over the parameters.

    That is the maximum-likelihood intensity of a random walk with the same path, so the filter
    expects the parameters to change as much as the profile makes them change (docs/findings.md)."""
    rows = np.all(np.isfinite(expected), axis=1)
    if rows.sum() < 2:
        return Q_FLOOR
    e, t = expected[rows], t[rows]
    variation = np.sum(np.diff(e, axis=0) ** 2, axis=0) / max(float(t[-1] - t[0]), 1e-9)
    return max(Q_FLOOR, round(float(np.max(variation)), 6))


def fill_from_expected(name: str, settings: dict, expected: np.ndarray | None, t: np.ndarray) -> dict:
    """Settings that follow from the expected motion (random-walk intensities), where the user or
    the log gave none."""
    if expected is None:
        return settings
    missing = [k for k, kind in derived_settings(name).items() if kind == "random_walk" and k not in settings]
    return {**settings, **{k: random_walk_intensity(expected, t) for k in missing}}


def fill_gain(name: str, settings: dict, speed: float) -> dict:
    """Switching gains for marks moving up to `speed` px/s: GAIN_MARGIN x that, at least the default."""
    defaults = list_settings(name)
    missing = [k for k, kind in derived_settings(name).items() if kind == "gain" and k not in settings]
    return {**settings, **{k: max(float(defaults[k]), round(GAIN_MARGIN * speed, 3)) for k in missing}}


def derive_settings(name: str, model: str, settings: dict, trajectory, markers: np.ndarray,
                    calibration: Calibration, fps: float = 30.0, tracked: np.ndarray | None = None) -> dict:
    """Validate the protocol's settings and fill the ones that depend on the motion (the SMO gain M,
    the Kalman filter's q) and the rig's defaults; the result is logged, so `rig analyze` repeats
    it exactly. `tracked`: plate offsets (m) of points the tracker gives beyond the marks
    (texture's virtual points), whose speed the gain must cover too."""
    motion_model = get_model(model)  # unknown model -> ValueError naming the known ones
    if len(markers) < motion_model.min_points:
        raise BadInput(f"model {model!r} needs at least {motion_model.min_points} marks, the capture has "
                         f"{len(markers)} (capture.markers)")
    derived = derived_settings(name)  # unknown estimator -> ValueError
    out = {**rig_defaults(name), **canonical_settings(name, settings)}  # `gain` -> M
    if "gain" in derived.values():
        points = markers if tracked is None or not len(tracked) else np.vstack([markers, tracked])
        out = fill_gain(name, out, max_image_speed(trajectory, points, calibration))
    if "random_walk" in derived.values():
        # the frames of the run, or for a long profile an even subset (the work stays bounded)
        frames = np.arange(0.0, trajectory.duration, max(1.0 / fps, trajectory.duration / MAX_DERIVED_FRAMES))
        out = fill_from_expected(name, out, expected_params(motion_model, trajectory, frames, markers, calibration),
                                 frames)
    make_estimator(name, model, **out)  # unknown or malformed setting -> ValueError, before any motion
    return out


def rig_defaults(name: str) -> dict:
    """The rig's defaults that apply to estimator `name` (those it has a setting for)."""
    defaults = list_settings(name)
    return {k: v for k, v in RIG_DEFAULTS.items() if k in defaults}


def build_estimator(config: EstimatorConfig, overrides: dict | None = None):
    """The estimator object; overrides (e.g. from --set) win over the config's settings."""
    settings = {**config.settings, **canonical_settings(config.name, overrides or {})}
    return make_estimator(config.name, config.model, **settings)


def build_extractor(config: EstimatorConfig, n_markers: int, principal_point: tuple[float, float]):
    """The tracker config.features names (estimator.trackers; none named: marks, as old logs
    mean), checked against the model: a model the tracker cannot support is an UnsupportedModel
    (a ValueError) here, or for `auto` when it has chosen."""
    return build_tracker(config.features, n_markers, principal_point, config.model)
