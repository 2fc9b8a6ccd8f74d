"""A simulated microscope camera: dark marks on a bright field, imaged where the stage really is.

Each frame asks `pose_source(t)` for the stage pose at exposure time t (the simulated stage's true
pose, or what a simulated controller reports), maps the marks through a known stage->image calibration,
and renders them with anti-aliased edges, optical blur, sensor noise and 8-bit quantisation.
Dropped frames and timestamp jitter can be switched on to exercise the estimator's timing.
`settings.scene` images a micrometer tip or a textured sample instead (drivers.sim.scenes).
With trigger=stage the camera exposes at the edges of the stage's trigger output instead of its
own clock (drivers.trigger): each frame renders the pose at its edge time and carries that time.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Callable

import cv2
import numpy as np

from drivers.interfaces import CameraError, Clock, Frame
from drivers.sim.optics import NoisePool
from drivers.sim.reported_pose import ReportedPose, pose_source_for
from drivers.spec import SpecError, SpecOptions
from drivers.sim.scenes import make_scene
from drivers.trigger import TriggerSchedule


@dataclass(frozen=True)
class SimCameraSettings:
    width: int = 320
    height: int = 240
    fps: float = 30.0
    background: float = 215.0  # grey level of the bright field
    marker_level: float = 40.0  # grey level of a mark's core
    marker_radius: float = 6.0  # px
    blur_sigma: float = 1.2  # px, optical blur
    noise_sigma: float = 2.0  # grey levels, sensor noise (1 sigma)
    vignetting: float = 0.08  # relative fall-off of brightness towards the corners
    drop_probability: float = 0.0  # chance that a frame is lost (its seq number is skipped)
    timestamp_jitter: float = 0.0  # s, 1 sigma error of the reported timestamps
    scene: str = "marks"  # what is imaged: "marks" (below), "tip", "texture" (drivers.sim.scenes)
    stall: float = 0.0  # s: once, the camera pauses this long and goes on numbering (a stall the counter hides)
    stall_at: float = 1.0  # s after open() when that stall starts


MAX_JITTER = 0.25  # of the frame interval: the stamp error a sim camera may be given (1 sigma)


class SimCamera:
    """Implements drivers.interfaces.Camera by rendering the scene at each exposure time."""

    @classmethod
    def from_spec(cls, target: str, options: dict[str, str], clock: Clock, *, stage, view, seed: int = 0,
                  **_) -> "SimCamera":
        """`sim[?drop=P&jitter=S&noise=G&stall=S&stall_at=T&trigger=off|stage]`: the protocol's view
        (drivers.registry.SceneView) of the marks on `stage`, imaging its scene; drop: probability a
        frame is lost, jitter: stamp error (s, 1 sigma), noise: sensor noise (grey levels), stall:
        one pause of S s starting T s after the camera opens (frame numbers go on without a gap);
        trigger=stage: expose on the stage's trigger output (a stage with arm_trigger: pi:..., ur:...)."""
        if target:
            raise SpecError(f"sim camera: takes no target, got {target!r}")
        read = SpecOptions(options, "sim camera")
        drop, jitter = read.number("drop", 0.0), read.number("jitter", 0.0)
        noise = read.number("noise", SimCameraSettings.noise_sigma)
        stall, stall_at = read.number("stall", 0.0), read.number("stall_at", SimCameraSettings.stall_at)
        triggered = read.choice("trigger", ("off", "stage")) == "stage"
        read.done()
        if stall < 0 or stall_at < 0:
            raise SpecError(f"sim camera: stall and stall_at must be >= 0 s, got {stall}, {stall_at}")
        if not 0 <= drop < 1:  # drop=1 would never deliver a frame
            raise SpecError(f"sim camera: option drop={drop:g} must be a probability in [0, 1)")
        most = MAX_JITTER * (1.0 / view.fps)
        if not 0 <= jitter <= most:  # more would reorder frames: a camera's stamps never go back
            raise SpecError(f"sim camera: option jitter={jitter:g} s must be in 0..{most:.4g} s "
                            f"({MAX_JITTER:g} of the frame interval)")
        if not 0 <= noise <= 255:
            raise SpecError(f"sim camera: option noise={noise:g} must be in 0..255 grey levels")
        settings = SimCameraSettings(
            width=view.width, height=view.height, fps=view.fps, marker_radius=view.marker_radius,
            drop_probability=drop, timestamp_jitter=jitter, noise_sigma=noise, stall=stall, stall_at=stall_at,
            scene=getattr(view, "scene", "marks"))
        trigger, pose_source = None, pose_source_for(stage)
        if triggered:
            arm = getattr(stage, "arm_trigger", None)
            if arm is None:
                raise SpecError(f"sim camera: trigger=stage needs a stage with a trigger output (pi:..., ur:...), "
                                f"not {getattr(stage, 'name', stage)!r}")
            trigger = arm(view.fps)
            if getattr(stage, "true_pose", None) is None:  # the report comes after the edge: carry it back
                pose_source = ReportedPose(stage, backward=True)
        return cls(clock, pose_source, view.stage_to_image, view.principal_point, view.markers,
                   settings, seed=seed, trigger=trigger)

    def __init__(self, clock: Clock, pose_source: Callable[[float], np.ndarray], stage_to_image: np.ndarray,
                 principal_point: tuple[float, float], markers: np.ndarray,
                 settings: SimCameraSettings = SimCameraSettings(), seed: int = 0,
                 trigger: TriggerSchedule | None = None):
        self.name = "sim"
        self.trigger = trigger
        self.clock = clock
        self.settings = settings
        self.width, self.height, self.fps = settings.width, settings.height, settings.fps
        self._pose_source = pose_source
        self._matrix = np.asarray(stage_to_image, dtype=float)
        self._pp = principal_point
        self._markers = np.asarray(markers, dtype=float).reshape(-1, 2)
        self._rng = np.random.default_rng(seed + 7919)
        self._seed = seed
        self._field = self._make_field()
        # real time: noise from a pool drawn once (its frames are never reproduced; a frame's worth of
        # fresh normals is a large part of a 640x480 frame's cost); virtual: fresh and seeded
        real_time = getattr(clock, "is_virtual", True) is False  # (a test's bare clock: seeded)
        self._noise = NoisePool(settings.width, settings.height, seed) if real_time else None
        self._scene = make_scene(settings.scene, settings, self._matrix, principal_point, self._markers, seed,
                                 noise=self._noise)
        self._seq = -1
        self._t_start: float | None = None
        self._shift = 0.0  # s the frame schedule moved by the stall, once it happened
        self._last_stamp = -math.inf

    def _make_field(self) -> np.ndarray:
        s = self.settings
        yy, xx = np.mgrid[0:s.height, 0:s.width].astype(np.float32)
        r2 = ((xx - s.width / 2) / (s.width / 2)) ** 2 + ((yy - s.height / 2) / (s.height / 2)) ** 2
        return (s.background * (1.0 - s.vignetting * r2 / 2.0)).astype(np.float32)

    def open(self) -> None:
        self._t_start = self.clock.now()
        self._seq = -1
        self._shift = 0.0
        self._last_stamp = -math.inf
        cv2.setRNGSeed(self._seed)

    def close(self) -> None:
        self._t_start = None

    def describe(self) -> dict:
        return {"driver": "sim", "markers_m": self._markers.tolist(), **asdict(self.settings),
                "trigger": "stage" if self.trigger is not None else "off"}

    def marker_pixels(self, pose: np.ndarray) -> np.ndarray:
        """Pixel (col, row) of every mark for a stage pose [x, y, z, yaw]."""
        c, s = math.cos(pose[3]), math.sin(pose[3])
        world = pose[:2] + self._markers @ np.array([[c, s], [-s, c]])
        plane = world @ self._matrix[:, :2].T + self._matrix[:, 2]
        return np.stack([self._pp[0] + plane[:, 0], self._pp[1] - plane[:, 1]], axis=1)

    def render(self, pixels: np.ndarray) -> np.ndarray:
        s = self.settings
        img = self._field.copy()
        pad = int(math.ceil(s.marker_radius + 4 * s.blur_sigma + 2))
        for col, row in pixels:
            c0, c1 = int(col) - pad, int(col) + pad + 2
            r0, r1 = int(row) - pad, int(row) + pad + 2
            rc0, rr0 = max(c0, 0), max(r0, 0)
            rc1, rr1 = min(c1, s.width), min(r1, s.height)
            if rc0 >= rc1 or rr0 >= rr1:
                continue  # mark outside the field of view
            yy, xx = np.mgrid[rr0:rr1, rc0:rc1].astype(np.float32)
            dist = np.sqrt((xx - col) ** 2 + (yy - row) ** 2)
            coverage = np.clip(s.marker_radius + 0.5 - dist, 0.0, 1.0)
            roi = img[rr0:rr1, rc0:rc1]
            roi -= coverage * (roi - s.marker_level)
        if s.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), s.blur_sigma)
        if s.noise_sigma > 0:
            if self._noise is None:  # OpenCV's generator is ~6x faster than numpy's here; it is seeded in open()
                noise = np.empty_like(img)
                cv2.randn(noise, 0.0, s.noise_sigma)
                img += noise
            else:
                img += self._noise.window() * np.float32(s.noise_sigma)
        np.maximum(img, 0.0, out=img)
        return cv2.convertScaleAbs(img)  # rounds and saturates to 0..255

    def grab(self, timeout: float = 2.0) -> Frame | None:
        if self._t_start is None:
            self.open()
        if self.trigger is not None:
            return self._grab_triggered(timeout)
        s = self.settings
        since = self.clock.now()
        while True:
            self._seq += 1
            t = self._t_start + self._shift + self._seq / s.fps
            if s.stall > 0 and self._shift == 0.0 and t - self._t_start >= s.stall_at:
                self._shift = s.stall
                t += s.stall
            self.clock.sleep_until(t)
            if s.drop_probability > 0 and self._rng.random() < s.drop_probability:
                if self.clock.now() - since > timeout:  # as a real camera would: no frame, an error
                    raise CameraError(f"{self.name}: no frame within {timeout:g} s (every one dropped)")
                continue  # lost frame: the sequence number shows the gap
            # the exposure is when the pose was read: with a real-time clock and a controller behind
            # a serial line that is later than scheduled, and stamping it so keeps the data honest
            before = self.clock.now()
            pose = np.asarray(self._pose_source(before), dtype=float)
            exposure = 0.5 * (before + self.clock.now())
            image = (self.render(self.marker_pixels(pose)) if self._scene is None
                     else self._scene.render(pose, before - self._t_start))
            stamp = exposure + (self._rng.normal(0.0, s.timestamp_jitter) if s.timestamp_jitter > 0 else 0.0)
            # a rare jitter tail past the frame before would reorder frames: stamps only go forward
            stamp = max(stamp, self._last_stamp + 1e-6)
            self._last_stamp = stamp
            return Frame(image=image, t=stamp, seq=self._seq, device_t=t)

    def _grab_triggered(self, timeout: float) -> Frame | None:
        """The frame of the next trigger edge; None once the trigger has stopped."""
        if not self.trigger.wait(timeout):
            raise CameraError(f"sim camera: no trigger from the stage within {timeout:g} s")
        while True:
            self._seq += 1
            try:
                edge = self.trigger.edge(self._seq, timeout)  # observed edges (ur:...) come after the fact
            except TimeoutError:
                raise CameraError(f"sim camera: trigger edge {self._seq} not seen within {timeout:g} s") from None
            if edge is None:
                if self.trigger.failure:
                    raise CameraError(f"sim camera: the stage's trigger stopped: {self.trigger.failure}")
                return None
            t, device_t = edge
            self.clock.sleep_until(t)
            if self.settings.drop_probability > 0 and self._rng.random() < self.settings.drop_probability:
                continue
            pose = np.asarray(self._pose_source(t), dtype=float)
            image = (self.render(self.marker_pixels(pose)) if self._scene is None
                     else self._scene.render(pose, t - self._t_start))
            return Frame(image=image, t=t, seq=self._seq, device_t=device_t)
