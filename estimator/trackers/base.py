"""The tracker contract and what every tracker shares: settings, grey frames, image-plane output,
per-frame state, and the check that a motion model can be estimated from the track.

Output contract (as estimator.features.FeatureExtractor.extract): points (n, 2) in image-plane px,
x = col - cx, y = cy - row (y up), origin at the principal point (default the image centre),
NaN rows for points not tracked this frame; `state` says why (estimator.trackers.state).
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import cv2
import numpy as np

from ground.errors import SettingError, UnknownSetting
from estimator.base import resolve_settings
from estimator.models import MODELS, MotionModel, get_model
from estimator.trackers import warps
from estimator.trackers.state import StatusKeeper, TrackState, UnsupportedModel


MAX_POINTS = 64  # points a tracker gives a frame (each costs work every frame)


def as_gray(image: np.ndarray) -> np.ndarray:
    """uint8 HxW (as is) or HxWx3 RGB (converted) -> uint8 HxW; anything else is refused."""
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise ValueError(f"image must be uint8 HxW or HxWx3, got {img.dtype} {img.shape}")
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img


def to_plane(pixels: np.ndarray, shape: tuple[int, int],
             principal_point: tuple[float, float] | None) -> np.ndarray:
    """Pixel (col, row) rows -> image-plane (x, y up); NaN rows stay NaN."""
    h, w = shape
    cx, cy = principal_point or ((w - 1) / 2.0, (h - 1) / 2.0)
    px = np.asarray(pixels, dtype=float).reshape(-1, 2)
    return np.stack([px[:, 0] - cx, cy - px[:, 1]], axis=1)


def ring_points(shape: tuple[int, int], principal_point: tuple[float, float] | None, n: int,
                spread: float) -> np.ndarray:
    """Pixel (col, row) of n virtual points on a ring about the principal point, `spread` of the
    image size out (the 4-point default: the corners of a box), for trackers whose points are
    carried by a warp rather than found."""
    h, w = shape
    cx, cy = principal_point or ((w - 1) / 2.0, (h - 1) / 2.0)
    ang = math.pi / 4 + 2 * math.pi * np.arange(n) / n
    r = spread * math.sqrt(2)
    return np.stack([cx + r * w * np.cos(ang), cy - r * h * np.sin(ang)], axis=1)


def resolve(tracker: str, defaults: dict[str, Any], given: dict[str, Any],
            choices: dict[str, tuple[str, ...]]) -> dict[str, Any]:
    """Settings with the estimators' rules (unknown keys refused, CLI strings coerced to the
    default's type); string settings must be one of their choices."""
    for key in given:
        if key not in defaults:
            raise UnknownSetting(f"unknown setting '{key}' for {tracker} (known: {', '.join(defaults)})")
    out = resolve_settings(tracker, {k: v for k, v in defaults.items() if k not in choices},
                           {k: v for k, v in given.items() if k not in choices})
    for key, allowed in choices.items():
        value = given.get(key, defaults[key])
        if not isinstance(value, str) or value.strip() not in allowed:
            raise SettingError(f"bad value {value!r} for setting '{key}' of {tracker}: expected one of "
                             f"{', '.join(allowed)}")
        out[key] = value.strip()
    return {k: out[k] for k in defaults}


def need(ok: bool, tracker: str, key: str, rule: str, value: Any) -> None:
    """Refuse an out-of-range setting, naming it (the estimators' wording)."""
    if not ok:
        raise SettingError(f"setting '{key}' of {tracker} must be {rule}, got {value!r}")


class Tracker(ABC):
    """A stateful tracker for one camera stream; subclasses implement `_track` and `capacity`."""

    name: str = ""
    DEFAULTS: dict[str, Any] = {}
    CHOICES: dict[str, tuple[str, ...]] = {}

    def __init__(self, n_points: int | None = None, principal_point: tuple[float, float] | None = None,
                 model: str | MotionModel | None = None, **settings: Any):
        self.settings = resolve(self.name, self.DEFAULTS, settings, self.CHOICES)
        self._check_settings()
        self.n_points = self._n_points(n_points)
        self.principal_point = (None if principal_point is None
                                else (float(principal_point[0]), float(principal_point[1])))
        self.model = None if model is None else get_model(model)
        if self.model is not None:
            self.check_model(self.model)
        self._status = StatusKeeper()
        self.state = TrackState(self.name, "lost", 0, self.n_points, reason="no frame yet")
        self.reset()

    # -- what subclasses provide -----------------------------------------------------------------
    def _check_settings(self) -> None:
        """Refuse out-of-range settings (ValueError naming setting and value)."""

    def _n_points(self, asked: int | None) -> int:
        """Rows the tracker outputs (marks: as many as asked; others: their own number)."""
        if asked is not None and (int(asked) != asked or not 1 <= asked <= MAX_POINTS):
            raise SettingError(f"{self.name}: n_points must be a whole number in 1..{MAX_POINTS}, got {asked!r}")
        return 1 if asked is None else int(asked)

    @abstractmethod
    def capacity(self) -> dict[str, int]:
        """Models the track can support -> the points it gives them (each needs model.min_points)."""

    @abstractmethod
    def _track(self, gray: np.ndarray) -> tuple[np.ndarray, TrackState]:
        """Pixel (col, row) rows (n_points, 2), NaN where not tracked, and the frame's state."""

    def _reset(self) -> None:
        """Forget the target (subclass state)."""

    # -- shared ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: the next frame finds the target afresh."""
        self._status.reset()
        self._reset()

    def supported_models(self) -> tuple[str, ...]:
        return tuple(m for m, n in self.capacity().items() if m in MODELS and n >= MODELS[m].min_points)

    def check_model(self, model: str | MotionModel) -> None:
        """UnsupportedModel unless this track can give `model` the points it needs."""
        m = get_model(model)
        cap = self.capacity()
        if m.name not in cap:
            raise UnsupportedModel(f"tracker '{self.name}' cannot support the {m.name} model "
                                   f"(it supports: {', '.join(self.supported_models()) or 'none'})")
        if cap[m.name] < m.min_points:
            raise UnsupportedModel(f"model '{m.name}' needs at least {m.min_points} points, tracker "
                                   f"'{self.name}' gives {cap[m.name]}")

    def extract(self, image: np.ndarray) -> np.ndarray:
        """Points (n_points, 2) in image-plane px (y up) for one uint8 frame; sets self.state."""
        gray = as_gray(image)
        pixels, self.state = self._track(gray)
        return to_plane(pixels, gray.shape, self.principal_point)

    def _state(self, pixels: np.ndarray, **info: Any) -> TrackState:
        """The status keeper's verdict for these output rows."""
        points = int(np.isfinite(pixels).all(axis=1).sum())
        return self._status.next(self.name, points, len(pixels), **info)


class WarpedPoints:
    """For trackers whose output is `points` virtual points (settings `points`, `spread`) fixed
    in the first frame and carried by a warp of the freedom `warp` (texture, dense)."""

    settings: dict[str, Any]
    n_points: int
    principal_point: tuple[float, float] | None
    model: MotionModel | None

    @property
    def kind(self) -> str:
        """The warp: `warp`, or for auto the one with the model's freedom (similarity without a model)."""
        w = self.settings["warp"]
        if w != "auto":
            return w
        by_model = {"translation": "translation", "rotation": "euclidean", "rigid": "euclidean", "affine": "affine"}
        return by_model.get(self.model.name, "affine") if self.model is not None else "similarity"

    def capacity(self) -> dict[str, int]:
        return {m: self.n_points for m in warps.MODELS[self.kind]}

    def _n_points(self, asked: int | None) -> int:
        n = int(self.settings["points"])
        if asked is not None and asked != n:
            raise SettingError(f"{getattr(self, 'name', '')}: gives `points` virtual points ({n}), {asked} asked for "
                             f"(set points={asked})")
        return n

    def _virtual(self, shape: tuple[int, int]) -> np.ndarray:
        return ring_points(shape, self.principal_point, self.n_points, self.settings["spread"])

    def virtual_points(self, shape: tuple[int, int]) -> np.ndarray:
        """The virtual points in image-plane px (y up, about the principal point) as defined on a
        first frame of `shape` (what the estimator gets before any motion)."""
        return to_plane(self._virtual(shape), shape, self.principal_point)
