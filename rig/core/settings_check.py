"""One set of rules for estimator and feature settings, wherever they come from: a protocol, the
command line (--set, --markers) or a log's `estimator` metadata. The objects' own constructors
hold the rules (finite numbers, caps that bound the work per frame); this builds both once,
cheaply, before any frame is read, so a hostile value is refused at once and named."""
from __future__ import annotations

from ground.errors import SettingError
from rig.core.estimator_config import EstimatorConfig, build_estimator, build_extractor


def check_config(config: EstimatorConfig, n_markers: int, overrides: dict | None = None) -> None:
    """SettingError naming the first setting the estimator or the feature extractor refuses."""
    if not isinstance(config.settings, dict) or not isinstance(config.features, dict):
        raise SettingError("estimator settings and features must be objects of KEY: VALUE")
    try:
        build_estimator(config, overrides)
    except TypeError as exc:  # e.g. a setting name that is not text
        raise SettingError(f"estimator {config.name}: {exc}") from exc
    try:
        build_extractor(config, n_markers, (0.0, 0.0))
    except TypeError as exc:  # an unknown feature setting
        raise SettingError(f"feature settings: {exc}") from exc
