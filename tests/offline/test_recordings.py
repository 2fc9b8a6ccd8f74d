"""Recordings that are not MCAP, written by other people's writers (tifffile, PyAV, h5py, OpenCV's
PNG writer), analysed as logs: a real image under a known translation gives the same RMSE and the
same verdict as the same frames in a ROS 2 MCAP log; bad files are one line and exit 2."""
from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import pytest

from rig.cli.main import main
from rig.log.recordings import RecordingReader, kind_of
from tests.helpers import known_motion as km
from tests.helpers.foreign_scenes import T, analyze, theta_for, worst, write_ros2

tifffile = pytest.importorskip("tifffile")
SIZE = (320, 240)
MODEL = "translation"


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    theta = theta_for(MODEL, SIZE[0])
    return km.texture_frames("camera", theta, km.Look(width=SIZE[0], height=SIZE[1]), T)


def score(path, tmp_path, capsys, *extra) -> tuple[float, str]:
    t, est, printed = analyze(path, tmp_path, capsys, MODEL, SIZE, *extra)
    return worst(MODEL, theta_for(MODEL, SIZE[0]), t, est), printed


@pytest.fixture(scope="module")
def mcap_score(frames, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mcap")
    path = tmp / "same.mcap"
    write_ros2(path, frames)

    class Cap:  # analyze() needs capsys only to clear and read; a module fixture has none
        def readouterr(self):
            return type("R", (), {"out": "", "err": ""})()
    t, est, _ = analyze(path, tmp, Cap(), MODEL, SIZE)
    return worst(MODEL, theta_for(MODEL, SIZE[0]), t, est)


def write_ome(path: Path, frames, times) -> None:
    stack = np.stack(frames)
    tifffile.imwrite(path, stack, ome=True, metadata={
        "axes": "TYX", "PhysicalSizeX": 0.5, "PhysicalSizeXUnit": "µm", "PhysicalSizeY": 0.5,
        "Plane": {"DeltaT": [float(t) for t in times], "DeltaTUnit": ["s"] * len(times)}})


def test_ome_tiff_by_tifffile_same_rmse_as_mcap(frames, mcap_score, tmp_path, capsys):
    path = tmp_path / "stack.ome.tif"
    write_ome(path, frames, T)
    assert kind_of(path) == "tiff"
    reader = RecordingReader(path)
    assert [f.t for f in reader.frames()][:3] == pytest.approx(list(T[:3] - T[0]))
    assert reader.frame_time_source == "OME DeltaT"
    assert reader.metadata()["recording"]["pixel_size_m"] == pytest.approx(0.5e-6)
    error, printed = score(path, tmp_path, capsys)
    assert "verdict: trustworthy" in printed
    assert "pixel size of 0.5 um" in printed  # offered; --scale given overrides it
    assert error == pytest.approx(mcap_score, rel=0.05, abs=0.05)


def test_micromanager_elapsed_times_are_the_frame_times(frames, tmp_path):
    path = tmp_path / "mm.tif"
    with tifffile.TiffWriter(path) as tif:
        for k, image in enumerate(frames):
            tif.write(image, extratags=[(51123, "s", 0, json.dumps({"ElapsedTime-ms": 1000 * T[k] + 7.0}), True)])
    reader = RecordingReader(path)
    times = [f.t for f in reader.frames()]
    assert reader.frame_time_source == "Micro-Manager ElapsedTime-ms"
    assert times == pytest.approx(list(T - T[0]), abs=1e-9)


def test_imagej_hyperstack_of_two_channels_asks_which(frames, tmp_path, capsys):
    path = tmp_path / "hyper.tif"
    stack = np.stack([np.stack([f, 255 - f]) for f in frames])  # T C Y X
    tifffile.imwrite(path, stack, imagej=True, metadata={"axes": "TCYX", "finterval": 1 / km.FPS})
    assert main(["analyze", str(path), "--scale", "1e6", "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert "channel" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    reader = RecordingReader(f"{path}?channel=0")
    first = next(reader.frames())
    assert np.array_equal(first.image, frames[0])


def test_twelve_bit_stack_and_nominal_fps(frames, tmp_path):
    path = tmp_path / "raw12.tif"
    tifffile.imwrite(path, np.stack(frames).astype(np.uint16) * 16)  # 12-bit data in 16 bits, no times
    with pytest.raises(Exception, match="fps"):
        next(RecordingReader(path).frames())
    reader = RecordingReader(f"{path}?fps=30")
    got = list(reader.frames())
    assert reader.frame_time_source.startswith("nominal")
    assert got[1].t == pytest.approx(1 / 30)
    assert np.abs(got[0].image.astype(int) - frames[0]).max() <= 1


def test_png_folder_in_natural_order(frames, mcap_score, tmp_path, capsys):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, image in enumerate(frames):
        cv2.imwrite(str(folder / f"img{k}.png"), image)  # img2 before img10: natural order
    error, printed = score(Path(f"{folder}?fps={km.FPS}"), tmp_path, capsys)
    assert error == pytest.approx(mcap_score, rel=0.05, abs=0.05)
    assert "verdict: trustworthy" in printed and "frame times are nominal" in printed
    flagged, printed = score(folder, tmp_path, capsys, "--fps", str(km.FPS), "--overwrite")  # the same option
    assert flagged == error and "frame times are nominal" in printed


def test_times_that_repeat_go_back_or_jump_are_treated_as_a_logs(frames, tmp_path, capsys):
    """A times file (or a file's own times) with a repeated stamp, two frames swapped and a 0.5 s
    gap: put back in order, the repeat dropped, the gap a stall the verdict names (exit 3)."""
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, image in enumerate(frames):
        cv2.imwrite(str(folder / f"img{k}.png"), image)
    t = [k / km.FPS for k in range(len(frames))]
    t[40] = t[39]  # repeated
    t[80], t[81] = t[81], t[80]  # backwards
    t[120:] = [x + 0.5 for x in t[120:]]  # a gap
    times = tmp_path / "times.csv"
    times.write_text("".join(f"{x:.6f}\n" for x in t))
    capsys.readouterr()
    code = main(["analyze", f"{folder}?times={times}", "--scale", "1", "--center", "160,120", "--model", MODEL,
                 "--csv", str(tmp_path / "est.csv")])
    out = capsys.readouterr()
    assert code == 3, out.err
    assert f"{len(frames) - 1} frames" in out.out  # the repeat dropped
    assert "1 frame(s) stamped earlier than the frame before them: put back in time order" in out.out
    assert "1 frame(s) repeat an earlier frame's stamp: dropped" in out.out
    assert "frames stalled for 533 ms at t=4.50 s" in out.out and "Traceback" not in out.err
    stamps = np.loadtxt(tmp_path / "est.csv", delimiter=",", skiprows=1, usecols=0)
    assert np.all(np.diff(stamps) > 0)  # in time order, none twice


def test_hdf5_dataset_listed_when_several(frames, tmp_path, capsys):
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "det.h5"
    with h5py.File(path, "w") as f:
        f["/entry/data/data"] = np.stack(frames)
        f["/entry/dark"] = np.zeros((2, 8, 8), np.uint8)
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "/entry/data/data" in err and "/entry/dark" in err
    reader = RecordingReader(f"{path}?dataset=/entry/data/data&fps=30")
    assert sum(1 for _ in reader.frames()) == len(frames)


def test_video_by_pyav_keeps_its_timestamps(frames, mcap_score, tmp_path, capsys):
    av = pytest.importorskip("av")
    path = tmp_path / "clip.mkv"
    with av.open(str(path), "w") as container:
        stream = container.add_stream("ffv1", rate=30)  # lossless: the same pixels as the MCAP log
        stream.width, stream.height, stream.pix_fmt = SIZE[0], SIZE[1], "gray"
        for image in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="gray")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    assert kind_of(path) == "video"
    reader = RecordingReader(path)
    got = list(reader.frames())
    assert len(got) == len(frames)
    assert np.array_equal(got[5].image, frames[5])
    assert got[30].t == pytest.approx(1.0, abs=1e-3)
    error, printed = score(path, tmp_path, capsys)
    assert "verdict: trustworthy" in printed and "nominal" not in printed
    assert error == pytest.approx(mcap_score, rel=0.05, abs=0.05)


def write_video(path: Path, frames, stamps=None) -> None:
    """ffv1 (lossless) by PyAV; with `stamps` (s) each frame's pts on a 1 ms clock: variable rate."""
    av = pytest.importorskip("av")
    with av.open(str(path), "w") as container:
        stream = container.add_stream("ffv1", rate=30)
        stream.width, stream.height, stream.pix_fmt = frames[0].shape[1], frames[0].shape[0], "gray"
        if stamps is not None:
            stream.time_base = stream.codec_context.time_base = Fraction(1, 1000)
        for k, image in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(image, format="gray")
            if stamps is not None:
                frame.pts, frame.time_base = round(stamps[k] * 1000), Fraction(1, 1000)
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def test_variable_frame_rate_video_keeps_each_frames_time(mcap_score, tmp_path, capsys):
    theta = theta_for(MODEL, SIZE[0])
    jitter = np.random.default_rng(3).uniform(-0.006, 0.006, len(T))  # a free-running camera's clock
    stamps = np.arange(len(T)) / km.FPS + np.r_[0.0, jitter[1:]]
    frames = km.texture_frames("camera", theta, km.Look(width=SIZE[0], height=SIZE[1]), stamps)
    path = tmp_path / "vfr.mkv"
    write_video(path, frames, stamps)
    assert [f.t for f in RecordingReader(path).frames()] == pytest.approx(list(stamps), abs=1e-3)
    error, printed = score(path, tmp_path, capsys)
    assert "verdict: trustworthy" in printed
    assert error == pytest.approx(mcap_score, rel=0.25, abs=0.1)  # other instants of the same motion


def test_corrupt_video_packet_is_a_note_not_a_traceback(frames, tmp_path):
    path = tmp_path / "bad.mkv"
    write_video(path, frames[:40])
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + len(data) // 8] = b"\xab" * (len(data) // 8)
    path.write_bytes(bytes(data))
    reader = RecordingReader(path)
    got = list(reader.frames())
    assert 0 < len(got) < 40
    assert any("corrupt packet" in line for line in reader.losses)


def test_mixed_frame_sizes_are_skipped_with_a_note(frames, tmp_path):
    folder = tmp_path / "mixed"
    folder.mkdir()
    for k, image in enumerate(frames[:6]):
        cv2.imwrite(str(folder / f"f{k}.png"), image if k != 3 else image[:100, :100])
    reader = RecordingReader(f"{folder}?fps=30")
    assert [f.seq for f in reader.frames()] == [0, 1, 2, 4, 5]
    assert any("frame 3 is 100x100" in line for line in reader.losses)


def test_four_channel_file_without_channel_is_one_line_exit_2(frames, tmp_path, capsys):
    path = tmp_path / "four.ome.tif"
    tifffile.imwrite(path, np.stack([np.stack([f] * 4) for f in frames[:5]]), ome=True, metadata={"axes": "TCYX"})
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "4 planes along 'C'" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert main(["info", str(path), "--channel", "2", "--fps", "10"]) == 0


def test_declared_size_over_the_caps_is_refused_before_decoding(tmp_path, capsys, monkeypatch):
    from rig.log import reader_caps

    path = tmp_path / "big.tif"
    tifffile.imwrite(path, np.zeros((2, 64, 80), np.uint8))
    monkeypatch.setattr(reader_caps, "MAX_IMAGE_SIDE", 32)
    assert main(["info", str(path), "--fps", "1"]) == 2
    assert "over the caps" in capsys.readouterr().err


@pytest.mark.parametrize("make,expect", [
    (lambda p: p.write_bytes(b"II*\x00" + b"\x00" * 20), "TIFF"),        # a TIFF cut short
    (lambda p: p.write_bytes(b"not a recording at all"), "not a log or a recording"),
])
def test_bad_files_are_one_line_and_exit_2(make, expect, tmp_path, capsys):
    path = tmp_path / "bad.tif"
    make(path)
    assert main(["analyze", str(path), "--scale", "1e6", "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert expect in err and "Traceback" not in err


def test_empty_folder_is_exit_2(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["analyze", str(tmp_path / "empty"), "--jobs", "1"]) == 2
    assert "no .mcap logs and no images" in capsys.readouterr().err


@pytest.fixture
def short_recording(frames, tmp_path) -> str:
    """The frames as an OpenCV PNG folder, with its frame rate on the path: what each command reads."""
    folder = tmp_path / "short"
    folder.mkdir()
    for k, image in enumerate(frames):
        cv2.imwrite(str(folder / f"frame_{k}.png"), image)
    return f"{folder}?fps={km.FPS}"


CALIBRATED = ["--scale", "1e6", "--center", f"{(SIZE[0] - 1) / 2},{(SIZE[1] - 1) / 2}", "--jobs", "1"]


@pytest.mark.parametrize("command", [
    pytest.param(["sweep", "--set", "tau_p=0.1,0.2", *CALIBRATED], marks=pytest.mark.slow),
    pytest.param(["compare", "--estimators", "smo,kalman", *CALIBRATED], marks=pytest.mark.slow),
    pytest.param(["report", *CALIBRATED[:-2]], marks=pytest.mark.slow),
    ["info", "--json"],
])
def test_each_offline_command_reads_a_recording(command, frames, short_recording, tmp_path, capsys):
    name, *rest = command
    out = ["-o", str(tmp_path / "r.html")] if name == "report" else []
    assert main([name, short_recording, *rest, *out]) == 0, capsys.readouterr().err
    printed = capsys.readouterr()
    if name == "info":
        info = json.loads(printed.out)
        assert info["summary"]["messages"] == len(frames)
        assert info["metadata"]["recording"]["format"] == f"folder of {len(frames)} images"
    elif name == "report":
        assert "frame times are nominal" in (tmp_path / "r.html").read_text()
    else:
        assert "smo" in printed.out


def test_play_live_replays_a_recording(frames, short_recording, capsys):
    assert main(["play", short_recording, "--speed", "100", "--live", "127.0.0.1:0"]) == 0
    assert f"{len(frames)} messages" in capsys.readouterr().err


def test_rig_open_reads_a_recording(frames, short_recording):
    import rig

    run = rig.open(short_recording)
    assert not run.is_rig_log
    assert run.metadata["recording"]["format"] == f"folder of {len(frames)} images"
    assert len(list(run.frames())) == len(frames)
