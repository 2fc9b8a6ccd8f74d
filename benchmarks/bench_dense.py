"""The dense tracker at 640x480 on one core, against bare read + decode of the same log in the same run.

    .venv/bin/python -m benchmarks.bench_dense [--seconds 10] [--passes 3]

Makes one simulated run of the gravel sample (scene texture) at 640x480, 30 fps, under the
thesis's x translation (lengthened), reads and decodes it with nothing else done (the floor),
then times the dense tracker alone over the decoded frames and `rig analyze --features dense`
over the log (both best of `passes`, CPU time of this process pinned to one core; wall rates
beside them, with the load average, since on a shared machine the wall rate is the core's share).
Target: the tracker >= 300 frames/s.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from benchmarks.bench_analyze_trackers import PROTOCOL, Best, analyze_seconds, decoded, one_core, quiet  # noqa: E402
from estimator.trackers.registry import make_tracker  # noqa: E402

TARGET = 300.0  # frames/s of the tracker alone, one core, 640x480


def tracker_times(frames: list, passes: int) -> Best:
    """The best CPU and wall time of a fresh dense tracker's passes over the frames."""
    best = Best()
    make_tracker("dense", model="translation").extract(frames[0])  # compiled kernels loaded
    for _ in range(passes):
        extract = make_tracker("dense", model="translation").extract
        with best.timed():
            for image in frames:
                extract(image)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="s of motion in the run")
    ap.add_argument("--passes", type=int, default=3, help="timed passes of each (the best counts)")
    args = ap.parse_args()
    one_core()
    with tempfile.TemporaryDirectory() as tmp:
        proto, log = Path(tmp) / "texture.py", Path(tmp) / "texture.mcap"
        proto.write_text(PROTOCOL.format(scene="texture", x0=50 - 3 * args.seconds, look=50, cruise=args.seconds))
        code, _ = quiet(["run", str(proto), "--out", str(log), "--quiet"])
        if code != 0:
            raise SystemExit(f"rig run {proto} exited {code}")
        frames, floor = decoded(log, args.passes)
        alone = tracker_times(frames, args.passes)
        analyzed = analyze_seconds(log, "--features", "dense", passes=args.passes)
    n = len(frames)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"dense tracker, {frames[0].shape[1]}x{frames[0].shape[0]}, {n} frames, one core (best of "
          f"{args.passes}); baseline: read + decode the same log alone; load average {load:.1f}")
    print(f"{'what':28s} {'fps cpu':>8s} {'fps wall':>8s} {'cpu ratio to floor':>18s}")
    print(f"{'read + decode (floor)':28s} {n / floor.cpu:8.0f} {n / floor.wall:8.0f} {1.0:18.2f}")
    for what, best in (("dense tracker alone", alone), ("rig analyze --features dense", analyzed)):
        print(f"{what:28s} {n / best.cpu:8.0f} {n / best.wall:8.0f} {floor.cpu / best.cpu:18.2f}")
    rate = n / alone.cpu
    print(f"target: the tracker >= {TARGET:.0f} frames/s (cpu): {'ok' if rate >= TARGET else 'MISSED'} "
          f"({rate / TARGET:.2f}x); wall {'ok' if n / alone.wall >= TARGET else 'MISSED'} "
          f"({n / alone.wall / TARGET:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
