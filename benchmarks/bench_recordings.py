"""`rig analyze` of a 640x480 video and a TIFF stack against the same frames from MCAP, in one run.

    .venv/bin/python -m benchmarks.bench_recordings [--seconds 10] [--passes 3]

Makes the simulated texture run of bench_analyze_trackers.py (640x480, 30 fps), takes its frames
and times, and writes them each way: an MCAP log holding only the images (rig's writer, read as
a foreign log), an FFV1 video by PyAV with each frame's time as its pts (lossless, so the pixels
are the same), an H.264 MP4 (the usual camera-viewer export; lossy, the same motion), an
OME-TIFF by tifffile with per-frame DeltaT, and an 8-bit ND2 (tests/helpers/nd2_files.py: no
tool here writes ND2) read through the `nd2` package. Each is analysed in this process
on one core (`--jobs 1`, the same --scale/--center/--model, best of --passes after a warm-up).
Prints each recording's analysis time as a ratio of the MCAP one (target <= 1.2), by CPU time
(the work's own cost on a shared machine) with the wall ratio beside it.
"""
from __future__ import annotations

import os
import tempfile
from fractions import Fraction
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import av  # noqa: E402
import numpy as np  # noqa: E402
import tifffile  # noqa: E402

from benchmarks.bench_analyze_trackers import analyze_seconds, one_core_args, simulated_run  # noqa: E402
from drivers.interfaces import Frame  # noqa: E402
from rig.log.reader import LogReader  # noqa: E402
from rig.log.writer import Recorder  # noqa: E402
from tests.helpers.nd2_files import write_nd2  # noqa: E402

TARGET = 1.2
WIDTH, HEIGHT = 640, 480
SAME = ["--scale", "2e6", "--center", f"{(WIDTH - 1) / 2},{(HEIGHT - 1) / 2}", "--model", "translation"]


def frames_of(log: Path) -> tuple[list[np.ndarray], list[float]]:
    with LogReader(log) as reader:
        pairs = [(f.image, f.t) for f in reader.frames()]
    return [p[0] for p in pairs], [p[1] - pairs[0][1] for p in pairs]


def write_mcap(path: Path, images, times) -> None:
    with Recorder(path) as rec:
        for k, (image, t) in enumerate(zip(images, times)):
            rec.image(Frame(image=image, t=t, seq=k, encoding="mono8"))


def write_video(path: Path, images, times, codec: str = "ffv1", pix_fmt: str = "gray") -> None:
    with av.open(str(path), "w") as container:
        stream = container.add_stream(codec, rate=30)
        stream.width, stream.height, stream.pix_fmt = WIDTH, HEIGHT, pix_fmt
        stream.time_base = stream.codec_context.time_base = Fraction(1, 1000)
        for image, t in zip(images, times):
            frame = av.VideoFrame.from_ndarray(image, format="gray")
            frame.pts, frame.time_base = round(t * 1000), Fraction(1, 1000)
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def write_tiff(path: Path, images, times) -> None:
    tifffile.imwrite(path, np.stack(images), ome=True, metadata={
        "axes": "TYX", "Plane": {"DeltaT": list(times), "DeltaTUnit": ["s"] * len(times)}})


def main() -> int:
    args = one_core_args(__doc__.splitlines()[0])
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        images, times = frames_of(simulated_run(tmp, "texture", args.seconds))
        files = {"mcap": tmp / "frames.mcap", "video (H.264 mp4)": tmp / "frames.mp4",
                 "video (FFV1 mkv)": tmp / "frames.mkv", "tiff (OME)": tmp / "frames.ome.tif",
                 "nd2 (8-bit)": tmp / "frames.nd2"}
        write_mcap(files["mcap"], images, times)
        write_video(files["video (H.264 mp4)"], images, times, "libx264", "yuv420p")
        write_video(files["video (FFV1 mkv)"], images, times)
        write_tiff(files["tiff (OME)"], images, times)
        write_nd2(files["nd2 (8-bit)"], np.stack(images), np.asarray(times), 0.5)
        best = {name: analyze_seconds(path, *SAME, passes=args.passes) for name, path in files.items()}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    base = best["mcap"]
    print(f"rig analyze of {len(images)} frames {WIDTH}x{HEIGHT}, one core (best of {args.passes}); "
          f"baseline: the same frames from MCAP; load average {load:.1f}")
    print(f"{'input':18s} {'cpu s':>7s} {'wall s':>7s} {'cpu ratio':>9s} {'wall ratio':>10s}  target <= {TARGET:g}")
    over = []
    for name, b in best.items():
        ratio = b.cpu / base.cpu
        if ratio > TARGET:
            over.append(f"{name} {ratio:.2f}x")
        print(f"{name:18s} {b.cpu:7.2f} {b.wall:7.2f} {ratio:9.2f} {b.wall / base.wall:10.2f}"
              f"  {'over' if ratio > TARGET else 'within'}")
    print(f"verdict: {'over the target: ' + ', '.join(over) if over else 'all within the target'} (by CPU time)")
    return 1 if over else 0


if __name__ == "__main__":
    raise SystemExit(main())
