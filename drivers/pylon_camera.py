"""A Basler camera through pypylon: exposure, gain, ROI, frame rate, pixel format and trigger from
the spec, frames stamped by the device's clock and numbered by its counter.

`--camera pylon[:SERIAL]?exposure_us=..&gain=..&roi=X,Y,W,H&fps=..&pixel=Mono8|Mono12&trigger=off|software|line1|stage&line=1`
(parsed here, by PylonCamera.from_spec). Unknown options, malformed values and values the device
refuses are PylonSettingsError, a ValueError (bad input: it is raised by from_spec or open(),
before anything moves). A device not found, or one that stops delivering, is CameraError.

Timing. Frame.device_t is the device's own stamp in s: the grab result's TimeStamp (GigE and USB3
cameras put it in the image leader), or, where that is 0 (pylon's camera emulation), the stamp of
the frame's ExposureEnd event. It is mapped to the rig clock with drivers.clock_offset (the frame's
arrival in the grab thread is the host-side bound), so Frame.t = device_t + offset. A frame with
no device stamp gets its arrival time.

Drops. Frame.seq is the device's block counter (BlockID), unwrapped, so every frame the camera
exposed but the rig never saw (lost in transport, a failed buffer, pylon's queue or ours) is a
gap in seq. A grab thread takes every result as it arrives into a queue of `buffer` seconds that
grab() empties oldest first; when it overflows the oldest frame goes (counted in `dropped`).

Mono10/12/16 are brought to mono8 by v * 255 / (2**bits - 1) with the bits of the pixel format,
the map rig.log.image_codecs.Mono16Scaler applies to logged mono16 images (the recorder and the
feature extractor take 8-bit frames).

trigger=software: a thread fires a software trigger every 1/fps s on the rig clock (a trigger
the camera is not ready for is counted in `missed_triggers`); trigger=lineN: the camera exposes
on the line's rising edge, and fps is only the nominal rate.

trigger=stage: the stage fires the camera (its arm_trigger schedule, drivers.trigger), its output
wired to camera line `line` (1..4): the camera exposes on the line's rising edges and each frame
is matched to its edge in order, so Frame.t is the edge's host time from the stage's schedule
(the exposure time on the stage's clock) and Frame.seq the edge's number, so a frame lost on the
way (a gap in BlockID) or an edge the camera did not expose on are gaps in seq. The block counter
gives the next frame's edge; the camera's own clock checks it: a frame whose device time since the
previous frame is nearer a later edge's time since that frame's edge belongs to the later one (a
trigger the camera missed, counted in `missed_triggers`). pylon's camera emulation has no physical line: there a thread stands in for
the wire and fires a software trigger at each edge's host time.
"""
from __future__ import annotations

import math
import threading
from collections import OrderedDict, deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:
    from pypylon import genicam, pylon
except ImportError as exc:  # an optional extra: say which
    raise ImportError(f"the pylon camera driver needs pypylon (pip install 'rig[basler]'): {exc}") from exc

from ground.errors import BadInput
from drivers.clock_offset import OffsetTracker
from drivers.interfaces import CameraError, Clock, Frame
from drivers.trigger import TriggerSchedule

OFFSET_WINDOW = 2.0  # s of frames for the clock-offset minimum
BUFFER_SECONDS = 2.0  # default queue between the grab thread and grab()
EVENT_WAIT = 0.05  # s a frame waits for its ExposureEnd event when the event comes after it
EVENTS_KEPT = 1024  # ExposureEnd stamps held for frames still to come
PYLON_BUFFERS = 16  # pylon's own buffers (the grab thread empties them at once)
RETRIEVE_MS = 100  # the grab thread's wait per result, so close() is prompt
JOIN_TIMEOUT = 2.0  # s to wait for a thread on close
MONO_BITS = {"Mono8": 8, "Mono10": 10, "Mono12": 12, "Mono16": 16}
TRIGGERS = ("off", "software", "line1", "line2", "line3", "line4", "stage")
LINES = (1, 2, 3, 4)
EMULATION = "BaslerCamEmu"  # pylon's camera emulation: no physical line to wire a stage to
EDGE_WAIT = 0.5  # s a frame fired by the stage waits for its edge to be known (observed edges come late)
GIGE_BLOCK_IDS = 65535  # a 16-bit GigE block counter runs 1..65535 (0 is never used)
NS = 1e9  # ticks per s of SFNC 2 cameras (USB3, the emulation): ns
OPTIONS = ("exposure_us", "gain", "roi", "fps", "pixel", "trigger", "line", "buffer", "image_file")


class PylonSettingsError(BadInput):
    """A pylon option that is unknown, malformed or refused by the device (nothing has moved)."""


@dataclass(frozen=True)
class PylonSettings:
    """What to ask of the camera; None leaves the device's own setting.

    size: the ROI's (width, height) centred on the sensor when no roi is given (the protocol's
    capture size). fps: the acquisition rate (off), the trigger rate (software, stage) or nominal
    (line). line: the camera line a stage's trigger output is wired to (trigger=stage).
    image_file: a PNG/TIFF file or folder that pylon's camera emulation plays instead of its test
    pattern (emulation only).
    """

    exposure_s: float | None = None
    gain_db: float | None = None
    roi: tuple[int, int, int, int] | None = None
    size: tuple[int, int] | None = None
    fps: float | None = None
    pixel: str | None = None
    trigger: str = "off"
    line: int = 1
    buffer_s: float = BUFFER_SECONDS
    image_file: str | None = None


def parse_options(options: dict[str, str], *, width: int | None = None, height: int | None = None,
                  fps: float | None = None) -> PylonSettings:
    """The spec's options -> PylonSettings; width/height/fps are the protocol's capture (defaults)."""
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise PylonSettingsError(f"pylon: unknown option(s) {', '.join(unknown)} (known: {', '.join(OPTIONS)})")

    def number(key: str, scale: float = 1.0) -> float | None:
        if key not in options:
            return None
        try:
            value = float(options[key])
        except ValueError:
            raise PylonSettingsError(f"pylon: {key}={options[key]!r} is not a number") from None
        if not math.isfinite(value):
            raise PylonSettingsError(f"pylon: {key}={options[key]!r} is not a finite number")
        return value * scale

    exposure = number("exposure_us", 1e-6)
    rate = number("fps")
    buffer_s = number("buffer")
    for key, value in (("exposure_us", exposure), ("fps", rate), ("buffer", buffer_s)):
        if value is not None and value <= 0:
            raise PylonSettingsError(f"pylon: {key}={options[key]!r} must be > 0")
    roi = None
    if "roi" in options:
        try:
            roi = tuple(int(v) for v in options["roi"].split(","))
        except ValueError:
            roi = ()
        if len(roi) != 4 or min(roi) < 0 or min(roi[2:]) <= 0:
            raise PylonSettingsError(f"pylon: roi={options['roi']!r}: expected X,Y,W,H in pixels, "
                                     "e.g. roi=0,0,640,480")
    pixel = options.get("pixel")
    if pixel is not None and pixel not in MONO_BITS:
        raise PylonSettingsError(f"pylon: pixel={pixel!r}: rig takes {', '.join(MONO_BITS)}")
    trigger = options.get("trigger", "off").lower()
    if trigger not in TRIGGERS:
        raise PylonSettingsError(f"pylon: trigger={options['trigger']!r}: expected one of {', '.join(TRIGGERS)}")
    rate = rate if rate is not None else fps
    if trigger in ("software", "stage") and not rate:
        raise PylonSettingsError(f"pylon: trigger={trigger} needs fps (the trigger rate)")
    line = number("line")
    if line is not None and (line not in LINES or trigger != "stage"):
        raise PylonSettingsError(f"pylon: line={options['line']!r}: the camera line (1..4) a stage's output is "
                                 "wired to, with trigger=stage")
    size = (int(width), int(height)) if width and height and roi is None else None
    return PylonSettings(exposure_s=exposure, gain_db=number("gain"), roi=roi, size=size, fps=rate,
                         pixel=pixel, trigger=trigger, line=int(line) if line is not None else 1,
                         buffer_s=buffer_s if buffer_s is not None else BUFFER_SECONDS,
                         image_file=options.get("image_file"))


def unwrap_block_id(previous_raw: int | None, previous_seq: int | None, raw: int) -> int:
    """The frame's sequence number from its BlockID: the counter itself until a 16-bit GigE
    counter wraps (65535 -> 1), then counted on across the wrap."""
    if previous_raw is None or previous_seq is None:
        return raw
    step = raw - previous_raw
    if step <= 0 and previous_raw <= GIGE_BLOCK_IDS:
        step += GIGE_BLOCK_IDS
    return previous_seq + step


def to_mono8(image: np.ndarray, bits: int) -> np.ndarray:
    """Mono8 as it is; 10..16-bit grey by v * 255 / (2**bits - 1), rounded, saturating."""
    if bits == 8:
        return np.array(image, dtype=np.uint8)  # a copy: pylon reuses its buffer
    full = (1 << bits) - 1
    scaled = (image.astype(np.uint32) * 510 + full) // (2 * full)
    return np.minimum(scaled, 255).astype(np.uint8)


def _short(exc: Exception) -> str:
    """GenICam's message without its 'thrown in node ... (file ..., line ...)' tail."""
    text = str(exc).split(" : ")
    return text[0] if len(text) == 1 or "thrown" not in text[0] else text[1]


class _ExposureEndEvents(pylon.CameraEventHandler):
    """Keeps the device stamp of each ExposureEnd event by frame ID, for frames stamped 0."""

    def __init__(self) -> None:
        super().__init__()
        self.stamps: OrderedDict[int, int] = OrderedDict()
        self.cond = threading.Condition()

    def OnCameraEvent(self, camera, user_id, node) -> None:  # pylon's name
        try:
            frame_id = int(node.Value)
            ticks = int(camera.GetNodeMap().GetNode("EventExposureEndTimestamp").Value)
        except Exception:  # an event without data: the frame falls back to its arrival time
            return
        with self.cond:
            self.stamps[frame_id & 0xFFFF] = ticks
            while len(self.stamps) > EVENTS_KEPT:
                self.stamps.popitem(last=False)
            self.cond.notify_all()

    def take(self, block_id: int, timeout: float) -> int | None:
        key = block_id & 0xFFFF
        with self.cond:
            self.cond.wait_for(lambda: key in self.stamps, timeout)
            return self.stamps.pop(key, None)


class EdgeMatcher:
    """Frames fired by the stage -> their edges, in order: the block counter says which edge comes
    next, the camera's clock moves a frame on past edges it did not expose on (intervals on two
    clocks agree to their drift, ppm, whatever the offset between them). Edges are known before
    their frames; a later one is looked up without waiting."""

    def __init__(self, schedule: TriggerSchedule) -> None:
        self.schedule = schedule
        self.missed = 0
        self._k: int | None = None
        self._raw_seq: int | None = None
        self._device_t: float | None = None  # the previous frame's camera time
        self._edge_t = 0.0  # the previous frame's edge, host time

    def match(self, raw_seq: int, device_t: float | None) -> tuple[int, float] | None:
        """(edge number, its host time) of the frame with block-counter number raw_seq and camera
        time device_t (s; None: no device stamp), None when the trigger has no edge for it."""
        k = 0 if self._k is None else self._k + max(1, raw_seq - self._raw_seq)
        edge = self.schedule.edge(k, EDGE_WAIT)
        if edge is not None and device_t is not None and self._device_t is not None:
            elapsed = device_t - self._device_t
            while True:
                try:
                    later = self.schedule.edge(k + 1, 0.0)
                except TimeoutError:
                    break
                if later is None or abs(later[0] - self._edge_t - elapsed) >= abs(edge[0] - self._edge_t - elapsed):
                    break
                k, edge = k + 1, later
                self.missed += 1
        if edge is None:
            return None
        self._k, self._raw_seq, self._device_t, self._edge_t = k, raw_seq, device_t, edge[0]
        return k, edge[0]


class PylonCamera:
    """Implements drivers.interfaces.Camera on a pypylon InstantCamera."""

    def __init__(self, serial: str | None, clock: Clock, settings: PylonSettings = PylonSettings(),
                 trigger: TriggerSchedule | None = None) -> None:
        if clock.is_virtual:
            raise PylonSettingsError("pylon: a camera runs in real time; it cannot share a virtual clock")
        self.serial = serial or None
        self.name = f"pylon:{serial}" if serial else "pylon"
        self.clock = clock
        self.settings = settings
        self.width = settings.roi[2] if settings.roi else settings.size[0] if settings.size else 0
        self.height = settings.roi[3] if settings.roi else settings.size[1] if settings.size else 0
        self.fps = settings.fps or 0.0
        self.trigger = trigger  # the stage's schedule (trigger=stage)
        self._matcher: EdgeMatcher | None = None
        self._emulated = False
        self.unmatched = 0  # frames fired by the stage after its trigger had ended
        self.requested: dict = {}
        self._camera: pylon.InstantCamera | None = None
        self._reported: dict = {}
        self._bits = 8
        self._tick_hz = NS
        self._events: _ExposureEndEvents | None = None
        self._stamp_source = "none yet"
        self._offset = OffsetTracker(OFFSET_WINDOW)
        self._queue: deque[Frame] = deque()
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._ended: str | None = None
        self._last_raw: int | None = None
        self._last_seq: int | None = None
        self.frames = self.dropped = self.failed = self.triggers = self.missed_triggers = 0
        self.last_failure = ""

    @classmethod
    def from_spec(cls, target: str, options: dict[str, str], clock: Clock, *, width: int | None = None,
                  height: int | None = None, fps: float | None = None, stage=None, **_) -> "PylonCamera":
        """`pylon[:SERIAL]?OPTIONS`: target is the serial ('' = the first camera found).
        width/height/fps: the protocol's capture (the defaults of roi and fps); stage: the one
        that fires the camera with trigger=stage; other keywords of drivers.registry's camera
        call are for simulated cameras."""
        settings = parse_options(options, width=width, height=height, fps=fps)
        trigger = None
        if settings.trigger == "stage":
            arm = getattr(stage, "arm_trigger", None)
            if arm is None:
                raise PylonSettingsError(f"pylon: trigger=stage needs a stage with a trigger output (pi:..., ur:...), "
                                         f"not {getattr(stage, 'name', stage)!r}")
            trigger = arm(settings.fps)
        camera = cls(target or None, clock, settings, trigger)
        camera.requested = dict(options)
        return camera

    # -- Camera protocol ----------------------------------------------------------------------

    def open(self) -> None:
        if self._camera is not None:
            return
        try:
            camera = pylon.InstantCamera(self._create_device())
        except genicam.GenericException as exc:  # e.g. held by another process
            raise CameraError(f"{self.name}: cannot reach the camera: {_short(exc)}") from None
        try:
            self._try("use extended block IDs", lambda: setattr(camera.UseExtendedIdIfAvailable, "Value", True))
            camera.GrabCameraEvents.Value = True
            try:
                camera.Open()
            except genicam.GenericException as exc:
                raise CameraError(f"{self.name}: cannot open the camera: {_short(exc)}") from None
            self._configure(camera)
            self._start(camera)
        except BaseException:
            self._release(camera)
            raise
        self._camera = camera

    def close(self) -> None:
        """Stop grabbing and release the camera. Idempotent."""
        camera, self._camera = self._camera, None
        if camera is None:
            return
        self._stop.set()
        for thread in self._threads[1:]:  # the trigger thread first: it must not fire into a stopped camera
            thread.join(JOIN_TIMEOUT)
        self._try("stop grabbing", camera.StopGrabbing)
        if self._threads:
            self._threads[0].join(JOIN_TIMEOUT)
        self._threads = []
        self._release(camera)

    def grab(self, timeout: float = 2.0) -> Frame | None:
        """The oldest frame not yet taken, waiting up to timeout s for one (CameraError after that,
        and once the camera stopped delivering and its queue is empty)."""
        if self._camera is None:
            raise CameraError(f"{self.name}: the camera is not open")
        with self._cond:
            if not self._cond.wait_for(lambda: self._queue or self._ended, timeout):
                raise CameraError(f"{self.name}: no frame within {timeout} s")
            if self._queue:
                return self._queue.popleft()
        raise CameraError(f"{self.name}: {self._ended} after {self.frames} frames")

    def describe(self) -> dict:
        """The settings as the device reported them at open, the timing and the drop counters."""
        return {"driver": "pylon", **self._reported, "requested": dict(self.requested),
                "timestamps": {"source": self._stamp_source, "tick_hz": self._tick_hz},
                "clock_offset": self._offset.state(), "frames": self.frames, "dropped": self.dropped,
                "failed_buffers": self.failed, "last_failure": self.last_failure,
                "triggers": self.triggers, "missed_triggers": self.missed_triggers,
                "buffer_frames": self._queue.maxlen, "stage_trigger": self._stage_trigger()}

    def _stage_trigger(self) -> dict | None:
        if self.trigger is None:
            return None
        wire = ("software trigger at each edge's host time (the emulation has no line)" if self._emulated
                else f"Line{self.settings.line}")
        return {"wire": wire, "unmatched_frames": self.unmatched, **self.trigger.describe()}

    @property
    def device(self) -> pylon.InstantCamera | None:
        """The open InstantCamera, for device features rig does not wrap (e.g. the emulation's)."""
        return self._camera

    # -- opening ------------------------------------------------------------------------------

    def _create_device(self):
        factory = pylon.TlFactory.GetInstance()
        devices = factory.EnumerateDevices()
        if not devices:
            raise CameraError(f"{self.name}: no pylon camera found")
        if self.serial is None:
            return factory.CreateDevice(devices[0])
        for info in devices:
            if info.GetSerialNumber() == self.serial:
                return factory.CreateDevice(info)
        found = ", ".join(info.GetSerialNumber() for info in devices)
        raise CameraError(f"{self.name}: no camera with serial {self.serial} (found: {found})")

    def _configure(self, camera: pylon.InstantCamera) -> None:
        """Apply the settings in an order the device accepts, then read back what it does."""
        s, nodes = self.settings, camera.GetNodeMap()
        self._emulated = camera.GetDeviceInfo().GetDeviceClass() == EMULATION
        if s.pixel is not None:
            self._set(nodes, "pixel", s.pixel, ("PixelFormat",), s.pixel)
        if s.roi is not None or s.size is not None:
            self._set_roi(nodes, s)
        if s.exposure_s is not None:
            self._set(nodes, "exposure_us", s.exposure_s * 1e6, ("ExposureAuto",), "Off", required=False)
            self._set(nodes, "exposure_us", s.exposure_s * 1e6, ("ExposureTime", "ExposureTimeAbs"),
                      s.exposure_s * 1e6)
        if s.gain_db is not None:
            self._set(nodes, "gain", s.gain_db, ("GainAuto",), "Off", required=False)
            self._set(nodes, "gain", s.gain_db, ("Gain",), s.gain_db)
        self._set_trigger(nodes, s)
        if s.image_file is not None:
            self._set_image_file(nodes, s.image_file)
        self._reported = self._read_back(camera, nodes)
        pixel = self._reported["pixel_format"]
        if pixel not in MONO_BITS:
            raise PylonSettingsError(f"{self.name}: the camera is set to {pixel}; give pixel=Mono8 "
                                     f"(rig takes {', '.join(MONO_BITS)})")
        self._bits = MONO_BITS[pixel]
        self.width, self.height = self._reported["width"], self._reported["height"]
        if s.trigger == "off":
            self.fps = self._reported["fps"] or self.fps
            if s.fps and self.fps < s.fps * (1 - 1e-3):
                raise PylonSettingsError(f"{self.name}: fps={s.fps:g}: the camera gives {self.fps:g} Hz "
                                         f"at exposure {self._reported['exposure_s']} s")
        self._tick_hz = float(self._value(nodes, "GevTimestampTickFrequency") or NS)

    def _set_roi(self, nodes, s: PylonSettings) -> None:
        if s.roi is not None:
            x, y, w, h = s.roi
            key, raw = "roi", ",".join(map(str, s.roi))
        else:
            w, h = s.size
            key, raw = "roi", f"centred {w}x{h} (the protocol's capture)"
        self._set(nodes, key, raw, ("OffsetX",), 0)
        self._set(nodes, key, raw, ("OffsetY",), 0)
        self._set(nodes, key, raw, ("Width",), w)
        self._set(nodes, key, raw, ("Height",), h)
        if s.roi is None:
            x = self._centred(nodes.GetNode("OffsetX"), nodes.GetNode("WidthMax").Value - w)
            y = self._centred(nodes.GetNode("OffsetY"), nodes.GetNode("HeightMax").Value - h)
        self._set(nodes, key, raw, ("OffsetX",), x)
        self._set(nodes, key, raw, ("OffsetY",), y)

    @staticmethod
    def _centred(offset_node, spare: int) -> int:
        inc = max(int(offset_node.Inc), 1)
        return max(spare // 2 // inc * inc, 0)

    def _set_trigger(self, nodes, s: PylonSettings) -> None:
        self._set(nodes, "trigger", s.trigger, ("TriggerSelector",), "FrameStart", required=s.trigger != "off")
        if s.trigger == "off":
            self._set(nodes, "trigger", s.trigger, ("TriggerMode",), "Off", required=False)
            if s.fps:
                self._set(nodes, "fps", s.fps, ("AcquisitionFrameRateEnable",), True, required=False)
                self._set(nodes, "fps", s.fps, ("AcquisitionFrameRate", "AcquisitionFrameRateAbs"), s.fps)
            return
        # triggered: the camera exposes on each trigger, no rate limit of its own in between
        self._set(nodes, "trigger", s.trigger, ("AcquisitionFrameRateEnable",), False, required=False)
        self._set(nodes, "trigger", s.trigger, ("TriggerMode",), "On")
        if s.trigger == "stage":  # the stage's output on a line; the emulation has none: software
            source = "Software" if self._emulated else f"Line{s.line}"
        else:
            source = "Software" if s.trigger == "software" else s.trigger.capitalize()
        self._set(nodes, "trigger", s.trigger, ("TriggerSource",), source)
        self._set(nodes, "trigger", s.trigger, ("TriggerActivation",), "RisingEdge", required=False)

    def _set_image_file(self, nodes, path: str) -> None:
        if not nodes.GetNode("ImageFilename").IsValid():
            raise PylonSettingsError(f"{self.name}: image_file works only on pylon's camera emulation")
        if not Path(path).exists():
            raise PylonSettingsError(f"{self.name}: image_file={path!r}: no such file or folder")
        self._set(nodes, "image_file", path, ("TestImageSelector",), "Off", required=False)
        self._set(nodes, "image_file", path, ("ImageFileMode",), "On")
        self._set(nodes, "image_file", path, ("ImageFilename",), str(Path(path).resolve()))

    def _set(self, nodes, key: str, raw, names: tuple[str, ...], value, *, required: bool = True) -> None:
        """Set the first of `names` the device has; its refusal names the option and the device's words."""
        raw = self.requested.get(key, raw)  # as the user wrote it
        for name in names:
            node = nodes.GetNode(name)
            if node.IsValid() and genicam.IsAvailable(node):
                break
        else:
            if required:
                raise PylonSettingsError(f"{self.name}: {key}={raw!r}: this camera has no {' or '.join(names)}")
            return
        try:
            node.Value = value
        except genicam.GenericException as exc:
            limits = ""
            if hasattr(node, "Min") and hasattr(node, "Max") and not isinstance(value, (str, bool)):
                limits = f" (its range: {node.Min:g}..{node.Max:g}{' ' + node.Unit if getattr(node, 'Unit', '') else ''})"
            elif hasattr(node, "Symbolics"):
                limits = f" (it has: {', '.join(node.Symbolics)})"
            raise PylonSettingsError(f"{self.name}: {key}={raw!r}: the camera refuses {name}={value!r}: "
                                     f"{_short(exc)}{limits}") from None

    @staticmethod
    def _value(nodes, *names: str):
        for name in names:
            node = nodes.GetNode(name)
            if node.IsValid() and genicam.IsReadable(node):
                return node.Value
        return None

    def _read_back(self, camera: pylon.InstantCamera, nodes) -> dict:
        info = camera.GetDeviceInfo()
        value = lambda *names: self._value(nodes, *names)  # noqa: E731
        exposure_us = value("ExposureTime", "ExposureTimeAbs")
        trigger_mode = value("TriggerMode")
        roi = [int(value(n)) for n in ("OffsetX", "OffsetY", "Width", "Height")]
        return {"vendor": info.GetVendorName(), "model": info.GetModelName(), "serial": info.GetSerialNumber(),
                "device_class": info.GetDeviceClass(), "firmware": value("DeviceFirmwareVersion"),
                "pixel_format": value("PixelFormat"), "roi": roi, "width": roi[2], "height": roi[3],
                "exposure_s": exposure_us * 1e-6 if exposure_us is not None else None,
                "gain_db": value("Gain"), "gain_raw": value("GainRaw"),
                "fps": value("ResultingFrameRate", "ResultingFrameRateAbs"),
                "acquisition_fps": value("AcquisitionFrameRate", "AcquisitionFrameRateAbs")
                if value("AcquisitionFrameRateEnable") else None,
                "trigger": {"mode": trigger_mode, "selector": value("TriggerSelector"),
                            "source": value("TriggerSource") if trigger_mode == "On" else None},
                "image_file": value("ImageFilename") if value("ImageFileMode") == "On" else None}

    def _start(self, camera: pylon.InstantCamera) -> None:
        nodes = camera.GetNodeMap()
        self._events = None
        selector = nodes.GetNode("EventSelector")
        if selector.IsValid() and "ExposureEnd" in selector.Symbolics:
            self._events = _ExposureEndEvents()
            camera.RegisterCameraEventHandler(self._events, "EventExposureEndFrameID", 1,
                                              pylon.RegistrationMode_Append, pylon.Cleanup_None)
            self._set(nodes, "timestamps", "ExposureEnd", ("EventSelector",), "ExposureEnd")
            self._set(nodes, "timestamps", "ExposureEnd", ("EventNotification",), "On", required=False)
        camera.MaxNumBuffer.Value = PYLON_BUFFERS
        rate = self.fps or 30.0
        with self._cond:
            self._queue = deque(maxlen=max(2, math.ceil(self.settings.buffer_s * rate)))
            self._ended = None
        self._offset = OffsetTracker(OFFSET_WINDOW)
        self._last_raw = self._last_seq = None
        self._stamp_source = "none yet"
        self.frames = self.dropped = self.failed = self.triggers = self.missed_triggers = self.unmatched = 0
        self._matcher = EdgeMatcher(self.trigger) if self.trigger is not None else None
        camera.StartGrabbing(pylon.GrabStrategy_OneByOne)
        self._stop = stop = threading.Event()  # its own per open: a stuck old thread stays stopped
        self._threads = [threading.Thread(target=self._grab_loop, args=(camera, stop), daemon=True,
                                          name=f"grab:{self.name}")]
        if self.settings.trigger == "software":
            self._threads.append(threading.Thread(target=self._trigger_loop, args=(camera, stop),
                                                  daemon=True, name=f"trigger:{self.name}"))
        elif self.trigger is not None and self._emulated:
            self._threads.append(threading.Thread(target=self._wire_loop, args=(camera, stop),
                                                  daemon=True, name=f"wire:{self.name}"))
        for thread in self._threads:
            thread.start()

    def _release(self, camera: pylon.InstantCamera) -> None:
        if self._events is not None:
            self._try("deregister events", lambda: camera.DeregisterCameraEventHandler(
                self._events, "EventExposureEndFrameID"))
        self._try("close", camera.Close)
        self._try("destroy", camera.DestroyDevice)

    def _try(self, what: str, action) -> None:
        """Best effort on the way out (a removed camera refuses everything)."""
        try:
            action()
        except Exception:
            pass

    # -- threads ------------------------------------------------------------------------------

    def _grab_loop(self, camera: pylon.InstantCamera, stop: threading.Event) -> None:
        ended = "stopped delivering frames"
        try:
            while not stop.is_set():
                result = camera.RetrieveResult(RETRIEVE_MS, pylon.TimeoutHandling_Return)
                host_t = self.clock.now()
                if result is None or not result.IsValid():
                    if not camera.IsGrabbing():  # stopped by close(), or the device went away
                        ended = ("was removed" if camera.IsCameraDeviceRemoved()
                                 else "stopped grabbing (closed or removed from outside the driver)")
                        break
                    continue
                try:
                    if not result.GrabSucceeded():
                        self.failed += 1  # its BlockID is skipped: a gap in seq
                        self.last_failure = f"block {result.BlockID}: {result.ErrorDescription}"
                        continue
                    frame = self._frame(result, host_t)
                finally:
                    result.Release()
                if frame is not None:
                    self._push(frame, stop)
        except Exception as exc:  # a removed USB camera raises from RetrieveResult
            ended = f"failed: {_short(exc)}"
        finally:
            with self._cond:
                if stop is self._stop and not stop.is_set():
                    self._ended = ended
                self._cond.notify_all()

    def _frame(self, result, host_t: float) -> Frame | None:
        raw = int(result.BlockID)
        seq = unwrap_block_id(self._last_raw, self._last_seq, raw)
        self._last_raw, self._last_seq = raw, seq
        ticks, source = int(result.TimeStamp), "grab result"
        if ticks == 0 and self._events is not None:
            ticks, source = self._events.take(raw, EVENT_WAIT) or 0, "ExposureEnd event"
        if ticks:
            device_t = ticks / self._tick_hz
            self._offset.add(device_t, host_t)
            t = device_t + self._offset.offset
        else:
            device_t, t, source = None, host_t, "host arrival"
        self._stamp_source = source
        if self._matcher is not None:  # fired by the stage: the edge's number and time
            matched = self._matcher.match(seq, device_t)
            self.missed_triggers = self._matcher.missed
            if matched is None:
                self.unmatched += 1
                return None
            seq, t = matched
        image = to_mono8(result.GetArray(), self._bits)
        self.frames += 1
        return Frame(image=image, t=t, seq=seq, device_t=device_t, encoding="mono8")

    def _push(self, frame: Frame, stop: threading.Event) -> None:
        with self._cond:
            if stop is not self._stop:
                return
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1  # the oldest goes: a gap in seq
            self._queue.append(frame)
            self._cond.notify_all()

    def _trigger_loop(self, camera: pylon.InstantCamera, stop: threading.Event) -> None:
        period = 1.0 / self.settings.fps
        due = self.clock.now()
        try:
            while not stop.is_set():
                due += period
                self.clock.sleep_until(due)
                if stop.is_set():
                    break
                self._fire(camera)
        except Exception:  # the camera went away: the grab thread reports it
            pass

    def _fire(self, camera: pylon.InstantCamera) -> None:
        """One software trigger, if the camera is ready for it (else counted as missed)."""
        if camera.WaitForFrameTriggerReady(0, pylon.TimeoutHandling_Return):
            camera.ExecuteSoftwareTrigger()
            self.triggers += 1
        else:
            self.missed_triggers += 1

    def _wire_loop(self, camera: pylon.InstantCamera, stop: threading.Event) -> None:
        """The emulation of the wire from the stage's output to a camera line: a software trigger
        at each edge's host time (pylon's emulation has no physical line)."""
        schedule, k = self.trigger, 0
        try:
            while not stop.is_set() and not schedule.wait(RETRIEVE_MS / 1000):
                pass
            while not stop.is_set():
                try:
                    edge = schedule.edge(k, RETRIEVE_MS / 1000)
                except TimeoutError:
                    continue
                if edge is None:
                    return
                self.clock.sleep_until(edge[0])
                if stop.is_set():
                    return
                self._wire_edge(camera)
                k += 1
        except Exception:  # the camera went away: the grab thread reports it
            pass

    def _wire_edge(self, camera: pylon.InstantCamera) -> None:
        """One edge on the emulated wire: a camera not ready for it ignores it, as on a line."""
        try:
            camera.ExecuteSoftwareTrigger()
            self.triggers += 1
        except genicam.GenericException:
            pass  # the matcher sees the edge without a frame
