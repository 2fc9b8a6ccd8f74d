"""The estimator contract (Estimate, Estimator) and the behaviour every estimator shares.

Shared behaviour, so the estimators cannot drift apart: settings are validated and coerced once
(CLI strings like `--set tau_p=0.05` included); frames without usable points give a flagged
estimate holding the last value; every value handed out is finite.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from estimator.flags import NO_FEATURES, TOO_FEW_POINTS
from estimator.models import MotionModel, get_model
from ground.errors import SettingError, UnknownSetting


@dataclass(frozen=True)
class Estimate:
    """Motion parameters at frame time t (s); flags from estimator.flags; seq is the frame's sequence number."""

    t: float
    params: dict[str, float]
    flags: tuple[str, ...]
    seq: int | None = None


@runtime_checkable
class Estimator(Protocol):
    """Turns a stream of per-frame points into parameter estimates of one motion model."""

    name: str
    model: MotionModel
    settings: dict  # every setting with its effective value, for the log

    def update(self, t: float, points: np.ndarray | None, seq: int | None = None) -> Estimate:
        """Consume one frame's points (N, 2) in image-plane px taken at time t (strictly increasing)."""
        ...

    def reset(self) -> None:
        """Forget everything, as if just constructed."""
        ...


MAX_MAGNITUDE = 1e9  # no numeric setting of any estimator or tracker is sane beyond this
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def _coerce(estimator: str, key: str, value: Any, default: Any) -> Any:
    kind = type(default)
    bad = ValueError(f"bad value {value!r} for setting '{key}' of {estimator}: expected {kind.__name__}")
    if kind is bool:
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
        if isinstance(value, str) and value.strip().lower() in _TRUE | _FALSE:
            return value.strip().lower() in _TRUE
        raise bad
    if isinstance(value, (bool, np.bool_)):
        raise bad
    try:
        number = float(value.strip()) if isinstance(value, str) else float(value)
    except (TypeError, ValueError):
        raise bad from None
    if not np.isfinite(number):
        raise SettingError(f"bad value {value!r} for setting '{key}' of {estimator}: expected a finite {kind.__name__}")
    if abs(number) >= MAX_MAGNITUDE:
        raise SettingError(f"setting '{key}' of {estimator} must be below {MAX_MAGNITUDE:g} in size, got {value!r}")
    if kind is int:
        if number != int(number):
            raise bad
        return int(number)
    return number


def canonical_names(estimator: str, given: dict[str, Any], aliases: dict[str, str]) -> dict[str, Any]:
    """given with each alias (e.g. smo's `gain` for M) replaced by the setting it names; an alias
    and its setting both given is refused, as one would silently win."""
    out: dict[str, Any] = {}
    given_as: dict[str, str] = {}
    for key, value in given.items():
        name = aliases.get(key, key)
        if name in out:
            raise SettingError(f"setting '{name}' of {estimator} given twice, as '{given_as[name]}' and as '{key}'")
        out[name], given_as[name] = value, key
    return out


def resolve_settings(estimator: str, defaults: dict[str, Any], given: dict[str, Any],
                     aliases: dict[str, str] | None = None) -> dict[str, Any]:
    """defaults overridden by given (aliases allowed), each coerced to its default's type; unknown
    keys refused."""
    aliases = aliases or {}
    out = dict(defaults)
    for key, value in canonical_names(estimator, given, aliases).items():
        if key not in defaults:
            others = {k: [a for a, n in aliases.items() if n == k] for k in defaults}
            known = [k + (f" (or {', '.join(others[k])})" if others[k] else "") for k in defaults]
            raise UnknownSetting(f"unknown setting '{key}' for {estimator} (known: {', '.join(known)})")
        out[key] = _coerce(estimator, key, value, defaults[key])
    return out


def require(ok: bool, estimator: str, key: str, rule: str, value: Any) -> None:
    if not ok:
        raise SettingError(f"setting '{key}' of {estimator} must be {rule}, got {value!r}")


def check_ranges(estimator: str, settings: dict[str, Any], ranges: dict[str, tuple[float, float]]) -> None:
    """Every setting named in ranges within its closed [low, high] (the caps that bound work)."""
    for key, (low, high) in ranges.items():
        if key in settings:
            require(low <= settings[key] <= high, estimator, key, f"in {low:g}..{high:g}", settings[key])


class BaseEstimator(ABC):
    """Input handling shared by all estimators; subclasses implement `_start` and `_step`.

    update(): points None, empty or with any NaN row -> NO_FEATURES; fewer than model.min_points
    -> TOO_FEW_POINTS; both hold the last output. The next usable frame restarts the internal
    state (`_start`) if the point count changed or, for estimators with `restart_after_gap`, if
    frames were missing; otherwise `_step` advances. `self._out` is the output.
    """

    name: str = ""
    DEFAULTS: dict[str, Any] = {}
    ALIASES: dict[str, str] = {}  # other names a setting answers to (`--set gain=20` for smo's M)
    RANGES: dict[str, tuple[float, float]] = {}  # caps on settings: work per frame stays bounded
    KNOB: tuple[str, tuple] | None = None  # the setting trading noise against lag, and values to sweep
    DERIVED: dict[str, str] = {}  # settings the rig derives from the motion: {setting: "gain" | "random_walk"}
    restart_after_gap = True

    def __init__(self, model: str | MotionModel, **settings: Any):
        self.model = get_model(model)
        self.settings = resolve_settings(self.name, self.DEFAULTS, settings, self.ALIASES)
        check_ranges(self.name, self.settings, self.RANGES)
        self._check_settings()
        self.reset()

    def _check_settings(self) -> None:
        """Subclasses refuse out-of-range settings here (ValueError naming setting and value)."""

    def reset(self) -> None:
        self._out = np.zeros(len(self.model.params))
        self._t_prev: float | None = None
        self._n_coords = 0
        self._gap = True

    def update(self, t: float, points: np.ndarray | None, seq: int | None = None) -> Estimate:
        t = float(t)
        if self._t_prev is not None and not t > self._t_prev:
            raise ValueError(f"{self.name}: frame time {t!r} does not follow the previous one {self._t_prev!r}")
        pts = None if points is None else np.asarray(points, dtype=float).reshape(-1, 2)
        if pts is None or len(pts) == 0 or not np.isfinite(pts).all():
            flags: tuple[str, ...] = (NO_FEATURES,)
            self._gap = True
        elif len(pts) < self.model.min_points:
            flags = (TOO_FEW_POINTS,)
            self._gap = True
        else:
            flat = pts.reshape(-1).copy()  # state may keep it: never alias the caller's buffer
            if flat.size != self._n_coords or (self._gap and self.restart_after_gap):
                flags = self._start(flat)
            else:
                flags = self._step(t - self._t_prev, flat)
            self._n_coords, self._gap, self._t_prev = flat.size, False, t
        return Estimate(t, dict(zip(self.model.params, self._out.tolist())), flags, seq)

    @abstractmethod
    def _start(self, flat: np.ndarray) -> tuple[str, ...]:
        """(Re)initialise from one frame's flat points (2N,); the output stays as held."""

    @abstractmethod
    def _step(self, dt: float, flat: np.ndarray) -> tuple[str, ...]:
        """Advance by dt > 0 to this frame's flat points; update self._out; return flags."""
