"""PylonCamera against pylon's own camera emulation (PYLON_CAMEMU, shipped with pypylon): settings
applied and read back, device stamps mapped to the host clock, drops counted from the block
counter, a camera pulled mid-run, and whole `rig run`s with `--camera pylon?...`."""
import inspect
import os
import threading
import time

os.environ.setdefault("PYLON_CAMEMU", "1")  # before pypylon's transport layers enumerate

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from drivers.clock import MonotonicClock, VirtualClock  # noqa: E402
from drivers.interfaces import Camera, CameraError  # noqa: E402
from drivers.pylon_camera import PylonCamera, PylonSettingsError, parse_options, unwrap_block_id  # noqa: E402
from rig.cli.main import main  # noqa: E402
from rig.log.reader import LogReader  # noqa: E402

EMULATED = "0815-0000"  # the first emulated camera's serial (named, so a real camera is never used)


@pytest.fixture(scope="module")
def marks_png(tmp_path_factory):
    """Two dark marks on a bright field, 96x72 (the emulation plays it instead of its pattern)."""
    path = tmp_path_factory.mktemp("emulation") / "marks.png"
    image = np.full((72, 96), 220, np.uint8)
    for x in (30, 66):
        cv2.circle(image, (x, 36), 4, 30, -1)
    cv2.imwrite(str(path), image)
    return path


def opened(options: dict, **capture) -> PylonCamera:
    camera = PylonCamera.from_spec(EMULATED, options, MonotonicClock(), **capture)
    camera.open()
    return camera


def grab(camera: PylonCamera, n: int) -> list:
    return [camera.grab() for _ in range(n)]


def gaps(seqs: list[int]) -> int:
    """Frames missing between the first and last sequence number, as the runner counts them."""
    return sum(b - a - 1 for a, b in zip(seqs, seqs[1:]))


def test_settings_are_applied_and_read_back(marks_png):
    camera = opened({"exposure_us": "2500", "gain": "6", "roi": "8,4,64,48", "fps": "40",
                     "pixel": "Mono12", "image_file": str(marks_png)})
    try:
        assert isinstance(camera, Camera)
        frames = grab(camera, 5)
        d = camera.describe()
    finally:
        camera.close()
    assert (d["driver"], d["model"], d["serial"], d["device_class"]) == ("pylon", "Emulation", EMULATED,
                                                                         "BaslerCamEmu")
    assert d["exposure_s"] == pytest.approx(2.5e-3)
    assert d["gain_db"] == pytest.approx(6.0, abs=0.01)
    assert d["roi"] == [8, 4, 64, 48] and (camera.width, camera.height) == (64, 48)
    assert d["pixel_format"] == "Mono12"
    assert d["fps"] == d["acquisition_fps"] == camera.fps == 40.0
    assert d["trigger"] == {"mode": "Off", "selector": "FrameStart", "source": None}
    assert d["requested"]["roi"] == "8,4,64,48"
    # the emulation crops the file at the ROI and puts it in 12 bits (x16); rig scales it back to 8
    png = cv2.imread(str(marks_png), cv2.IMREAD_GRAYSCALE)
    for frame in frames:
        assert frame.encoding == "mono8" and frame.image.dtype == np.uint8 and frame.image.shape == (48, 64)
        assert np.abs(frame.image.astype(int) - png[4:52, 8:72]).max() <= 1


def test_the_protocol_capture_is_the_default_roi_centred_on_the_sensor():
    camera = opened({}, width=320, height=240, fps=25.0)
    try:
        d = camera.describe()
    finally:
        camera.close()
    assert d["roi"] == [(4096 - 320) // 2, (4096 - 240) // 2, 320, 240]  # the emulation's 4096x4096 sensor
    assert d["fps"] == 25.0 and d["pixel_format"] == "Mono8"


@pytest.mark.parametrize("options, needle", [
    ({"exposure": "100"}, "unknown option(s) exposure (known: exposure_us, gain, roi"),
    ({"exposure_us": "fast"}, "exposure_us='fast' is not a number"),
    ({"exposure_us": "-5"}, "exposure_us='-5' must be > 0"),
    ({"roi": "0,0,64"}, "roi='0,0,64': expected X,Y,W,H"),
    ({"pixel": "RGB8"}, "pixel='RGB8': rig takes Mono8, Mono10, Mono12, Mono16"),
    ({"trigger": "line9"}, "trigger='line9': expected one of off, software, line1"),
    ({"trigger": "software"}, "trigger=software needs fps"),
])
def test_bad_options_are_refused_before_the_camera_is_touched(options, needle):
    with pytest.raises(PylonSettingsError, match=None) as info:
        parse_options(options)
    assert needle in str(info.value)
    assert isinstance(info.value, ValueError)  # bad input: exit 2


@pytest.mark.parametrize("options, needle", [
    ({"exposure_us": "1e8"}, "exposure_us='1e8': the camera refuses ExposureTime=100000000.0"),
    ({"gain": "100"}, "gain='100': the camera refuses Gain=100.0"),
    ({"roi": "0,0,5000,10"}, "roi='0,0,5000,10': the camera refuses Width=5000"),
    ({"fps": "1e5"}, "fps='1e5': the camera refuses AcquisitionFrameRate=100000.0"),
    ({"image_file": "/nonexistent/marks.png"}, "image_file='/nonexistent/marks.png': no such file"),
])
def test_values_the_device_refuses_are_settings_errors(options, needle):
    camera = PylonCamera.from_spec(EMULATED, options, MonotonicClock())
    with pytest.raises(PylonSettingsError) as info:
        camera.open()
    assert needle in str(info.value), str(info.value)
    assert "range" in str(info.value) or "image_file" in options
    camera = opened({})  # the refused open released the device
    camera.close()


def test_no_such_serial_lists_what_is_there():
    with pytest.raises(CameraError, match=f"no camera with serial 1234 \\(found: {EMULATED}"):
        PylonCamera.from_spec("1234", {}, MonotonicClock()).open()
    with pytest.raises(PylonSettingsError, match="cannot share a virtual clock"):
        PylonCamera.from_spec("", {}, VirtualClock())


def test_device_stamps_are_monotonic_and_mapped_onto_the_host_clock():
    """The emulation stamps its ExposureEnd events with the host's monotonic clock in ns, so the
    true offset is 0 and the tracked one is the mapping's error."""
    camera = opened({"fps": "50"})
    try:
        frames, lags = [], []
        for _ in range(50):
            frames.append(camera.grab())
            lags.append(time.monotonic() - frames[-1].t)
        d = camera.describe()
    finally:
        camera.close()
    device_t = np.array([f.device_t for f in frames])
    t = np.array([f.t for f in frames])
    assert np.all(np.diff(device_t) > 0) and np.all(np.diff(t) > 0)
    assert np.median(np.diff(device_t)) == pytest.approx(0.02, rel=0.1)
    assert d["timestamps"] == {"source": "ExposureEnd event", "tick_hz": 1e9}
    offset = d["clock_offset"]["offset_s"]
    assert 0 <= offset < 1e-3 and d["clock_offset"]["samples"] == 50
    # mapped within 1 ms of the host clock from the first frame that arrived within 1 ms on (the
    # first frame's offset is that frame's delay, and a busy host delays a run of them), and never
    # off by more again: the estimate rises only by its slew
    error = t - device_t
    assert np.all(error >= 0)
    fast = int(np.argmax(error < 1e-3))
    assert error[fast] < 1e-3 and fast < 40, error
    assert error[fast:].max() < 1e-3
    assert min(lags) >= 0  # never stamped after it arrived


def test_failed_buffers_are_gaps_in_the_block_counter():
    camera = opened({"fps": "50"})
    try:
        seqs = [f.seq for f in grab(camera, 3)]
        camera.device.ForceFailedBufferCount.Value = 3
        camera.device.ForceFailedBuffer.Execute()  # the emulation's own fault injection
        seqs += [f.seq for f in grab(camera, 10)]
        d = camera.describe()
    finally:
        camera.close()
    assert gaps(seqs) == 3 == d["failed_buffers"]
    assert "incompletely grabbed" in d["last_failure"] and d["dropped"] == 0


def test_a_reader_too_slow_for_the_buffer_loses_frames_counted_by_the_camera():
    camera = opened({"fps": "50", "buffer": "0.1"})  # 5 frames of queue
    try:
        first = camera.grab()
        time.sleep(0.6)  # ~30 frames arrive meanwhile
        seqs = [first.seq] + [f.seq for f in grab(camera, 8)]
        d = camera.describe()
    finally:
        camera.close()
    assert d["buffer_frames"] == 5
    assert d["dropped"] >= 15
    assert gaps(seqs) == d["dropped"] and d["failed_buffers"] == 0
    assert seqs == sorted(seqs)


def test_block_ids_unwrap_across_a_16_bit_gige_wrap():
    assert unwrap_block_id(None, None, 7) == 7
    assert unwrap_block_id(7, 7, 9) == 9
    assert unwrap_block_id(65535, 65535, 1) == 65536  # 0 is never used
    assert unwrap_block_id(65534, 70000, 2) == 70003  # 65535 and 1 lost across the wrap
    assert unwrap_block_id(2**40, 2**40, 2**40 + 1) == 2**40 + 1


def test_software_trigger_fires_at_fps_and_a_line_trigger_waits_for_its_edge():
    camera = opened({"trigger": "software", "fps": "20"})
    try:
        frames = grab(camera, 6)
        d = camera.describe()
    finally:
        camera.close()
    assert d["trigger"] == {"mode": "On", "selector": "FrameStart", "source": "Software"}
    assert d["acquisition_fps"] is None  # no rate limit between triggers
    assert np.median(np.diff([f.device_t for f in frames])) == pytest.approx(0.05, rel=0.2)
    assert d["triggers"] >= len(frames)
    camera = opened({"trigger": "line1"})
    try:
        assert camera.describe()["trigger"]["source"] == "Line1"
        with pytest.raises(CameraError, match="no frame within 0.3 s"):
            camera.grab(timeout=0.3)
    finally:
        camera.close()


def test_a_camera_pulled_mid_run_is_a_camera_error():
    """The emulation has no device removal; destroying the device under the driver (what pylon
    does when it is lost) stops its grabbing the same way."""
    camera = opened({"fps": "50"})
    try:
        grab(camera, 3)
        threading.Timer(0.1, camera.device.DestroyDevice).start()
        with pytest.raises(CameraError, match=f"pylon:{EMULATED}: stopped grabbing .* after \\d+ frames"):
            for _ in range(500):
                camera.grab(timeout=2.0)
    finally:
        camera.close()
    camera.close()  # idempotent


PROTOCOL = '''
"""A short translation for the pylon test: 96x72 px at 20 fps."""
from rig.profiles import constant, dwell, ramp
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um, um_s

V = um_s(6, 0, 0)
PROTOCOL = Protocol(
    name="pylon_translation",
    start=um(44, 50, 50),
    settle=0.1,
    profile=dwell(0.3, name="hold") + ramp((0, 0, 0), V, accel=1e-3, name="accelerate")
    + constant(V, 0.5, name="forward") + ramp(V, (0, 0, 0), accel=1e-3, name="decelerate"),
    capture=Capture(width=96, height=72, fps=20.0, scale=2.0e6, look_at=um(50, 50), marker_radius_px=4.0),
    estimator=EstimatorSpec("smo", model="translation", settings={"tau_p": 0.1}),
)
'''


@pytest.fixture(scope="module")
def protocol(tmp_path_factory):
    """The protocol, after one run of it on the simulated camera: that compiles the estimator's
    kernels in this process (from a cold numba cache the first frame takes seconds, holding the
    GIL, and a real-time camera loses the frames meanwhile)."""
    folder = tmp_path_factory.mktemp("protocol")
    path = folder / "pylon_translation.py"
    path.write_text(PROTOCOL)
    assert main(["run", str(path), "--out", str(folder / "warm-up.mcap"), "--plot", str(folder / "w.png")]) == 0
    return path


def run(protocol, out, camera_spec: str) -> int:
    return main(["run", str(protocol), "--camera", camera_spec, "--out", str(out),
                 "--plot", str(out.with_suffix(".png"))])


def test_rig_run_logs_the_pylon_frames_their_counter_and_the_camera(protocol, marks_png, tmp_path):
    out = tmp_path / "run.mcap"
    assert run(protocol, out, f"pylon:{EMULATED}?image_file={marks_png}&exposure_us=1000") == 0
    with LogReader(out) as reader:
        frames = list(reader.frames())
        camera = reader.metadata()["hardware"]["camera"]
        events = [m["message"] for _, m in reader.messages("/events")]
        device_t = [m.get("device_t") for _, m in reader.messages("/features")]
        after_end = reader.metadata()["capture_path"]["after_end"]  # logged images, never tracked
    assert camera["driver"] == "pylon" and camera["model"] == "Emulation"
    assert camera["roi"][2:] == [96, 72] and camera["fps"] == 20.0 and camera["exposure_s"] == 1e-3
    assert "clock_offset" in camera and camera["timestamps"]["tick_hz"] == 1e9
    duration = 0.3 + 0.5 + 2 * 0.006 + 0.2 + 0.2  # profile + lead + tail
    assert len(frames) == pytest.approx(duration * 20, abs=3)
    seqs = [f.seq for f in frames]
    assert seqs == sorted(set(seqs))
    # publish_time is the exposure's wall time, as log_time (f.t, mapped by the driver's clock
    # offset); the camera's own stamp of each exposure is in its /features record
    assert all(f.device_t is None for f in frames)
    assert after_end >= 1 and len(device_t) == len(frames) - after_end and all(d is not None for d in device_t) and np.all(np.diff(device_t) > 0)
    assert all(f.image.shape == (72, 96) for f in frames)
    assert not any("dropped before seq" in e for e in events), events


def test_rig_run_with_a_refused_setting_exits_2(protocol, tmp_path, capsys):
    out = tmp_path / "refused.mcap"
    capsys.readouterr()
    assert run(protocol, out, f"pylon:{EMULATED}?exposure_us=1e8") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exposure_us='1e8': the camera refuses" in err[0], err
    assert not out.exists()  # refused before the log and before anything moved
    assert run(protocol, out, f"pylon:{EMULATED}?colour=1") == 2


def test_rig_run_with_the_camera_pulled_exits_1_with_a_finished_log(protocol, marks_png, tmp_path,
                                                                     monkeypatch):
    opens = []
    real_open = PylonCamera.open

    def open_then_pull(self):
        real_open(self)
        callers = [frame.function for frame in inspect.stack()[1:8]]
        if "run" in callers and "_look_at_start" not in callers:  # the run's open, not a look before motion
            opens.append(self)
            threading.Timer(0.5, self.device.DestroyDevice).start()

    monkeypatch.setattr(PylonCamera, "open", open_then_pull)
    out = tmp_path / "pulled.mcap"
    assert run(protocol, out, f"pylon:{EMULATED}?image_file={marks_png}") == 1
    with LogReader(out) as reader:
        assert reader.complete
        frames = list(reader.frames())
        events = [m["message"] for _, m in reader.messages("/events")]
    assert 3 <= len(frames) < 25
    assert any("run aborted: CameraError" in e and "stopped grabbing" in e for e in events), events


def test_rig_run_fired_by_the_pi_stage_logs_each_frame_at_its_edge(protocol, marks_png, tmp_path, monkeypatch):
    """`--camera pylon?trigger=stage` over `rig sim pi`: the emulation's stand-in for the wire
    fires a software trigger at each edge of OUT1, and each frame's logged time is its edge's. Two
    failed buffers (gaps in BlockID) and one edge the camera never saw (a wire glitch, injected)
    are missing edge numbers: three frames dropped, every other one still at its own edge."""
    from simulators.pty_link import SimulatorProcess

    opens, wired = [], []
    real_open, real_edge = PylonCamera.open, PylonCamera._wire_edge

    def open_then_fail_buffers(self):
        real_open(self)
        opens.append(self)
        if len(opens) == 2:  # the run's open (the first is the check before anything moves)
            def fail_two():
                self.device.ForceFailedBufferCount.Value = 2
                self.device.ForceFailedBuffer.Execute()
            threading.Timer(0.9, fail_two).start()

    def glitch_once(self, camera):
        wired.append(len(wired))
        if len(wired) != 6 or len(opens) != 2:
            real_edge(self, camera)

    monkeypatch.setattr(PylonCamera, "open", open_then_fail_buffers)
    monkeypatch.setattr(PylonCamera, "_wire_edge", glitch_once)
    edges_file, out = tmp_path / "edges.txt", tmp_path / "fired.mcap"
    with SimulatorProcess("simulators.pi_gcs_sim", ["--trigger-log", str(edges_file)]) as sim:
        code = main(["run", str(protocol), "--stage", f"pi:{sim.pty}", "--realtime", "--out", str(out),
                     "--camera", f"pylon:{EMULATED}?image_file={marks_png}&exposure_us=1000&trigger=stage",
                     "--plot", str(out.with_suffix(".png"))])
    assert code in (0, 3)  # 3: the verdict counts the three drops
    edges = np.loadtxt(edges_file, ndmin=2)[:, 1]  # controller s of each rising edge of OUT1
    with LogReader(out) as reader:
        frames = list(reader.frames())
        camera = reader.metadata()["hardware"]["camera"]
        events = [m["message"] for _, m in reader.messages("/events")]
    assert camera["stage_trigger"]["wire"].startswith("software trigger") and camera["trigger"]["source"] == "Software"
    t, seq = np.array([f.t for f in frames]), np.array([f.seq for f in frames])
    assert len(frames) > 15 and np.all(np.diff(seq) > 0)
    assert gaps(list(seq)) == 3, seq  # two lost buffers, one edge without an exposure
    assert len([e for e in events if "dropped before seq" in e]) == 2, events  # the glitch, then the buffers
    fired = edges[seq] - edges[seq[0]]
    assert np.max(np.abs((t - t[0]) - fired)) < 10e-6
