"""PI GCS round trips per second over a pty, against a raw pty echo measured in the same run.

Run: python -m benchmarks.bench_pi [--seconds S]

Baseline: write b"POS?\\n" to a pty whose other end echoes every byte (simulators.pty_link),
read until the LF; no GCS at all. Measured: the same query answered by the simulated E-727
(parsing, servo model, reply formatting) read through GCSClient (framing, decoding, float
parsing), and PIStage.actual() on top. The ratio is how much of the raw link rate survives.
"""
from __future__ import annotations

import argparse
import select
import sys
import time

import serial

from drivers.clock import MonotonicClock
from drivers.pi_gcs import GCSClient, PIStage
from simulators.pty_link import SimulatorProcess


def rate(fn, seconds: float) -> float:
    """Calls of fn per second over `seconds` (after a short warm-up)."""
    for _ in range(50):
        fn()
    n, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        for _ in range(100):
            fn()
        n += 100
    return n / elapsed


def echo_round_trip(port: serial.Serial) -> None:
    port.write(b"POS?\n")
    buf = b""
    while not buf.endswith(b"\n"):
        select.select([port.fileno()], [], [], 1.0)
        buf += port.read(65536)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=2.0, help="measuring time per case (default 2 s)")
    args = p.parse_args(argv)

    with SimulatorProcess("simulators.pty_link") as echo, \
            SimulatorProcess("simulators.pi_gcs_sim") as sim:
        raw = serial.serial_for_url(echo.pty, baudrate=115200, timeout=0)
        baseline = rate(lambda: echo_round_trip(raw), args.seconds)
        raw.close()

        port = serial.serial_for_url(sim.pty, baudrate=115200, timeout=0)
        client = GCSClient(port, f"sim on {sim.pty}", timeout=1.0)
        gcs = rate(lambda: client.query_floats("POS?", ("1", "2", "3")), args.seconds)
        port.close()

        stage = PIStage(sim.pty, MonotonicClock())
        stage.connect()
        driver = rate(stage.actual, args.seconds)
        stage.close()

    print(f"PI GCS round trips over a pty ({args.seconds:g} s per case)")
    print(f"  {'baseline: raw pty echo of POS?':<44} {baseline:9.0f} /s")
    print(f"  {'GCS POS? via GCSClient (simulated E-727)':<44} {gcs:9.0f} /s   ratio {gcs / baseline:.2f}")
    print(f"  {'PIStage.actual() (POS? + StageSample)':<44} {driver:9.0f} /s   ratio {driver / baseline:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
