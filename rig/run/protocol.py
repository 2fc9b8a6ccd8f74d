"""Experiment descriptions and the loader for protocol scripts.

A protocol script is a Python file defining `PROTOCOL = Protocol(...)`: it says *what* to run
(profile, start pose, capture, estimator); the runner decides *how*, and the hardware is picked on
the command line. Loading reports any fault as one ProtocolError line naming file, line and cause.
"""
from __future__ import annotations

import hashlib
import math
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ground.errors import BadInput
from rig.core.calibration import Calibration
from rig.core.pinhole import WORKING_DISTANCE
from rig.run.profiles import Profile, Segment
from rig.run.protocol_caps import check_bounds
from rig.run.script import ScriptExit, run_script


class ProtocolError(BadInput):
    """A protocol file or field is invalid; the message names which and why."""


@dataclass(frozen=True)
class Capture:
    """What the camera records and how it sees the stage.

    markers: positions of the tracked marks on the moving plate relative to the stage's reference
    point, in m (the simulated camera draws them; the feature extractor tracks that many).
    scale / look_at / rotation: the view, i.e. the calibration (px per m; the stage point imaged at
    the principal point). working_distance: m from the camera to the sample plane, the nominal
    distance at which the logs' pinhole camera reproduces the view (rig.core.pinhole); it moves
    the camera drawn in 3D, never the image. marker_radius_px: the marks' size on screen.
    features: the tracker and its settings, {"tracker": "auto" | "marks" | "tip" | "texture", ...}
    (estimator.trackers; no tracker named: auto). scene: what the simulated camera images
    (drivers.sim.scenes: "marks", "tip" with its apex at the first mark, "texture").
    """

    width: int = 320
    height: int = 240
    fps: float = 30.0
    markers: tuple[tuple[float, float], ...] = ((0.0, 0.0),)
    scale: float = 2.0e6
    look_at: tuple[float, float] = (50e-6, 50e-6)
    rotation: float = 0.0
    working_distance: float = WORKING_DISTANCE
    marker_radius_px: float = 6.0
    features: dict = field(default_factory=dict)  # {"tracker": NAME, **its settings}
    scene: str = "marks"

    def calibration(self) -> Calibration:
        return Calibration.from_view(self.scale, self.look_at, rotation=self.rotation,
                                     principal_point=((self.width - 1) / 2.0, (self.height - 1) / 2.0))


@dataclass(frozen=True)
class EstimatorSpec:
    """Which estimator and motion model, with settings (unset ones take the estimator's defaults);
    features: the tracker, as Capture.features (either place; here wins)."""

    name: str = "smo"
    model: str = "translation"
    settings: dict = field(default_factory=dict)
    features: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Protocol:
    name: str
    profile: Profile
    start: tuple[float, ...]
    capture: Capture = Capture()
    estimator: EstimatorSpec = EstimatorSpec()
    description: str = ""
    settle: float = 0.5  # s to hold still at the start before the profile begins
    transient: float = 0.5  # s after each segment change left out of the accuracy metrics

    def trajectory(self):
        return self.profile.from_start(self.start)


@dataclass(frozen=True)
class LoadedProtocol:
    protocol: Protocol
    path: Path
    source: str
    params: dict = field(default_factory=dict)  # the values of the script's PARAMS this run uses

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.source.encode()).hexdigest()


def load_protocol(path: str | Path, params: dict | None = None) -> LoadedProtocol:
    """Execute a protocol script and validate its PROTOCOL; every failure is a ProtocolError.

    A script declaring PARAMS and `def protocol(**params)` (rig.run.params) is built from its
    defaults with `params` in their place; given params without that declaration is an error."""
    return build_protocol(load_script(path), params)


@dataclass(frozen=True)
class ProtocolScript:
    """A protocol script read and executed once, to build any number of runs from (a campaign)."""

    path: Path
    source: str
    namespace: dict[str, Any]

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.source.encode()).hexdigest()


def read_source(path: str | Path) -> str:
    """A protocol script's text; a missing or unreadable one is a ProtocolError."""
    path = Path(path)
    if not path.is_file():
        raise ProtocolError(f"{path}: no such protocol file")
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"{path}: cannot read: {exc}") from None


def source_sha256(source: str) -> str:
    """The hash a log and a campaign record of a script's text."""
    return hashlib.sha256(source.encode()).hexdigest()


def load_script(path: str | Path, source: str | None = None) -> ProtocolScript:
    """Execute the script once (`source`: its text, already read and checked, e.g. hashed by a
    campaign's resume before a line runs); a failure is a ProtocolError naming its line."""
    path = Path(path)
    source = read_source(path) if source is None else source
    try:
        code = compile(source, str(path), "exec")
    except SyntaxError as exc:
        raise ProtocolError(f"{path}:{exc.lineno}: syntax error: {exc.msg}") from None
    namespace: dict[str, Any] = {"__file__": str(path), "__name__": "rig_protocol"}
    try:
        run_script(code, namespace)  # sys.exit() or KeyboardInterrupt of its own: ScriptExit
    except Exception as exc:  # the script's own fault: name its line
        frames = [f for f in traceback.extract_tb(exc.__traceback__) if f.filename == str(path)]
        where = f"{path}:{frames[-1].lineno}" if frames else str(path)
        what = "" if isinstance(exc, ScriptExit) else f"{type(exc).__name__}: "
        raise ProtocolError(f"{where}: {what}{exc}") from None
    return ProtocolScript(path, source, namespace)


def build_protocol(script: ProtocolScript, params: dict | None = None) -> LoadedProtocol:
    """The script's PROTOCOL, built with `params` if it declares PARAMS, validated."""
    path = script.path
    protocol, values = _with_params(script.namespace, path, params)
    if protocol is None:
        raise ProtocolError(f"{path}: defines no PROTOCOL (expected PROTOCOL = Protocol(...))")
    if not isinstance(protocol, Protocol):
        raise ProtocolError(f"{path}: PROTOCOL is a {type(protocol).__name__}, not a rig Protocol")
    validate(protocol, path)
    return LoadedProtocol(protocol, path, script.source, values)


def _with_params(namespace: dict[str, Any], path: Path, given: dict | None) -> tuple[Any, dict]:
    """(the PROTOCOL to run, the parameter values it was built with)."""
    from rig.run.params import ParamError, declared, merge

    try:
        defaults = declared(namespace)
        build = namespace.get("protocol")
        if defaults is None or not callable(build):
            if given:
                raise ParamError("declares no PARAMS with a `def protocol(**params)` to build from them")
            return namespace.get("PROTOCOL"), dict(defaults or {})
        values = merge(defaults, given)
    except ParamError as exc:
        raise ProtocolError(f"{path}: {exc}") from None
    if not given and namespace.get("PROTOCOL") is not None:
        return namespace["PROTOCOL"], values
    try:
        return build(**values), values
    except Exception as exc:  # the script's own fault: name its line
        frames = [f for f in traceback.extract_tb(exc.__traceback__) if f.filename == str(path)]
        where = f"{path}:{frames[-1].lineno}" if frames else str(path)
        raise ProtocolError(f"{where}: protocol({', '.join(f'{k}={v!r}' for k, v in values.items())}): "
                            f"{type(exc).__name__}: {exc}") from None


def validate(protocol: Protocol, where: str | Path = "protocol") -> None:
    """Field-level checks that do not need the hardware (limits are checked by rig.run.stage_limits)."""
    def bad(field_name: str, value: object, why: str) -> ProtocolError:
        return ProtocolError(f"{where}: {field_name}={value!r}: {why}")

    if isinstance(protocol.profile, Segment):
        object.__setattr__(protocol, "profile", protocol.profile.as_profile())
    if not isinstance(protocol.profile, Profile):
        raise bad("profile", type(protocol.profile).__name__, "must be built from rig.run.profiles")
    check_bounds(protocol, bad)
    start = np.asarray(protocol.start, dtype=float)
    if start.ndim != 1 or not 2 <= start.size <= 4 or not np.all(np.isfinite(start)):
        raise bad("start", protocol.start, "must be 2 to 4 finite numbers [x, y, z, yaw] in m/rad")
    cap = protocol.capture
    if not (isinstance(cap.width, int) and isinstance(cap.height, int) and 16 <= cap.width <= 8192
            and 16 <= cap.height <= 8192):
        raise bad("capture.width/height", (cap.width, cap.height), "must be whole pixels in 16..8192")
    if not (math.isfinite(cap.fps) and 0 < cap.fps <= 10000):
        raise bad("capture.fps", cap.fps, "must be in (0, 10000]")
    if not cap.markers or any(len(m) != 2 for m in cap.markers):
        raise bad("capture.markers", cap.markers, "must be one or more (x, y) offsets in m")
    if not cap.scale > 0:
        raise bad("capture.scale", cap.scale, "must be positive px per m")
    from drivers.sim.scenes import SCENES  # (the names only; rendering is the simulated camera's)

    if cap.scene not in SCENES:
        raise bad("capture.scene", cap.scene, f"unknown scene (known: {', '.join(SCENES)})")
    for where_, features in (("capture.features", cap.features), ("estimator.features", protocol.estimator.features)):
        if not isinstance(features, dict):
            raise bad(where_, features, 'must be a dict, e.g. {"tracker": "tip"}')
    if protocol.settle < 0 or protocol.transient < 0:
        raise bad("settle/transient", (protocol.settle, protocol.transient), "must be >= 0 s")


def marker_offsets(capture: Capture) -> np.ndarray:
    return np.asarray(capture.markers, dtype=float).reshape(-1, 2)


def as_start_pose(start: Sequence[float]) -> np.ndarray:
    s = np.asarray(start, dtype=float)
    return np.concatenate([s, np.zeros(4 - s.size)])
