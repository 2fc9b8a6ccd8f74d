"""`--stage SPEC` / `--camera SPEC` -> a driver, by scheme, like pyserial's serial_for_url.

Stage: `sim` (a NanoCube; `sim:ur` a UR-like planar carrier with yaw), `pi:/dev/ttyUSB0[?baud=115200&mode=wave]`, `pi:socket://HOST:PORT`, `ur:HOST`.
Camera: `sim`, `opencv:0`, `opencv:PATH_OR_URL`, `pylon[:SERIAL][?...]` (options: drivers.pylon_camera). Driver modules are imported only when chosen, so
a missing optional library only matters to the user who picks that driver.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable
from urllib.parse import parse_qsl

import numpy as np

from drivers.interfaces import Camera, Clock, Stage


class SpecError(ValueError):
    """A --stage/--camera spec that names no known driver or has bad options."""


def _split(spec: str, kind: str, known: tuple[str, ...]) -> tuple[str, str, dict[str, str]]:
    head, _, query = spec.partition("?")
    scheme, _, target = head.partition(":")
    if scheme not in known:
        raise SpecError(f"--{kind} {spec!r}: unknown driver {scheme!r} (known: {', '.join(known)})")
    return scheme, target, dict(parse_qsl(query))


def is_simulated(spec: str) -> bool:
    """True for `sim...` specs: in-process simulations that can share a virtual clock."""
    return spec.partition("?")[0].partition(":")[0] == "sim"


def _number(options: dict[str, str], key: str, default: float, spec: str) -> float:
    try:
        return float(options.pop(key, default))
    except ValueError:
        raise SpecError(f"{spec!r}: option {key}={options.get(key)!r} is not a number") from None


def _no_leftovers(options: dict[str, str], spec: str) -> None:
    if options:
        raise SpecError(f"{spec!r}: unknown option(s) {', '.join(sorted(options))}")


def open_stage(spec: str, clock: Clock, *, seed: int = 0) -> Stage:
    scheme, target, options = _split(spec, "stage", ("sim", "pi", "ur"))
    if scheme == "sim":
        from drivers.sim.stage import PRESETS, SimStage
        preset = target or "nanocube"
        if preset not in PRESETS:
            raise SpecError(f"--stage {spec!r}: unknown simulated stage {preset!r} (known: {', '.join(PRESETS)})")
        _no_leftovers(options, spec)
        return SimStage(clock, PRESETS[preset], seed=seed, model=f"simulated {preset}")
    if scheme == "pi":
        from drivers.pi_gcs import PIStage
        if not target:
            raise SpecError(f"--stage {spec!r}: give a port, e.g. pi:/dev/ttyUSB0 or pi:socket://127.0.0.1:50000")
        baud = int(_number(options, "baud", 115200, spec))
        rate = _number(options, "rate", 100.0, spec)
        mode = options.pop("mode", "stream")
        if mode not in ("stream", "wave"):
            raise SpecError(f"{spec!r}: mode must be stream or wave, not {mode!r}")
        _no_leftovers(options, spec)
        return PIStage(target, clock, mode=mode, rate_hz=rate, baud=baud)
    from drivers.isolated import IsolatedStage
    if not target:
        raise SpecError(f"--stage {spec!r}: give the robot's address, e.g. ur:192.168.1.10")
    frequency = _number(options, "frequency", 500.0, spec)
    _no_leftovers(options, spec)
    # ur_rtde can crash its process when the link drops: run it in a child (drivers/isolated.py)
    return IsolatedStage(f"ur:{target}", clock, "drivers.ur", "URStage", target, frequency=frequency)


@dataclass(frozen=True)
class SceneView:
    """What a simulated camera needs to know of the scene: the calibration and the marks."""

    stage_to_image: np.ndarray
    principal_point: tuple[float, float]
    markers: np.ndarray
    width: int
    height: int
    fps: float
    marker_radius: float = 6.0


def open_camera(spec: str, clock: Clock, stage: Stage, view: SceneView, *, seed: int = 0) -> Camera:
    scheme, target, options = _split(spec, "camera", ("sim", "opencv", "pylon"))
    if scheme == "sim":
        from drivers.sim.camera import SimCamera, SimCameraSettings
        settings = SimCameraSettings(
            width=view.width, height=view.height, fps=view.fps, marker_radius=view.marker_radius,
            drop_probability=_number(options, "drop", 0.0, spec),
            timestamp_jitter=_number(options, "jitter", 0.0, spec),
            noise_sigma=_number(options, "noise", SimCameraSettings.noise_sigma, spec))
        _no_leftovers(options, spec)
        return SimCamera(clock, pose_source_for(stage), view.stage_to_image, view.principal_point,
                         view.markers, settings, seed=seed)
    if scheme == "pylon":
        from drivers.pylon_camera import PylonCamera
        return PylonCamera.from_spec(target, options, clock, width=view.width, height=view.height, fps=view.fps)
    from drivers.opencv_camera import OpenCVCamera
    if not target:
        raise SpecError(f"--camera {spec!r}: give a device index, file or URL, e.g. opencv:0")
    source: str | int = int(target) if target.isdigit() else target
    _no_leftovers(options, spec)
    return OpenCVCamera(source, clock, width=view.width, height=view.height, fps=view.fps)


def pose_source_for(stage: Stage) -> Callable[[float], np.ndarray]:
    """Where the simulated camera sees the stage at exposure time t: the true pose of a simulated
    stage, else what the (possibly simulated) controller reports, so hardware-in-the-loop runs image
    the real motion."""
    true_pose = getattr(stage, "true_pose", None)
    if true_pose is not None:
        return true_pose
    return ReportedPose(stage)


class ReportedPose:
    """The controller's latest reported pose, carried forward to the exposure time.

    A report is a few ms old when it arrives (RTDE streams at 500 Hz; a POS? reply takes a round
    trip), and at 16 px/s a 10 ms error is a 5 px/s velocity error at 30 fps. The velocity between
    the last two reports extrapolates it, for at most MAX_EXTRAPOLATION s.
    """

    MAX_EXTRAPOLATION = 0.05

    def __init__(self, stage: Stage):
        self.stage = stage
        self._previous = None
        self._latest = None

    def __call__(self, t: float) -> np.ndarray:
        sample = self.stage.actual()
        if self._latest is None or sample.t > self._latest.t:
            self._previous, self._latest = self._latest, sample
        latest = np.asarray(self._latest.pose, dtype=float)
        if self._previous is None:
            return latest
        span = self._latest.t - self._previous.t
        ahead = min(max(t - self._latest.t, 0.0), self.MAX_EXTRAPOLATION)
        if not 0 < span <= 0.1:
            return latest
        velocity = (latest - np.asarray(self._previous.pose, dtype=float)) / span
        return latest + velocity * ahead
