"""Peak memory of a long simulated run at 640x480 and of `rig analyze` on its log.

    .venv/bin/python -m benchmarks.bench_memory [--minutes 10]

Memory must be bounded by design (frames stream to the log and back), not by run length: the
script runs the same protocol for 1 minute and for --minutes, and `rig analyze` on both logs, each
in its own process (peak RSS from wait4), and prints each against a baseline measured in the same
run: a process that only imports rig, numpy, OpenCV and numba. Target: every peak < 500 MB and the
long/short ratio ~1.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RIG = [sys.executable, "-m", "rig.cli"]
LIMIT_MB = 500.0


def circle_protocol(minutes: float, path: Path) -> Path:
    """The thesis circle at 640x480 for `minutes` of full-rate motion."""
    import math

    revolutions = minutes * 60 * math.pi / (2 * math.pi)
    text = (ROOT / "protocols" / "nanocube_circle.py").read_text()
    text = text.replace("revolutions=4", f"revolutions={revolutions:.3f}")
    text = text.replace("Capture(width=320, height=240,", "Capture(width=640, height=480,")
    path.write_text(text)
    return path


def peak_mb(cmd: list[str]) -> tuple[float, float]:
    """(peak RSS in MB, wall seconds) of one command in its own process."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr.read().decode()[-500:]}")
    return usage.ru_maxrss / 1024.0, time.perf_counter() - start


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    args = ap.parse_args()
    base, _ = peak_mb([sys.executable, "-c", "import rig.cli.main, rig.run.runner, rig.offline.batch, numpy, cv2, numba, "
                                             "estimator.smo, matplotlib.pyplot"])
    print(f"baseline (imports only): {base:7.1f} MB")
    with tempfile.TemporaryDirectory(dir=ROOT / "logs") as tmp:
        rows = []
        for minutes in (1.0, args.minutes):
            proto = circle_protocol(minutes, Path(tmp) / f"circle_{minutes:g}min.py")
            log = Path(tmp) / f"circle_{minutes:g}min.mcap"
            run_mb, run_s = peak_mb(RIG + ["run", str(proto), "--out", str(log)])
            size = log.stat().st_size / 1e6
            an_mb, an_s = peak_mb(RIG + ["analyze", str(log), "--json"])
            rows.append((minutes, run_mb, an_mb))
            print(f"{minutes:5.1f} min at 640x480: rig run peak {run_mb:7.1f} MB ({run_mb / base:.2f}x baseline, "
                  f"{run_s:.0f} s, log {size:.0f} MB); rig analyze peak {an_mb:7.1f} MB ({an_mb / base:.2f}x, {an_s:.0f} s)")
            log.unlink()
    (_, r1, a1), (_, r2, a2) = rows
    print(f"long/short ratio: run {r2 / r1:.2f}, analyze {a2 / a1:.2f}")
    worst = max(r1, r2, a1, a2)
    print(f"worst peak {worst:.1f} MB vs limit {LIMIT_MB:.0f} MB: ratio {worst / LIMIT_MB:.2f} "
          f"({'ok' if worst < LIMIT_MB else 'OVER LIMIT'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
