"""speedL setpoint streaming to the simulated UR controller at 500 Hz: period error vs a bare loop.

Run: python -m benchmarks.bench_ur [--seconds S] [--host 127.0.0.N]

Baseline: the same 500 Hz loop on this host with nothing in it but MonotonicClock.sleep_until
(cycle start + 2 ms, like ur_rtde's waitPeriod). Measured, against the simulator in its own
process: (1) ur_rtde alone, initPeriod / speedL / waitPeriod; (2) URStage following a trajectory
(its driver thread: read pose + safety bits, feed-forward + correction, speedL), timed by wrapping
its per-cycle method. Period error = |cycle-to-cycle time - 2 ms|; p50 and p99 are printed with
their ratio to the baseline. Target: URStage p99 <= 1 ms. The host's load average is printed too:
on a shared machine other processes' CPU time shows up as period error in every case.
"""
from __future__ import annotations

import argparse
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from drivers.clock import MonotonicClock  # noqa: E402
from drivers.ur import URStage  # noqa: E402

PERIOD = 0.002


class Line:
    """A straight run in -x at constant speed from `start` (drivers.interfaces.Trajectory)."""

    def __init__(self, start, speed: float, duration: float) -> None:
        self.start = np.asarray(start, dtype=float)
        self.v = np.array([-speed, 0.0, 0.0, 0.0])
        self.duration = duration

    def position(self, t):
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        return self.start + t[:, None] * self.v

    def velocity(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        inside = ((t >= 0) & (t <= self.duration))[:, None]
        return np.where(inside, self.v, 0.0)


def period_errors(starts: list[float]) -> np.ndarray:
    return np.abs(np.diff(np.asarray(starts)) - PERIOD)


def baseline(clock: MonotonicClock, seconds: float) -> np.ndarray:
    starts = []
    end = clock.now() + seconds
    while (t := clock.now()) < end:
        starts.append(t)
        clock.sleep_until(t + PERIOD)
    return period_errors(starts)


def raw_ur_rtde(host: str, seconds: float) -> np.ndarray:
    import rtde_control

    control = rtde_control.RTDEControlInterface(host, 1 / PERIOD)
    starts = []
    try:
        for _ in range(int(seconds / PERIOD)):
            cycle = control.initPeriod()
            starts.append(time.monotonic())
            control.speedL([0.001, 0.0, 0.0, 0.0, 0.0, 0.0], 1.0, PERIOD)
            control.waitPeriod(cycle)
        control.speedStop()
        control.stopScript()
    finally:
        control.disconnect()
    return period_errors(starts)


def driver(host: str, clock: MonotonicClock, seconds: float) -> tuple[np.ndarray, float, float]:
    """URStage's own streaming loop; also returns samples/s and the largest position error (m)."""
    stage = URStage(host, clock)
    stage.connect()
    starts: list[float] = []
    cycle = stage._cycle

    def timed(control):
        starts.append(time.monotonic())
        cycle(control)

    stage._cycle = timed  # instrument, not change: the thread looks the method up once per cycle
    try:
        line = Line(stage.actual().pose, speed=0.005, duration=seconds)
        stage.check(line)
        stage.poll()
        t0 = clock.now() + 0.05
        stage.start(line, t0)
        samples = []
        while clock.now() < t0 + seconds:
            time.sleep(0.05)
            samples += stage.poll()
    finally:
        stage.close()
    t = np.array([s.t for s in samples])
    pose = np.array([s.pose for s in samples])
    during = (t > t0) & (t < t0 + seconds)
    error = np.linalg.norm(pose[during, :3] - line.position(t[during] - t0)[:, :3], axis=1)
    run = [s for s in starts if t0 <= s <= t0 + seconds]
    return period_errors(run), during.sum() / seconds, float(error.max())


def start_simulator(host: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "simulators.ur_sim", "--host", host],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 15.0)
    line = proc.stdout.readline().strip() if ready else ""
    if line != f"ur: {host}":
        proc.kill()
        raise SystemExit(f"bench_ur: simulator did not start on {host} (got {line!r}); try --host 127.0.0.N")
    return proc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0, help="streaming time per case (default 10 s)")
    p.add_argument("--host", default="127.0.0.42", help="loopback address for the simulator")
    args = p.parse_args(argv)
    clock = MonotonicClock()

    base = baseline(clock, args.seconds)
    sim = start_simulator(args.host)
    try:
        raw = raw_ur_rtde(args.host, args.seconds)
        run, rate, tracking = driver(args.host, clock, args.seconds)
    finally:
        sim.terminate()
        sim.wait(5)

    def row(name: str, errors: np.ndarray, ratio: bool = True) -> str:
        p50, p99 = np.percentile(errors, 50) * 1e3, np.percentile(errors, 99) * 1e3
        text = f"  {name:<46} p50 {p50:6.3f} ms  p99 {p99:6.3f} ms  max {errors.max() * 1e3:6.2f} ms"
        if ratio:
            b50, b99 = np.percentile(base, 50) * 1e3, np.percentile(base, 99) * 1e3
            text += f"   ratio p50 {p50 / b50:5.1f}  p99 {p99 / b99:5.1f}"
        return text

    load = os.getloadavg()[0]
    print(f"UR speedL streaming at 500 Hz, {args.seconds:g} s per case, {os.cpu_count()} CPUs, load {load:.2f}")
    print("  period error = |cycle-to-cycle time - 2 ms|")
    print(row("baseline: bare MonotonicClock.sleep_until", base, ratio=False))
    print(row("ur_rtde initPeriod/speedL/waitPeriod", raw))
    print(row("URStage driver thread (read, control, speedL)", run))
    p99 = np.percentile(run, 99) * 1e3
    print(f"  URStage p99 target <= 1 ms: {'met' if p99 <= 1.0 else 'NOT met'} ({p99:.3f} ms); "
          f"{rate:.0f} pose samples/s; tracking error max {tracking * 1e3:.3f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
