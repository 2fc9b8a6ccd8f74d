"""Recorder and reader frames/s against baselines measured in the same run.

    python -m benchmarks.bench_log

Write: rig.log.writer.Recorder.image (protobuf RawImage + zstd chunks, everything the rig pays per
frame) vs the raw mcap writer with no compression given pre-serialised bytes (the floor of what
any MCAP writer costs). Read: rig.log.reader.LogReader.frames (decompress, decode to numpy) vs
mcap's own reader iterating the same file's raw messages without decoding. Frames are camera-like:
a bright field with dark marks and 8-bit sensor noise (sigma 2 grey levels), all different.
The rig needs >= 1000 frames/s of 320x240 on one core so simulated runs go far faster than real time.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer


from drivers.interfaces import Frame  # noqa: E402
from rig.log import topics  # noqa: E402
from rig.log.reader import LogReader  # noqa: E402
from rig.log.writer import ZSTD_LEVEL, Recorder  # noqa: E402

POOL = 24  # distinct frames, more than fit in one 1 MiB chunk, so zstd finds no repeats
REQUIRED_FPS = 1000.0


def camera_frames(width: int, height: int, count: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    field = 215.0 * (1.0 - 0.04 * (((xx - width / 2) / (width / 2)) ** 2 + ((yy - height / 2) / (height / 2)) ** 2))
    out = []
    for _ in range(count):
        image = field.copy()
        for cx, cy in rng.uniform((0, 0), (width, height), size=(4, 2)):
            image -= 175.0 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * 6.0 ** 2))
        image += rng.normal(0.0, 2.0, size=image.shape)
        out.append(np.clip(image + 0.5, 0, 255).astype(np.uint8))
    return out


def rate(n: int, seconds: float) -> float:
    return n / seconds


def baseline_write(path: Path, pool: list[np.ndarray], n: int) -> float:
    h, w = pool[0].shape
    payloads = [RawImage(width=w, height=h, encoding="mono8", step=w, data=p.tobytes()).SerializeToString()
                for p in pool]
    start = time.perf_counter()
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.NONE)
        writer.start()
        schema = writer.register_schema(topics.IMAGE.schema_name, "protobuf", topics.IMAGE.schema_data)
        channel = writer.register_channel(topics.IMAGE.name, "protobuf", schema)
        for i in range(n):
            writer.add_message(channel, i * 33_333_333, payloads[i % POOL], i * 33_333_333, i)
        writer.finish()
    return rate(n, time.perf_counter() - start)


def recorder_write(path: Path, pool: list[np.ndarray], n: int) -> float:
    start = time.perf_counter()
    with Recorder(path, time_offset=1.7e9) as rec:
        for i in range(n):
            rec.image(Frame(pool[i % POOL], t=i / 30.0, seq=i))
    return rate(n, time.perf_counter() - start)


def baseline_read(path: Path) -> float:
    start = time.perf_counter()
    with open(path, "rb") as f:
        n = sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))
    return rate(n, time.perf_counter() - start)


def reader_read(path: Path) -> float:
    start = time.perf_counter()
    with LogReader(path) as log:
        n = sum(1 for _ in log.frames())
    return rate(n, time.perf_counter() - start)


def best(measure, *args, repeats: int = 2) -> float:
    return max(measure(*args) for _ in range(repeats))


def main() -> int:
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        base_path, rig_path = Path(tmp) / "baseline.mcap", Path(tmp) / "rig.mcap"
        for width, height, n in ((320, 240, 3000), (640, 480, 800)):
            pool = camera_frames(width, height, POOL)
            base_w = best(baseline_write, base_path, pool, n)
            rig_w = best(recorder_write, rig_path, pool, n)
            base_r = best(baseline_read, rig_path)
            rig_r = best(reader_read, rig_path)
            squeeze = base_path.stat().st_size / rig_path.stat().st_size
            print(f"{width}x{height} mono8, {n} frames")
            print(f"  write: recorder {rig_w:7.0f} frames/s ({rig_w * width * height / 1e6:.0f} MB/s, zstd "
                  f"level {ZSTD_LEVEL}, file {squeeze:.2f}x smaller) vs raw mcap writer, no compression, "
                  f"pre-serialised {base_w:7.0f} frames/s: ratio {rig_w / base_w:.2f}")
            print(f"  read:  LogReader.frames {rig_r:7.0f} frames/s (decoded to numpy) vs mcap reader, "
                  f"raw messages {base_r:7.0f} frames/s: ratio {rig_r / base_r:.2f}")
            if (width, height) == (320, 240):
                meets = rig_w >= REQUIRED_FPS
                ok &= meets
                print(f"  recorder vs the {REQUIRED_FPS:.0f} frames/s requirement: ratio "
                      f"{rig_w / REQUIRED_FPS:.2f} ({'ok' if meets else 'TOO SLOW'})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
