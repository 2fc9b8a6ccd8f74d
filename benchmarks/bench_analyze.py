"""Throughput of offline re-analysis at 640x480, on one core, on a 2-core pool and on Dask.

    .venv/bin/python -m benchmarks.bench_analyze [--seconds 30] [--logs 8]

Makes one simulated circle run at 640x480, 30 fps (hard-linked --logs times into a folder), then:
- one core: `rig analyze LOG --jobs 1` frames/s, against reading + decoding the frames alone
  (the floor) and the 600 frames/s target (20x real time);
- batch: `rig analyze FOLDER` over every log, each time a fresh `rig` process as a user runs it
  (start-up included): --jobs 1 pinned to one core, then --jobs 2 on two cores, alternated
  --repeat times because the machine is shared: the speed-up of each pair and their median,
  target >= 1.7x;
- Dask: the same batch through a local Dask cluster (2 worker processes on 127.0.0.1): its rate,
  and whether its numbers equal the pool's (they must, exactly).
The one-core and Dask figures run in this process after a warm-up (imports, numba cache).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from benchmarks.bench_memory import circle_protocol  # noqa: E402
from rig.cli.main import main as rig_main  # noqa: E402
from rig.log.reader import LogReader  # noqa: E402

ONE_CORE_TARGET, SPEEDUP_TARGET = 600.0, 1.7


def rig_json(argv: list[str]) -> tuple[dict, float]:
    """(JSON output, seconds) of one rig command run in this process."""
    out = io.StringIO()
    start = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = rig_main(argv + ["--quiet", "--json"])
    seconds = time.perf_counter() - start
    if code != 0:
        raise SystemExit(f"rig {' '.join(argv)} exited {code}")
    return json.loads(out.getvalue()), seconds


def rig_process_seconds(argv: list[str]) -> float:
    """Wall time of one fresh `rig` process (as from a shell), with this process's affinity."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import sys; from rig.cli.main import main; sys.exit(main(sys.argv[1:]))",
                    *argv, "--quiet", "--json"], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def pin(cores: int) -> None:
    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if len(allowed) < cores:
        raise SystemExit(f"needs {cores} cores, this process may use {len(allowed)}")
    os.sched_setaffinity(0, set(allowed[:cores]))


def read_only_fps(log: Path) -> float:
    start = time.perf_counter()
    with LogReader(log) as reader:
        n = sum(1 for _ in reader.frames())
    return n / (time.perf_counter() - start)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="length of the run (s of motion)")
    ap.add_argument("--logs", type=int, default=8, help="logs in the batch")
    ap.add_argument("--repeat", type=int, default=3, help="alternated serial/pooled batch pairs")
    args = ap.parse_args()
    all_cores = set(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        log = tmp / "one.mcap"
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            rig_main(["run", str(circle_protocol(args.seconds / 60, tmp / "circle.py")), "--out", str(log)])
        batch = tmp / "batch"
        batch.mkdir()
        for i in range(args.logs):
            os.link(log, batch / f"run{i}.mcap")
        with LogReader(log) as reader:
            frames = {t["topic"]: t["count"] for t in reader.summary()["topics"]}["/camera/image"]
        size_mb = log.stat().st_size / 1e6

        pin(1)
        rig_json(["analyze", str(log), "--jobs", "1"])  # warm-up
        one_s = min(rig_json(["analyze", str(log), "--jobs", "1"])[1] for _ in range(3))
        floor_fps = max(read_only_fps(log) for _ in range(2))
        serial_s, pooled_s = [], []
        for _ in range(args.repeat):
            os.sched_setaffinity(0, all_cores)
            pin(1)
            serial_s.append(rig_process_seconds(["analyze", str(batch), "--jobs", "1"]))
            os.sched_setaffinity(0, all_cores)
            pin(2)
            pooled_s.append(rig_process_seconds(["analyze", str(batch), "--jobs", "2"]))
        pooled, pooled_here_s = rig_json(["analyze", str(batch), "--jobs", "2"])  # Dask's reference
        dask_s, same = float("nan"), None
        try:
            from distributed import LocalCluster
        except ImportError:
            LocalCluster = None
        if LocalCluster is not None:
            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                              dashboard_address=None) as cluster:
                rig_json(["analyze", str(log), "--scheduler", cluster.scheduler_address])  # warm the workers
                remote, dask_s = rig_json(["analyze", str(batch), "--scheduler", cluster.scheduler_address])
            same = remote == pooled
        os.sched_setaffinity(0, all_cores)

    one_fps = frames / one_s
    total = frames * args.logs
    speedups = [a / b for a, b in zip(serial_s, pooled_s)]
    speedup = statistics.median(speedups)
    serial_fps, pooled_fps, dask_fps = total / min(serial_s), total / min(pooled_s), total / dask_s
    print(f"log: 640x480 at 30 fps, {frames} frames, {size_mb:.0f} MB")
    print(f"rig analyze, one core:               {one_fps:7.0f} frames/s ({one_fps / 30:.0f}x real time)")
    print(f"  baseline read + decode only:       {floor_fps:7.0f} frames/s   ratio analyze/baseline "
          f"{one_fps / floor_fps:.2f}")
    print(f"  target {ONE_CORE_TARGET:.0f} frames/s:                ratio {one_fps / ONE_CORE_TARGET:.2f} "
          f"({'ok' if one_fps >= ONE_CORE_TARGET else 'BELOW TARGET'})")
    print(f"batch of {args.logs} logs, fresh `rig analyze` processes, best of {args.repeat}:")
    print(f"  --jobs 1 on one core:              {serial_fps:7.0f} frames/s")
    print(f"  --jobs 2 on two cores:             {pooled_fps:7.0f} frames/s")
    print(f"  speed-up per pair: {', '.join(f'{x:.2f}' for x in speedups)}; median {speedup:.2f} "
          f"(target {SPEEDUP_TARGET}: {'ok' if speedup >= SPEEDUP_TARGET else 'BELOW TARGET'})")
    if same is None:
        print("dask: distributed not installed, skipped")
    else:
        print(f"batch on a local Dask cluster (2 workers): {dask_fps:7.0f} frames/s   ratio to the pool "
              f"{pooled_here_s / dask_s:.2f} (both in this process); numbers identical to the pool's: {'yes' if same else 'NO'}")
    return 0 if same in (None, True) else 1


if __name__ == "__main__":
    sys.exit(main())
