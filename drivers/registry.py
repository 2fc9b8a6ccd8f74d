"""`--stage SPEC` / `--camera SPEC` -> a driver, by scheme, like pyserial's serial_for_url.

A spec is `SCHEME[:TARGET][?KEY=VALUE&...]`. The tables below map a scheme to the module and class
that implement it (ground.registry.Entry rows, `help` the spec's form, `extra` whether it is
simulated); the registry only splits the spec, and the class's `from_spec` classmethod
parses its own target and options (drivers.spec.SpecOptions rejects unknown ones). Adding a driver
is one module plus one row here; the `--stage`/`--camera` help is generated from the rows.

Stage:  `Class.from_spec(target, options, clock, *, seed)` -> a drivers.interfaces.Stage.
Camera: `Class.from_spec(target, options, clock, *, width, height, fps, stage, view, seed)` ->
        a drivers.interfaces.Camera; width/height/fps are the protocol's capture, stage and view
        what a simulated camera images. A camera takes the keywords it uses and ignores the rest.

Driver modules are imported only when chosen, so a missing optional library (ur_rtde, pypylon,
OpenCV) only matters to the user who picks that driver.
"""
from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import parse_qsl

import numpy as np

from drivers.interfaces import Camera, Clock, Stage
from drivers.spec import SpecError
from ground.registry import Entry

__all__ = ["Entry", "STAGES", "CAMERAS", "SpecError", "SceneView", "open_stage", "open_camera", "is_simulated",
           "stage_help", "camera_help"]


STAGES: dict[str, Entry] = {
    "sim": Entry("drivers.sim.stage", "SimStage", "sim | sim:ur", {"simulated": True}),
    "pi": Entry("drivers.pi_gcs.stage", "PIStage",
                 "pi:/dev/ttyUSB0[?baud=115200&rate=100&mode=stream|wave] | pi:socket://HOST:PORT"),
    # ur_rtde can crash its process when the link drops: from_spec runs the driver in a child
    "ur": Entry("drivers.ur.stage", "URStage", "ur:HOST[?frequency=500]"),
}

CAMERAS: dict[str, Entry] = {
    "sim": Entry("drivers.sim.camera", "SimCamera", "sim[?drop=P&jitter=S&noise=G&trigger=off|stage]",
                 {"simulated": True}),
    "opencv": Entry("drivers.opencv_camera", "OpenCVCamera", "opencv:INDEX | opencv:PATH_OR_URL"),
    "pylon": Entry("drivers.pylon_camera", "PylonCamera",
                    "pylon[:SERIAL][?exposure_us=..&gain=..&roi=X,Y,W,H&fps=..&pixel=..&trigger=..&line=N&buffer=S]"),
}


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
    scene: str = "marks"  # what a simulated camera images (drivers.sim.scenes)


def _split(spec: str, kind: str, table: dict[str, Entry]) -> tuple[Entry, str, dict[str, str]]:
    head, _, query = spec.partition("?")
    scheme, _, target = head.partition(":")
    if scheme not in table:
        raise SpecError(f"--{kind} {spec!r}: unknown driver {scheme!r} (known: {', '.join(table)})")
    return table[scheme], target, dict(parse_qsl(query, keep_blank_values=True))


def is_simulated(spec: str) -> bool:
    """True for specs of in-process simulations (`sim...`), which can share a virtual clock."""
    row = STAGES.get(_scheme(spec)) or CAMERAS.get(_scheme(spec))
    return row is not None and bool(row.extra.get("simulated"))


def _scheme(spec: str) -> str:
    return spec.partition("?")[0].partition(":")[0]


def open_stage(spec: str, clock: Clock, *, seed: int = 0) -> Stage:
    driver, target, options = _split(spec, "stage", STAGES)
    return driver.load().from_spec(target, options, clock, seed=seed)


def open_camera(spec: str, clock: Clock, stage: Stage, view: SceneView, *, seed: int = 0) -> Camera:
    driver, target, options = _split(spec, "camera", CAMERAS)
    return driver.load().from_spec(target, options, clock, width=view.width, height=view.height, fps=view.fps,
                                   stage=stage, view=view, seed=seed)


def stage_help() -> str:
    """The --stage forms, one per table row."""
    return " | ".join(row.help for row in STAGES.values())


def camera_help() -> str:
    """The --camera forms, one per table row."""
    return " | ".join(row.help for row in CAMERAS.values())
