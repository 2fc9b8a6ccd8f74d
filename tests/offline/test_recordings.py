"""Recordings that are not MCAP, written by other people's writers (tifffile, PyAV, h5py, OpenCV's
PNG writer), analysed as logs: a real image under a known translation gives the same RMSE and the
same verdict as the same frames in a ROS 2 MCAP log; bad files are one line and exit 2."""
from __future__ import annotations

import contextlib
import io
import json
import re
import struct
import sys
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import pytest

from rig.cli.main import main
from rig.log.recordings import RecordingReader, kind_of
from tests.helpers import known_motion as km
from tests.helpers.foreign_scenes import T, analyze, theta_for, worst, write_ros2
from tests.helpers.nd2_files import write_nd2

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


class _Capture:
    """capsys for a module fixture (which has none): what main prints, read as capsys reads it."""

    def __init__(self) -> None:
        self.out, self.err = io.StringIO(), io.StringIO()

    def readouterr(self):
        out, err = self.out.getvalue(), self.err.getvalue()
        self.out.seek(0), self.out.truncate(), self.err.seek(0), self.err.truncate()
        return type("R", (), {"out": out, "err": err})()


@pytest.fixture(scope="module")
def mcap_run(frames, tmp_path_factory) -> tuple[float, str]:
    """(worst error, verdict word) of the same frames in a ROS 2 MCAP log: what each recording must match."""
    tmp = tmp_path_factory.mktemp("mcap")
    path = tmp / "same.mcap"
    write_ros2(path, frames)
    cap = _Capture()
    with contextlib.redirect_stdout(cap.out), contextlib.redirect_stderr(cap.err):
        t, est, printed = analyze(path, tmp, cap, MODEL, SIZE)
    return worst(MODEL, theta_for(MODEL, SIZE[0]), t, est), verdict_of(printed)


@pytest.fixture(scope="module")
def mcap_score(mcap_run) -> float:
    return mcap_run[0]


def verdict_of(printed: str) -> str:
    found = re.search(r"verdict: (\w[\w-]*)", printed)
    assert found, printed
    return found.group(1)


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
    pytest.importorskip("av")
    path = tmp_path / "clip.mkv"
    write_video(path, frames)  # ffv1, lossless: the same pixels as the MCAP log
    assert kind_of(path) == "video"
    reader = RecordingReader(path)
    got = list(reader.frames())
    assert len(got) == len(frames)
    assert np.array_equal(got[5].image, frames[5])
    assert got[30].t == pytest.approx(1.0, abs=1e-3)
    error, printed = score(path, tmp_path, capsys)
    assert "verdict: trustworthy" in printed and "nominal" not in printed
    assert error == pytest.approx(mcap_score, rel=0.05, abs=0.05)


def write_video(path: Path, frames, stamps=None, codec: str = "ffv1", pix_fmt: str = "gray", rate=30,
                options: dict | None = None) -> None:
    """The gray frames as a video by PyAV, ffv1 (lossless) unless told; with `stamps` (s) each
    frame's pts on a 1 ms clock: variable rate."""
    av = pytest.importorskip("av")
    with av.open(str(path), "w") as container:
        stream = container.add_stream(codec, rate=rate, options=options or {})
        stream.width, stream.height, stream.pix_fmt = frames[0].shape[1], frames[0].shape[0], pix_fmt
        if stamps is not None:
            stream.time_base = stream.codec_context.time_base = Fraction(1, 1000)
        for k, image in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(image, format="gray")
            if pix_fmt != "gray":
                frame = frame.reformat(format=pix_fmt)
            if stamps is not None:
                frame.pts, frame.time_base = round(stamps[k] * 1000), Fraction(1, 1000)
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def test_variable_frame_rate_video_keeps_each_frames_time(mcap_score, tmp_path, capsys):
    """Frames at a free-running camera's instants: each keeps its own time, and the analysis is
    that of the same frames at the same instants in MCAP (and near the regular-rate one)."""
    theta = theta_for(MODEL, SIZE[0])
    jitter = np.random.default_rng(3).uniform(-0.006, 0.006, len(T))  # a free-running camera's clock
    stamps = np.arange(len(T)) / km.FPS + np.r_[0.0, jitter[1:]]
    frames = km.texture_frames("camera", theta, km.Look(width=SIZE[0], height=SIZE[1]), stamps)
    path = tmp_path / "vfr.mkv"
    write_video(path, frames, stamps)
    assert [f.t for f in RecordingReader(path).frames()] == pytest.approx(list(stamps), abs=1e-3)
    error, printed = score(path, tmp_path, capsys)
    twin = tmp_path / "vfr.mcap"
    write_ros2(twin, frames, np.round(stamps, 3))  # the video's 1 ms clock
    (tmp_path / "est.csv").unlink()
    same, twin_printed = score(twin, tmp_path, capsys)
    assert error == pytest.approx(same, rel=0.05, abs=0.05)
    assert verdict_of(printed) == verdict_of(twin_printed) == "trustworthy"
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


def write_imagej(path: Path, frames) -> str:
    tifffile.imwrite(path, np.stack(frames), imagej=True, metadata={"axes": "TYX", "finterval": 1 / km.FPS})
    return str(path)


def write_micromanager(path: Path, frames) -> str:
    with tifffile.TiffWriter(path) as tif:
        for k, image in enumerate(frames):
            tif.write(image, extratags=[(51123, "s", 0, json.dumps({"ElapsedTime-ms": 1000 * T[k] + 7.0}), True)])
    return str(path)


def write_hdf5(path: Path, frames) -> str:
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as f:
        f.create_dataset("/entry/data/data", data=np.stack(frames), chunks=(1, *frames[0].shape))
    return f"{path}?fps={km.FPS}"


@pytest.mark.parametrize("write, name, source", [
    (write_imagej, "hyper.tif", "ImageJ finterval (nominal)"),
    (write_micromanager, "mm.tif", "Micro-Manager ElapsedTime-ms"),
    (write_hdf5, "det.h5", "nominal (fps given, not measured)"),
])
def test_each_writer_gives_the_rmse_and_verdict_of_the_same_frames_in_mcap(write, name, source, frames, mcap_run,
                                                                           tmp_path, capsys):
    spec = write(tmp_path / name, frames)
    reader = RecordingReader(spec)
    assert sum(1 for _ in reader.frames()) == len(frames) and reader.frame_time_source == source
    error, printed = score(Path(spec), tmp_path, capsys)
    assert error == pytest.approx(mcap_run[0], rel=0.05, abs=0.05)
    assert verdict_of(printed) == mcap_run[1]


def test_the_verdicts_of_ome_video_and_folder_are_the_mcap_ones(frames, mcap_run, tmp_path, capsys):
    """The same word as the MCAP log's verdict, not only 'trustworthy' (the tests above check the RMSE)."""
    ome = tmp_path / "s.ome.tif"
    write_ome(ome, frames, T)
    video = tmp_path / "v.mkv"
    write_video(video, frames, T - T[0])
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, image in enumerate(frames):
        cv2.imwrite(str(folder / f"f{k}.png"), image)
    for spec in (ome, video, Path(f"{folder}?fps={km.FPS}")):
        _, printed = score(spec, tmp_path, capsys, "--overwrite")
        assert verdict_of(printed) == mcap_run[1], spec


def test_truncated_tiff_reads_its_whole_frames_with_a_note(frames, tmp_path, capsys):
    """A Micro-Manager-style stack cut in half (a copy stopped): the whole frames before the cut
    are analysed with their own times and a note says the rest is lost; one line of rig, no
    library log lines. A contiguous OME stack cut in half keeps only what its pages still point to."""
    full = tmp_path / "mm.tif"
    write_micromanager(full, frames)
    data = full.read_bytes()
    cut = tmp_path / "cut.tif"
    cut.write_bytes(data[:len(data) // 2])
    reader = RecordingReader(cut)
    got = list(reader.frames())
    assert len(frames) // 2 - 2 <= len(got) < len(frames)
    assert [f.t for f in got] == pytest.approx(list(T[:len(got)] - T[0]), abs=1e-9)
    assert reader.frame_time_source == "Micro-Manager ElapsedTime-ms"
    assert np.array_equal(got[-1].image, frames[len(got) - 1])
    capsys.readouterr()
    code = main(["analyze", str(cut), "--scale", "1e6", "--center", "159.5,119.5", "--model", MODEL,
                 "--jobs", "1", "--csv", str(tmp_path / "cut.csv")])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "the TIFF is cut short or damaged" in out.out and f"its {len(got)} whole frame(s) read" in out.out
    assert "Traceback" not in out.err and "tifffile" not in out.err
    ome = tmp_path / "s.ome.tif"
    write_ome(ome, frames, T)
    data = ome.read_bytes()
    ome.write_bytes(data[:len(data) // 2])
    assert main(["info", str(ome), "--fps", "30"]) == 0
    out = capsys.readouterr()
    assert "the TIFF is cut short or damaged" in out.out and "Traceback" not in out.err


def test_corrupt_video_packet_through_analyze_is_a_note(frames, tmp_path, capsys):
    """8 kB overwritten mid-file: the packet the decoder refuses is skipped with a note, the frame
    count says one is gone, and the exit code is the verdict's (FFV1 has no checksum here, so the
    frames decoded from damaged data are the verdict's to judge: today they make it exit 3)."""
    path = tmp_path / "bad.mkv"
    write_video(path, frames)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 8192] = b"\xab" * 8192
    path.write_bytes(bytes(data))
    capsys.readouterr()
    code = main(["analyze", str(path), "--scale", "1e6", "--center", "159.5,119.5", "--model", MODEL, "--jobs", "1"])
    out = capsys.readouterr()
    assert f"{len(frames) - 1} frames" in out.out and "note: a corrupt packet of the video was skipped" in out.out
    assert code == (0 if "verdict: trustworthy" in out.out else 3), out.err
    assert "Traceback" not in out.err


def _mkv_declaring_width(path: Path, frames, width: int) -> None:
    """An FFV1 MKV whose track header says `width` px (EBML PixelWidth, 2 bytes) while its packets hold 320."""
    write_video(path, frames)
    data = bytearray(path.read_bytes())
    at = data.find(bytes([0xB0, 0x82]) + SIZE[0].to_bytes(2, "big"))
    assert at > 0
    data[at + 2:at + 4] = width.to_bytes(2, "big")
    path.write_bytes(bytes(data))


def _tiff_declaring(path: Path, width: int, height: int) -> None:
    """A small zlib TIFF whose tags say width x height: the pixel data is a few bytes."""
    tifffile.imwrite(path, np.zeros((2, 64, 80), np.uint8), compression="zlib")
    data = bytearray(path.read_bytes())
    with tifffile.TiffFile(path) as tif:
        for page in tif.pages:
            for tag, value in (("ImageWidth", width), ("ImageLength", height)):
                item = page.tags[tag]
                fmt = "<I" if item.dtype == 4 else "<H"
                data[item.valueoffset:item.valueoffset + (4 if fmt == "<I" else 2)] = struct.pack(fmt, value)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("kind", ["tiff", "hdf5", "video", "nd2"])
def test_bombs_are_refused_from_their_declared_size(kind, frames, tmp_path, capsys):
    """Each format's header claims 60000 px a side over a few bytes of data: refused by the size
    caps before a pixel is decoded (the real caps, not lowered), one line, exit 2."""
    if kind == "tiff":
        path = tmp_path / "bomb.tif"
        _tiff_declaring(path, 60000, 60000)
    elif kind == "hdf5":
        h5py = pytest.importorskip("h5py")
        path = tmp_path / "bomb.h5"
        with h5py.File(path, "w") as f:  # chunks never written take no room: 7 GB declared, a few kB on disk
            f.create_dataset("/entry/data/data", shape=(2, 60000, 60000), dtype=np.uint8, chunks=(1, 256, 256))
        assert path.stat().st_size < 1 << 20
    elif kind == "video":
        path = tmp_path / "bomb.mkv"
        _mkv_declaring_width(path, frames[:3], 60000)
    else:
        pytest.importorskip("nd2")
        path = tmp_path / "bomb.nd2"
        write_nd2(path, np.stack(frames[:2]), T[:2], 0.5, declared=(60000, 60000))
    assert main(["analyze", str(path), "--fps", "30", "--scale", "1e6", "--center", "1,1", "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert "over the caps" in err and "60000" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.fixture(scope="module", params=["3.0", "2.0"])
def nd2_file(request, frames, tmp_path_factory) -> tuple[Path, np.ndarray]:
    """The known motion as a 12-bit camera's counts in an ND2 (tests/helpers/nd2_files.py, written
    to the format's layout: no tool here writes ND2), 0.5 um pixels, the MCAP log's times; version
    3.0 (CLx-lite metadata, the current form) and 2.0 (XML metadata, older files)."""
    pytest.importorskip("nd2")
    path = tmp_path_factory.mktemp("nd2") / f"run{request.param}.nd2"
    stack = np.stack(frames).astype(np.uint16) * 16
    write_nd2(path, stack, T, 0.5, significant_bits=12, version=request.param)
    return path, stack


def test_nd2_file_is_what_the_nd2_package_reads(nd2_file, frames):
    """The third-party reader (not rig) sees the frames, their times and the pixel size written."""
    nd2 = pytest.importorskip("nd2")
    path, stack = nd2_file
    with nd2.ND2File(path) as f:
        assert f.version == tuple(int(v) for v in path.stem[3:].split(".")) and not f.is_legacy
        assert dict(f.sizes) == {"T": len(frames), "Y": SIZE[1], "X": SIZE[0]} and f.dtype == np.uint16
        assert np.array_equal(f.asarray(), stack)
        assert [e["Time [s]"] for e in f.events(orient="records")] == pytest.approx(list(T), abs=1e-12)
        assert f.voxel_size().x == pytest.approx(0.5) and f.metadata.channels[0].volume.axesCalibrated[0]
        assert f.attributes.bitsPerComponentSignificant == 12
        assert f.frame_metadata(7).channels[0].time.relativeTimeMs == pytest.approx(1e3 * T[7])
        assert f.text_info["description"] == f"Dimensions: T({len(frames)})"


def test_nd2_analysed_as_the_same_frames_in_mcap(nd2_file, frames, mcap_run, tmp_path, capsys):
    path, _ = nd2_file
    assert kind_of(path) == "nd2"
    reader = RecordingReader(path)
    got = list(reader.frames())
    assert reader.frame_time_source == "ND2 frame times"
    assert [f.t for f in got] == pytest.approx(list(T - T[0]), abs=1e-9)
    assert max(int(np.abs(f.image.astype(int) - frames[k]).max()) for k, f in enumerate(got)) <= 1
    assert reader.metadata()["recording"]["pixel_size_m"] == pytest.approx(0.5e-6)
    error, printed = score(path, tmp_path, capsys)
    assert error == pytest.approx(mcap_run[0], rel=0.05, abs=0.05)
    assert verdict_of(printed) == mcap_run[1] and "nominal" not in printed
    assert "the file gives a pixel size of 0.5 um: --scale given overrides it" in printed


def test_nd2_pixel_size_is_the_default_scale_with_its_note(nd2_file, tmp_path, capsys):
    """Only --center given: the file's 0.5 um pixels are the calibration's scale (2e6 px/m) and a
    note says so; --scale given wins. (Estimates are px/s either way: the scale calibrates the
    expected values and the markers, so the calibration itself is what is checked.)"""
    from rig.offline.analysis import AnalysisOptions, read_context

    path, _ = nd2_file
    center = f"{(SIZE[0] - 1) / 2},{(SIZE[1] - 1) / 2}"
    with RecordingReader(path) as reader:
        assert read_context(reader, AnalysisOptions(center=center)).calibration.scale == pytest.approx(2e6)
        assert read_context(reader, AnalysisOptions(scale=1e6, center=center)).calibration.scale == pytest.approx(1e6)
    capsys.readouterr()
    assert main(["analyze", str(path), "--center", center, "--model", MODEL, "--jobs", "1"]) == 0
    printed = capsys.readouterr().out
    assert "note: the file gives a pixel size of 0.5 um: used as the scale (2e+06 px/m)" in printed
    assert main(["analyze", str(path), "--scale", "1e6", "--model", MODEL, "--jobs", "1"]) == 2  # no centre: no scale
    assert "--center" in capsys.readouterr().err


def test_nd2_z_stack_picks_a_plane_with_its_own_times(frames, tmp_path, capsys):
    """T x Z, each plane acquired 4 ms after the one before: ?z=1 gives plane 1's frames at plane
    1's times (NIS-Elements' per-plane times, not per time point); no --z is one line, exit 2."""
    pytest.importorskip("nd2")
    path = tmp_path / "tz.nd2"
    n = 12
    stack = np.stack([np.stack([f, 255 - f]) for f in frames[:n]])  # T Z Y X, uint8
    times = np.array([[T[k] + 0.004 * z for z in range(2)] for k in range(n)])
    write_nd2(path, stack, times, 0.65)
    assert main(["info", str(path), "--fps", "30"]) == 2
    err = capsys.readouterr().err
    assert "2 planes along 'Z'" in err and "?z=N" in err and len(err.strip().splitlines()) == 1
    reader = RecordingReader(f"{path}?z=1")
    got = list(reader.frames())
    assert [f.t for f in got] == pytest.approx(list(times[:, 1] - times[0, 1]), abs=1e-9)
    assert all(np.array_equal(f.image, 255 - frames[k]) for k, f in enumerate(got))
    assert reader.metadata()["recording"] == {"format": "ND2", "axes": "TZYX", "pixel_size_m": pytest.approx(0.65e-6),
                                              "path": str(path), "frames": n}


def test_nd2_cut_short_is_one_line_exit_2(nd2_file, tmp_path, capsys):
    """An ND2's chunk map is its last chunk: a copy cut short has none, and rig says so in one line."""
    path, _ = nd2_file
    cut = tmp_path / "cut.nd2"
    cut.write_bytes(path.read_bytes()[:200_000])
    assert kind_of(cut) == "nd2"
    assert main(["analyze", str(cut), "--scale", "1e6", "--center", "1,1", "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert "not a readable ND2 file" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("name, codec, pix_fmt, options", [
    ("raw.avi", "rawvideo", "gray", {}),                # a camera viewer's raw AVI: the same pixels
    ("h264.mp4", "libx264", "yuv420p", {"crf": "18"}),  # the usual export: lossy
    ("h264.mov", "libx264", "yuv420p", {"crf": "18"}),
])
def test_avi_mp4_mov_by_pyav(name, codec, pix_fmt, options, frames, tmp_path, capsys):
    """Each container PyAV writes, analysed at the RMSE and verdict of the same frames in MCAP: the
    frames as PyAV itself decodes them (H.264 is lossy, so they are not the frames encoded); an
    AVI's clock (the frame rate it declares, not a time per frame) said to be nominal."""
    av = pytest.importorskip("av")
    path = tmp_path / name
    write_video(path, frames, codec=codec, pix_fmt=pix_fmt, rate=Fraction(km.FPS).limit_denominator(1001),
                options=options)
    assert kind_of(path) == "video"
    reader = RecordingReader(path)
    got = list(reader.frames())
    assert len(got) == len(frames) and got[30].t == pytest.approx(1.0, abs=1e-3)
    error, printed = score(path, tmp_path, capsys)
    with av.open(str(path)) as container:
        decoded = [frame.to_ndarray(format="gray") for frame in container.decode(video=0)]
    twin = tmp_path / "decoded.mcap"
    write_ros2(twin, decoded)
    (tmp_path / "est.csv").unlink()
    same, twin_printed = score(twin, tmp_path, capsys)
    assert error == pytest.approx(same, rel=0.05, abs=0.05)
    assert verdict_of(printed) == verdict_of(twin_printed)
    nominal = name.endswith(".avi")
    assert ("nominal" in reader.frame_time_source) == nominal and ("frame times are video container" in printed) == nominal


@pytest.mark.parametrize("kind, module", [("tiff", "tifffile"), ("hdf5", "h5py"), ("video", "av"), ("nd2", "nd2")])
def test_a_missing_package_is_one_line_naming_the_extra(kind, module, frames, tmp_path, capsys, monkeypatch):
    path = {"tiff": tmp_path / "s.tif", "hdf5": tmp_path / "s.h5", "video": tmp_path / "s.mkv",
            "nd2": tmp_path / "s.nd2"}[kind]
    if kind == "tiff":
        tifffile.imwrite(path, np.stack(frames[:3]), photometric="minisblack")
    elif kind == "hdf5":
        write_hdf5(path, frames[:3])
    elif kind == "video":
        write_video(path, frames[:3])
    else:
        write_nd2(path, np.stack(frames[:3]), T[:3], 0.5)
    monkeypatch.setitem(sys.modules, module, None)  # `import module` now raises ImportError
    assert main(["info", str(path), "--fps", "30"]) == 2
    err = capsys.readouterr().err
    assert f"needs the {module!r} package: pip install 'rig[formats]'" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("name, codec, pix_fmt", [
    ("limited.mp4", "libx264", "yuv420p"),   # studio range: luma 16-235 stretched
    ("full.avi", "mjpeg", "yuvj420p"),       # full range: luma as it is
    ("chroma444.mkv", "ffv1", "yuv444p"),
    ("nv12.mkv", "rawvideo", "nv12"),
    ("bgr.avi", "rawvideo", "bgr24"),        # no luma plane: swscale converts
])
def test_video_frames_are_pyavs_own_gray_conversion(name, codec, pix_fmt, frames, tmp_path):
    """rig's gray frames (luma through a table swscale made) equal PyAV's to_ndarray(format='gray')
    of each decoded frame, pixel for pixel, in every range and layout."""
    av = pytest.importorskip("av")
    path = tmp_path / name
    write_video(path, frames[:6], codec=codec, pix_fmt=pix_fmt)
    with av.open(str(path)) as container:
        standard = [frame.to_ndarray(format="gray") for frame in container.decode(video=0)]
    got = [f.image for f in RecordingReader(path).frames()]
    assert len(got) == len(standard) == 6
    assert all(np.array_equal(a, b) for a, b in zip(got, standard))
    assert np.abs(got[3].astype(int) - frames[3]).mean() < 3  # and it is the frame written


def test_nd2_channels_interleaved_in_each_frame_ask_which(frames, tmp_path, capsys):
    """Two channels in each frame, as NIS-Elements stores them (Y x X x C): the nd2 package names
    them, rig asks which (one line, exit 2) and ?channel=1 gives that channel's frames exactly."""
    nd2 = pytest.importorskip("nd2")
    path = tmp_path / "two.nd2"
    n = 10
    stack = np.stack([np.stack([f, 255 - f], axis=-1) for f in frames[:n]])  # T Y X C
    write_nd2(path, stack, T[:n], 0.5, channels=("GFP", "mCherry"))
    with nd2.ND2File(path) as f:
        assert dict(f.sizes) == {"T": n, "C": 2, "Y": SIZE[1], "X": SIZE[0]}
        assert [c.channel.name for c in f.metadata.channels] == ["GFP", "mCherry"]
        assert np.array_equal(f.asarray()[:, 1], 255 - np.stack(frames[:n]))
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "2 planes along 'C'" in err and "?channel=N" in err and len(err.strip().splitlines()) == 1
    got = list(RecordingReader(f"{path}?channel=1").frames())
    assert len(got) == n and all(np.array_equal(f.image, 255 - frames[k]) for k, f in enumerate(got))
    assert [f.t for f in got] == pytest.approx(list(T[:n] - T[0]), abs=1e-9)


def test_ome_z_and_channel_stack_gives_the_chosen_planes_own_times(tmp_path, capsys):
    """A T x Z x C OME-TIFF by tifffile whose planes were acquired at their own instants (each z a
    little later per time point): ?z=2&channel=1 reads that plane's pixels at that plane's DeltaT."""
    n, depth = 8, 3
    stack = np.zeros((n, depth, 2, 24, 32), np.uint8)
    for t in range(n):
        for z in range(depth):
            stack[t, z, 0], stack[t, z, 1] = 10 * t + z, 100 + 10 * t + z
    times = [0.1 * t + 0.01 * z * t + 0.001 * c for t in range(n) for z in range(depth) for c in range(2)]
    path = tmp_path / "tzc.ome.tif"
    tifffile.imwrite(path, stack, ome=True, metadata={"axes": "TZCYX", "Plane": {
        "DeltaT": times, "DeltaTUnit": ["s"] * len(times)}})
    assert main(["info", str(path), "--channel", "1"]) == 2
    err = capsys.readouterr().err
    assert "3 planes along 'Z'" in err and len(err.strip().splitlines()) == 1
    reader = RecordingReader(f"{path}?z=2&channel=1")
    got = list(reader.frames())
    assert reader.frame_time_source == "OME DeltaT"
    assert [int(f.image[0, 0]) for f in got] == [100 + 10 * t + 2 for t in range(n)]
    assert [f.t for f in got] == pytest.approx([0.12 * t for t in range(n)], abs=1e-9)


def test_nd2_without_its_times_table_asks_for_the_rate(frames, tmp_path, capsys):
    """No acquisition times in the file: one line asking for --fps (exit 2), the reader's own
    warning kept off the terminal; with --fps the times are nominal and the verdict says so."""
    pytest.importorskip("nd2")
    path = tmp_path / "untimed.nd2"
    write_nd2(path, np.stack(frames), T, 0.5, with_times=False)
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "holds no frame times" in err and "fps" in err and len(err.strip().splitlines()) == 1
    error, printed = score(Path(f"{path}?fps={km.FPS}"), tmp_path, capsys)
    assert "frame times are nominal" in printed and verdict_of(printed) == "trustworthy"


def test_tiff_holding_fewer_frames_than_it_declares_reads_those_it_holds(frames, tmp_path, capsys):
    """An OME stack whose XML says 7 time points over 5 pages: tifffile would zero the 2 missing;
    rig reads the 5 it holds, says so in a note, and keeps tifffile's log lines off the terminal."""
    path = tmp_path / "short.ome.tif"
    tifffile.imwrite(path, np.stack(frames[:5]), ome=True, metadata={"axes": "TYX"})
    data = bytearray(path.read_bytes())
    at = data.find(b'SizeT="5"')
    data[at:at + 9] = b'SizeT="7"'
    path.write_bytes(bytes(data))
    reader = RecordingReader(f"{path}?fps=30")
    got = list(reader.frames())
    assert len(got) == 5 and all(np.array_equal(f.image, frames[k]) for k, f in enumerate(got))
    assert any("missing 2 frames" in line and "its 5 whole frame(s) read" in line for line in reader.losses)
    assert main(["info", str(path), "--fps", "30"]) == 0
    out = capsys.readouterr()
    assert "5 messages" in out.out and "note: the TIFF is cut short or damaged" in out.out and out.err == ""


def test_tiffs_harmless_complaint_is_a_note_and_the_stack_is_read_as_usual(frames, tmp_path, capsys):
    """A private tag of an unknown data type: tifffile skips it and logs an error; the stack is
    whole, so it is read as usual and tifffile's line becomes one note instead of terminal noise."""
    path = tmp_path / "odd.tif"
    tifffile.imwrite(path, np.stack(frames[:4]), photometric="minisblack", extratags=[(65000, "H", 1, 7, True)])
    with tifffile.TiffFile(path) as tif:
        where = tif.pages[0].tags[65000].offset
    data = bytearray(path.read_bytes())
    data[where + 2:where + 4] = struct.pack("<H", 99)  # the tag's data type field
    path.write_bytes(bytes(data))
    reader = RecordingReader(f"{path}?fps=30")
    assert len(list(reader.frames())) == 4
    assert len(reader.losses) == 1 and reader.losses[0].startswith("tifffile: ")
    assert "65000" in reader.losses[0] and "99" in reader.losses[0]
    assert main(["info", str(path), "--fps", "30"]) == 0
    out = capsys.readouterr()
    assert "note: tifffile:" in out.out and out.err == ""
