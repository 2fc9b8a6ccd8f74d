"""A camera through OpenCV's VideoCapture: a device index (V4L2), a video file, or a stream URL.

Live sources (devices, URLs) are read by a thread that always holds only the newest frame: a frame
the caller has not taken when the next one arrives is dropped and counted, and its sequence
number is skipped, so gaps in Frame.seq are the dropped frames. Files deliver every frame in
order, never dropping, and end with None; they are paced at the file's (or the given) frame rate
only when realtime_file is set.

Frame.t is the rig clock when the frame was retrieved; Frame.device_t is the driver's own stamp,
CAP_PROP_POS_MSEC in s: for V4L2 the buffer's CLOCK_MONOTONIC time (the clock of time.monotonic),
for files the frame's position in the video, None where the backend gives none.
"""
from __future__ import annotations

import threading
from pathlib import Path

import cv2
import numpy as np

from drivers.interfaces import CameraError, Clock, Frame
from drivers.spec import SpecError, SpecOptions

_JOIN_TIMEOUT = 2.0  # s to wait for the capture thread on close


class OpenCVCamera:
    """Implements drivers.interfaces.Camera on cv2.VideoCapture."""

    def __init__(self, source: str | int, clock: Clock, *, width: int | None = None,
                 height: int | None = None, fps: float | None = None, mono: bool = True,
                 realtime_file: bool = False) -> None:
        if isinstance(source, str) and source.isdigit():
            source = int(source)
        self.source = source
        self.kind = ("device" if isinstance(source, int)
                     else "stream" if "://" in source else "file")
        self.name = f"opencv:{source}"
        self.clock = clock
        self.mono = mono
        self.realtime_file = realtime_file
        self._requested = {"width": width, "height": height, "fps": fps}
        self.width, self.height, self.fps = width or 0, height or 0, fps or 0.0
        self.dropped = 0
        self._cap: cv2.VideoCapture | None = None
        self._seq = 0  # sequence number of the next frame captured
        self._ended = False
        # live sources: the capture thread's one-frame buffer
        self._latest: Frame | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # files with realtime_file: clock time of frame 0
        self._t0: float | None = None

    @classmethod
    def from_spec(cls, target: str, options: dict[str, str], clock: Clock, *, width: int | None = None,
                  height: int | None = None, fps: float | None = None, **_) -> "OpenCVCamera":
        """`opencv:INDEX` (a V4L2 device) or `opencv:PATH_OR_URL`; no options. width/height/fps:
        the protocol's capture, asked of the device."""
        if not target:
            raise SpecError("opencv camera: give a device index, file or URL, e.g. opencv:0")
        SpecOptions(options, f"opencv:{target}").done()
        return cls(int(target) if target.isdigit() else target, clock, width=width, height=height, fps=fps)

    # -- Camera protocol ----------------------------------------------------------------------

    def open(self) -> None:
        if self._cap is not None:
            return
        if self.kind == "file" and not Path(self.source).is_file():
            raise CameraError(f"{self.name}: no such video file {self.source!r}")
        cap = cv2.VideoCapture(self.source)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"{self.name}: cannot open {self.kind} {self.source!r}")
        try:
            self._configure(cap)
        except CameraError:
            cap.release()
            raise
        self._cap = cap
        self._seq, self._ended, self._latest, self._t0, self.dropped = 0, False, None, None, 0
        if self.kind != "file":
            self._stop = threading.Event()  # its own per thread: a stuck old one stays stopped
            self._thread = threading.Thread(target=self._capture_loop, args=(cap, self._stop),
                                            daemon=True, name=f"capture:{self.name}")
            self._thread.start()

    def close(self) -> None:
        """Stop capturing and release the source. Idempotent."""
        cap, self._cap = self._cap, None
        if cap is None:
            return
        if self._thread is None:
            cap.release()
            return
        self._stop.set()  # the capture thread releases cap once its current grab returns
        self._thread.join(_JOIN_TIMEOUT)
        self._thread = None

    def grab(self, timeout: float = 2.0) -> Frame | None:
        """The next frame: for files the next one in order (None at the end); for live sources
        the newest one not yet taken, waiting up to timeout s for it (CameraError after that)."""
        if self._cap is None:
            raise CameraError(f"{self.name}: the camera is not open")
        if self.kind == "file":
            return self._next_file_frame(self._cap)
        with self._cond:
            if not self._cond.wait_for(lambda: self._latest is not None or self._ended, timeout):
                raise CameraError(f"{self.name}: no frame within {timeout} s")
            frame, self._latest = self._latest, None
        if frame is None:
            raise CameraError(f"{self.name}: stopped delivering frames after {self._seq} frames")
        return frame

    def describe(self) -> dict:
        return {"driver": "opencv", "source": str(self.source), "kind": self.kind,
                "backend": self._cap.getBackendName() if self._cap is not None else None,
                "width": self.width, "height": self.height, "fps": self.fps, "mono": self.mono,
                "realtime_file": self.realtime_file, "requested": dict(self._requested),
                "dropped": self.dropped}

    # -- internals ----------------------------------------------------------------------------

    def _configure(self, cap: cv2.VideoCapture) -> None:
        """Ask a device for the requested mode, then report what the source really gives."""
        width, height, fps = (self._requested[k] for k in ("width", "height", "fps"))
        if self.kind == "device":
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # no stale frames queued in the driver
            if width:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            if height:
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
            if fps:
                cap.set(cv2.CAP_PROP_FPS, fps)
        self.width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self.height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        source_fps = float(cap.get(cv2.CAP_PROP_FPS))
        if self.kind != "file":
            self.fps = source_fps
            return
        if (width and width != self.width) or (height and height != self.height):
            raise CameraError(f"{self.name}: the video is {self.width}x{self.height}, not the "
                              f"requested {width or self.width}x{height or self.height}")
        self.fps = float(fps) if fps else source_fps
        if self.realtime_file and not self.fps > 0:
            raise CameraError(f"{self.name}: the video has no frame rate; give fps to pace it")

    def _frame(self, image: np.ndarray, t: float, cap: cv2.VideoCapture) -> Frame:
        if image.ndim == 2:
            image = image if self.mono else cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
        else:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if self.mono else cv2.COLOR_BGR2RGB)
        position_ms = cap.get(cv2.CAP_PROP_POS_MSEC)
        # a file's first frame is at 0 ms; a live backend without stamps reports 0 or -1
        has_stamp = position_ms > 0 or (position_ms == 0 and self.kind == "file")
        frame = Frame(image=image, t=t, seq=self._seq,
                      device_t=position_ms / 1000.0 if has_stamp else None,
                      encoding="mono8" if self.mono else "rgb8")
        self._seq += 1
        return frame

    def _next_file_frame(self, cap: cv2.VideoCapture) -> Frame | None:
        if self._ended:
            return None
        ok, image = cap.read()
        if not ok:
            self._ended = True
            return None
        if self.realtime_file:
            if self._t0 is None:
                self._t0 = self.clock.now()
            self.clock.sleep_until(self._t0 + self._seq / self.fps)
        return self._frame(image, self.clock.now(), cap)

    def _capture_loop(self, cap: cv2.VideoCapture, stop: threading.Event) -> None:
        try:
            while not stop.is_set():
                ok = cap.grab()
                t = self.clock.now()
                image = cap.retrieve()[1] if ok else None
                if image is None or stop.is_set():
                    break
                frame = self._frame(image, t, cap)
                with self._cond:
                    if stop.is_set():  # closed (and maybe reopened) while converting
                        break
                    if self._latest is not None:
                        self.dropped += 1
                    self._latest = frame
                    self._cond.notify_all()
        finally:
            cap.release()
            with self._cond:
                if stop is self._stop:  # not superseded by a reopen
                    self._ended = True
                    self._cond.notify_all()
