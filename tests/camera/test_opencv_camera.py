"""OpenCVCamera on real OpenCV: a video file the test writes (MJPG .avi), and the same file as a
live stream URL; a stand-in VideoCapture only where a live device would be needed (timeout)."""
import time

import cv2
import numpy as np
import pytest

import drivers.opencv_camera as opencv_camera
from drivers.clock import MonotonicClock, VirtualClock
from drivers.interfaces import Camera, CameraError
from drivers.opencv_camera import OpenCVCamera

N, W, H, FPS = 12, 80, 60, 25.0


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    """N frames, frame i of grey level 20 * i with a blue square (BGR order) in a corner."""
    path = tmp_path_factory.mktemp("video") / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (W, H))
    assert writer.isOpened()
    for i in range(N):
        image = np.full((H, W, 3), 20 * i, np.uint8)
        image[:20, :20] = (255, 0, 0)
        writer.write(image)
    writer.release()
    return path


def grab_all(camera: OpenCVCamera) -> list:
    frames = []
    while (frame := camera.grab()) is not None:
        frames.append(frame)
    return frames


def test_file_delivers_every_frame_in_order_then_none(video):
    camera = OpenCVCamera(str(video), MonotonicClock())
    assert isinstance(camera, Camera)
    camera.open()
    try:
        assert (camera.width, camera.height, camera.fps) == (W, H, FPS)
        frames = grab_all(camera)
        assert camera.grab() is None  # stays at the end
    finally:
        camera.close()
    assert [f.seq for f in frames] == list(range(N))
    assert all(b.t > a.t for a, b in zip(frames, frames[1:]))
    assert [f.device_t for f in frames] == pytest.approx([i / FPS for i in range(N)])
    assert all(f.encoding == "mono8" and f.image.shape == (H, W) and f.image.dtype == np.uint8
               for f in frames)
    levels = [float(np.median(f.image[30:, 30:])) for f in frames]
    assert levels == pytest.approx([20 * i for i in range(N)], abs=3)
    assert camera.dropped == 0
    assert camera.describe()["kind"] == "file"


def test_file_in_colour_is_rgb8(video):
    camera = OpenCVCamera(str(video), MonotonicClock(), mono=False)
    camera.open()
    frame = camera.grab()
    camera.close()
    assert frame.encoding == "rgb8" and frame.image.shape == (H, W, 3)
    r, g, b = frame.image[5:15, 5:15].reshape(-1, 3).mean(axis=0)
    assert b > 200 and r < 60 and g < 60  # the blue square, in R, G, B order


def test_realtime_file_is_paced_on_the_rig_clock(video):
    clock = VirtualClock(100.0)
    camera = OpenCVCamera(str(video), clock, realtime_file=True)
    camera.open()
    frames = grab_all(camera)
    camera.close()
    assert [f.t for f in frames] == pytest.approx([100.0 + i / FPS for i in range(N)], abs=1e-9)


def test_file_of_another_size_than_requested_is_refused(video):
    camera = OpenCVCamera(str(video), MonotonicClock(), width=320, height=240)
    with pytest.raises(CameraError, match="the video is 80x60, not the requested 320x240"):
        camera.open()


def test_unopenable_sources_name_themselves(tmp_path):
    missing = tmp_path / "missing.avi"
    with pytest.raises(CameraError, match=f"no such video file '{missing}'"):
        OpenCVCamera(str(missing), MonotonicClock()).open()
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video" * 100)
    with pytest.raises(CameraError, match=f"cannot open file '{junk}'"):
        OpenCVCamera(str(junk), MonotonicClock()).open()
    with pytest.raises(CameraError, match="opencv:99: cannot open device 99"):
        OpenCVCamera("99", MonotonicClock()).open()
    with pytest.raises(CameraError, match="not open"):
        OpenCVCamera(str(junk), MonotonicClock()).grab()


def test_live_stream_keeps_only_the_newest_frame(video):
    """As a URL the file is a live source: read as fast as it decodes, the newest frame wins, and
    every frame is either delivered or counted as dropped (a gap in seq)."""
    camera = OpenCVCamera(f"file://{video}", MonotonicClock())
    camera.open()
    frames = []
    try:
        with pytest.raises(CameraError, match="stopped delivering frames after 12 frames"):
            while True:
                frames.append(camera.grab(timeout=5.0))
                time.sleep(0.01)
    finally:
        camera.close()
    seqs = [f.seq for f in frames]
    assert seqs == sorted(set(seqs)) and seqs[-1] == N - 1
    assert len(frames) + camera.dropped == N
    assert sum(b - a - 1 for a, b in zip(seqs, seqs[1:])) + seqs[0] == camera.dropped
    assert camera.describe()["kind"] == "stream"


class _StalledCapture:
    """A device that opens, then blocks in grab() and fails after 0.5 s (a stalled camera)."""

    def __init__(self, source):
        pass

    def isOpened(self):
        return True

    def set(self, prop, value):
        return True

    def get(self, prop):
        return 0.0

    def grab(self):
        time.sleep(0.5)
        return False

    def release(self):
        pass


def test_live_source_that_delivers_nothing_times_out(monkeypatch):
    monkeypatch.setattr(opencv_camera.cv2, "VideoCapture", _StalledCapture)
    camera = OpenCVCamera(0, MonotonicClock(), width=640, height=480, fps=30)
    camera.open()
    try:
        with pytest.raises(CameraError, match="opencv:0: no frame within 0.2 s"):
            camera.grab(timeout=0.2)
    finally:
        camera.close()
