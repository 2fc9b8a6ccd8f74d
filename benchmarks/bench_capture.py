"""The real-time capture path under load: the simulated camera at 640x480, recorded and estimated.

    .venv/bin/python -m benchmarks.bench_capture [--seconds 60] [--fps 300,600] [--one-core]

For each frame rate, in one process and one after the other:
- bare: the camera loop alone (the simulated stage runs the circle; grab, nothing else), for
  `--seconds`: latency from exposure (Frame.t) to grab() returning;
- run: the whole runner (rig.run.runner on the real-time clock with rig.run.capture: grab thread,
  the frame loop estimating every frame, the MCAP log with zstd written by the writer thread) on the
  circle protocol at that size and rate for about `--seconds` of profile: latency from exposure
  to the estimate of that frame.
Printed: frames, frames the camera could not deliver in time (fewer than duration x fps), dropped
(sequence gaps, including the capture buffer's overflow), stalls (intervals over 1.5x nominal),
latency p50/p99 and the ratios run/bare; then where the time goes: CPU ms per frame of each
thread (the camera's grab thread, the frame loop, the log writer, OpenCV's workers; Linux
/proc/self/task), against the frame period, and the rate that CPU allows on idle cores (every
thread within its period, the whole process within the cores). The machine's load average is
printed with each rate: on a shared machine the wall-clock numbers say as much about the others
as about rig, the CPU per frame much less. The log goes to a temporary folder and is deleted.
--one-core pins the whole process (camera, frame loop, writer) to one core.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from rig.log.writer import Recorder  # noqa: E402
from rig.run.experiment import estimator_config, open_rig  # noqa: E402
from rig.run.protocol import load_protocol  # noqa: E402
from rig.run.runner import Runner  # noqa: E402

SOURCE = ROOT / "protocols" / "nanocube_circle.py"
REVOLUTION_S = 2.0  # the circle at pi rad/s


def write_protocol(folder: Path, fps: float, seconds: float) -> Path:
    """The circle protocol at 640x480 and `fps`, with enough revolutions for `seconds`."""
    text = SOURCE.read_text()
    revolutions = max(1, round(seconds / REVOLUTION_S))
    text = text.replace("revolutions=4", f"revolutions={revolutions}")
    text = text.replace("Capture(width=320, height=240, fps=30.0", f"Capture(width=640, height=480, fps={fps}")
    if f"fps={fps}" not in text or f"revolutions={revolutions}" not in text:
        raise SystemExit(f"{SOURCE}: its capture or profile line changed; update bench_capture.py")
    path = folder / f"circle_640x480_{fps:g}.py"
    path.write_text(text)
    return path


class ThreadCPU:
    """CPU seconds of every thread of this process while a loop runs, sampled from
    /proc/self/task/TID/stat (a thread's last reading is kept after it ends), by thread name."""

    TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

    def __init__(self, period: float = 0.1):
        self._period = period
        self._start: dict[int, float] = {}
        self._last: dict[int, float] = {}
        self._names: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample_loop, daemon=True, name="cpu sampler")

    def _cpu(self, tid: int) -> float | None:
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            return None
        return (int(fields[11]) + int(fields[12])) / self.TICK  # utime + stime

    def _sample(self, first: bool = False) -> None:
        names = {t.native_id: t.name for t in threading.enumerate()}
        for entry in os.listdir("/proc/self/task"):
            tid = int(entry)
            cpu = self._cpu(tid)
            if cpu is None:
                continue
            self._start.setdefault(tid, cpu if first else 0.0)  # a thread started in the loop: all of it
            self._last[tid] = cpu
            self._names.setdefault(tid, names.get(tid, "opencv/numba workers"))

    def _sample_loop(self) -> None:
        while not self._stop.wait(self._period):
            self._sample()

    def __enter__(self) -> "ThreadCPU":
        if os.path.isdir("/proc/self/task"):
            self._sample(first=True)  # the threads there now count from their present CPU time
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._thread.is_alive():
            self._stop.set()
            self._thread.join()
            self._sample()

    def by_name(self) -> dict[str, float]:
        """CPU seconds each thread name used in the loop (the sampler itself left out)."""
        out: dict[str, float] = {}
        for tid, cpu in self._last.items():
            name = self._names[tid]
            if name != "cpu sampler":
                out[name] = out.get(name, 0.0) + cpu - self._start.get(tid, 0.0)
        return out


def percentiles(values: list[float]) -> tuple[float, float]:
    a = np.asarray(values)
    return (float(np.percentile(a, 50)), float(np.percentile(a, 99))) if a.size else (float("nan"),) * 2


def bare_loop(protocol: Path, seconds: float) -> dict:
    loaded = load_protocol(protocol)
    p = loaded.protocol
    clock, stage, camera = open_rig("sim", "sim", p.capture, True, 0)
    stage.connect()
    stage.move_to(p.trajectory().position(np.zeros(1))[0])
    camera.open()
    stage.start(p.trajectory(), clock.now())
    latency, seqs, times = [], [], []
    end = clock.now() + seconds
    with ThreadCPU() as cpu:
        while clock.now() < end:
            frame = camera.grab()
            latency.append(clock.now() - frame.t)
            seqs.append(frame.seq)
            times.append(frame.t)
            stage.poll()
    camera.close()
    stage.close()
    out = summary(latency, seqs, times, p.capture.fps, seconds)
    out["cpu"] = cpu.by_name()
    return out


def full_run(protocol: Path, log: Path) -> dict:
    loaded = load_protocol(protocol)
    p = loaded.protocol
    calibration = p.capture.calibration()
    clock, stage, camera = open_rig("sim", "sim", p.capture, True, 0)
    runner = Runner(loaded, stage, camera, clock, estimator_config(loaded, calibration), calibration)
    runner.check()
    latency, seqs, times = [], [], []
    update = runner.estimator.update

    def timed(t, points, seq):
        out = update(t, points, seq)
        latency.append(runner.run_time(clock.now()) - t)
        seqs.append(seq)
        times.append(t)
        return out

    runner.estimator.update = timed
    with Recorder(log, time_offset=time.time() - (clock.now() - runner.origin)) as recorder, ThreadCPU() as cpu:
        record = runner.run(recorder)
    seconds = times[-1] - times[0] if times else 0.0
    out = summary(latency, seqs, times, p.capture.fps, seconds)
    out["cpu"] = cpu.by_name()
    out["capture"] = runner.capture.as_dict()
    out["dropped_by_runner"] = record.dropped
    out["log_mb"] = log.stat().st_size / 1e6
    return out


def summary(latency: list[float], seqs: list[int], times: list[float], fps: float, seconds: float) -> dict:
    p50, p99 = percentiles(latency)
    gaps = int(np.sum(np.maximum(np.diff(seqs) - 1, 0))) if len(seqs) > 1 else 0
    intervals = np.diff(times) if len(times) > 1 else np.zeros(0)
    return {"frames": len(seqs), "expected": int(seconds * fps), "gaps": gaps,
            "stalls": int(np.sum(intervals > 1.5 / fps)), "p50": p50, "p99": p99,
            "delivered_fps": (len(seqs) - 1) / (times[-1] - times[0]) if len(times) > 1 else float("nan")}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--fps", default="300,600", help="frame rates to try, comma separated")
    parser.add_argument("--one-core", action="store_true", help="pin the process to one core")
    args = parser.parse_args(argv)
    if args.one_core and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"simulated camera 640x480, {args.seconds:g} s per loop, {cores} core(s), load average {load()}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        warm = write_protocol(folder, 30.0, 2.0)
        full_run(warm, folder / "warm.mcap")  # numba, imports, caches
        for fps in (float(f) for f in args.fps.split(",")):
            protocol = write_protocol(folder, fps, args.seconds)
            bare = bare_loop(protocol, args.seconds)
            run = full_run(protocol, folder / "run.mcap")
            (folder / "run.mcap").unlink()
            cap = run["capture"]
            print(f"\n{fps:g} fps")
            for name, r in (("bare camera loop", bare), ("run (record + estimate)", run)):
                print(f"  {name:24s} frames {r['frames']:6d} of {r['expected']:6d}  delivered {r['delivered_fps']:7.1f} "
                      f"fps  seq gaps {r['gaps']:5d}  stalls {r['stalls']:5d}  latency p50 {r['p50'] * 1e3:7.2f} ms  "
                      f"p99 {r['p99'] * 1e3:7.2f} ms")
            print(f"  ratio run/bare           latency p50 {run['p50'] / bare['p50']:.2f}  p99 {run['p99'] / bare['p99']:.2f}")
            print(f"  capture path: dropped {cap['dropped']} (buffer {cap['buffer_frames']} frames, deepest "
                  f"{cap['max_buffered']}), stalls {cap['stalls']} (longest {cap['longest_stall_s'] * 1e3:.1f} ms), "
                  f"writer waits {cap['write_waits']}; runner counted {run['dropped_by_runner']} dropped; "
                  f"log {run['log_mb']:.0f} MB")
            for name, r in (("bare", bare), ("run", run)):
                print(f"  CPU per frame, {name:4s}   {cpu_line(r, cap['frames'] if name == 'run' else r['frames'], fps, cores)}")
            bare_ms, run_ms = (1e3 * sum(r["cpu"].values()) / max(r["frames"], 1) for r in (bare, run))
            print(f"  ratio run/bare           CPU per frame {run_ms / bare_ms:.2f}  delivered fps "
                  f"{run['delivered_fps'] / bare['delivered_fps']:.2f}   (load average now {load()})")
    return 0


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"


def cpu_line(result: dict, frames: int, fps: float, cores: int) -> str:
    """Each thread's CPU ms per frame, the total, and the rate that CPU allows on idle cores."""
    per = {name: 1e3 * cpu / max(frames, 1) for name, cpu in result["cpu"].items() if cpu > 0}
    if not per:
        return "not measured (no /proc/self/task)"
    total = sum(per.values())
    ceiling = min(1e3 / max(per.values()), 1e3 * cores / total)
    parts = "  ".join(f"{name} {ms:.2f}" for name, ms in sorted(per.items(), key=lambda kv: -kv[1]))
    return (f"{parts}  total {total:.2f} ms of {1e3 / fps:.2f} ms a frame; "
            f"that CPU allows {ceiling:.0f} fps on {cores} idle core(s)")


if __name__ == "__main__":
    sys.exit(main())
