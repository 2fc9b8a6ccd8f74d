"""`--stage SPEC` / `--camera SPEC` -> a driver, by scheme, like pyserial's serial_for_url.

Stage: `sim`, `pi:/dev/ttyUSB0[?baud=115200&mode=wave]`, `pi:socket://HOST:PORT`, `ur:HOST`.
Camera: `sim`, `opencv:0`, `opencv:PATH_OR_URL`. Driver modules are imported only when chosen, so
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
        from drivers.sim.stage import SimStage
        _no_leftovers(options, spec)
        return SimStage(clock, seed=seed)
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
    from drivers.ur import URStage
    if not target:
        raise SpecError(f"--stage {spec!r}: give the robot's address, e.g. ur:192.168.1.10")
    frequency = _number(options, "frequency", 500.0, spec)
    _no_leftovers(options, spec)
    return URStage(target, clock, frequency=frequency)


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
    scheme, target, options = _split(spec, "camera", ("sim", "opencv"))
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
    from drivers.opencv_camera import OpenCVCamera
    if not target:
        raise SpecError(f"--camera {spec!r}: give a device index, file or URL, e.g. opencv:0")
    source: str | int = int(target) if target.isdigit() else target
    _no_leftovers(options, spec)
    return OpenCVCamera(source, clock, width=view.width, height=view.height, fps=view.fps)


def pose_source_for(stage: Stage) -> Callable[[], np.ndarray]:
    """Where the simulated camera sees the stage: the true pose of a simulated stage, else what the
    (possibly simulated) controller reports, so hardware-in-the-loop runs image the real motion."""
    true_pose = getattr(stage, "true_pose", None)
    if true_pose is not None:
        return true_pose
    return lambda: np.asarray(stage.actual().pose, dtype=float)
