"""End-to-end throughput of a simulated run and of `rig analyze`, against baselines in the same run.

    .venv/bin/python -m benchmarks.bench_rig

run: frames/s of a whole `rig run` of the circle protocol (30 revolutions) on the virtual clock at 320x240 (render,
features, SMO, expected values, MCAP with zstd), against the simulated camera + stage alone
(the cheapest possible loop that still makes the frames) and against the 300 frames/s target.
analyze: frames/s of re-analysing that log (read + decode + features + SMO), against reading and
decoding the frames alone, and against the 500 frames/s target. Pinned to one core; numba is
warmed up first.
"""
from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]

from drivers.clock import VirtualClock  # noqa: E402
from drivers.sim.camera import SimCamera  # noqa: E402
from drivers.sim.stage import SimStage  # noqa: E402
from rig.cli.main import main as rig_main  # noqa: E402
from rig.log.reader import LogReader  # noqa: E402
from rig.run.protocol import load_protocol, marker_offsets  # noqa: E402

SOURCE = ROOT / "protocols" / "nanocube_circle.py"
REVOLUTIONS = 30  # 60 s of profile, ~1800 frames, so start-up and the plot weigh little
RUN_TARGET, ANALYZE_TARGET = 300.0, 500.0


def _quiet(argv: list[str]) -> float:
    """Seconds taken by one rig command with its output swallowed."""
    devnull = open(os.devnull, "w")
    saved = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = devnull
    try:
        start = time.perf_counter()
        code = rig_main(argv)
        return time.perf_counter() - start if code == 0 else float("nan")
    finally:
        sys.stdout, sys.stderr = saved
        devnull.close()


def camera_only_fps(frames: int) -> float:
    p = load_protocol(SOURCE).protocol
    cal = p.capture.calibration()
    clock = VirtualClock()
    stage = SimStage(clock)
    stage.connect()
    camera = SimCamera(clock, stage.true_pose, cal.matrix, cal.principal_point, marker_offsets(p.capture))
    stage.start(p.trajectory(), 0.0)
    start = time.perf_counter()
    for _ in range(frames):
        camera.grab()
        stage.poll()
    return frames / (time.perf_counter() - start)


def read_only_fps(log: Path) -> tuple[float, int]:
    start = time.perf_counter()
    with LogReader(log) as reader:
        n = sum(1 for _ in reader.frames())
    return n / (time.perf_counter() - start), n


def main() -> int:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "bench.mcap"
        PROTOCOL = Path(tmp) / "long_circle.py"
        PROTOCOL.write_text(SOURCE.read_text().replace("revolutions=4", f"revolutions={REVOLUTIONS}"))
        _quiet(["run", str(PROTOCOL), "--out", str(log)])  # warm-up: numba, imports, caches
        run_s = min(_quiet(["run", str(PROTOCOL), "--out", str(log)]) for _ in range(2))
        with LogReader(log) as reader:
            frames = reader.summary()
            frames = {t["topic"]: t["count"] for t in frames["topics"]}["/camera/image"]
        run_fps = frames / run_s
        base_fps = camera_only_fps(frames)
        analyze_s = min(_quiet(["analyze", str(log), "--json"]) for _ in range(3))
        analyze_fps = frames / analyze_s
        read_fps, _ = read_only_fps(log)
    print(f"rig run (sim, 320x240, {frames} frames, incl. setup): {run_fps:8.0f} frames/s")
    print(f"  baseline sim camera + stage only:        {base_fps:8.0f} frames/s   ratio run/baseline {run_fps / base_fps:.2f}")
    print(f"  target {RUN_TARGET:.0f} frames/s:                     ratio {run_fps / RUN_TARGET:.2f} "
          f"({'ok' if run_fps >= RUN_TARGET else 'BELOW TARGET'})")
    print(f"rig analyze (same log):                    {analyze_fps:8.0f} frames/s")
    print(f"  baseline read + decode frames only:      {read_fps:8.0f} frames/s   ratio analyze/baseline "
          f"{analyze_fps / read_fps:.2f}")
    print(f"  target {ANALYZE_TARGET:.0f} frames/s:                     ratio {analyze_fps / ANALYZE_TARGET:.2f} "
          f"({'ok' if analyze_fps >= ANALYZE_TARGET else 'BELOW TARGET'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
