"""What `rig run --live` costs the frame loop and memory, against the same run without it, in one process.

    .venv/bin/python -m benchmarks.bench_live

A simulated run at 640x480, 30 fps, paced in real time (--realtime), five ways, alternated over
ROUNDS rounds: without --live; with --live and no client; with one client (in its own process)
that reads every message, images at the full 30 fps; with one client that subscribes to
everything and never reads again (stalled); with STALLED clients like it (one process). The
camera is wrapped to time each frame: busy is the frame loop's work per frame (from grab()
returning to the next grab() call), period the time between frames; cpu is the whole process's
CPU time per frame (sender thread and the server's threads included) between the frames counted.
The first second of each run is left out (client connecting, warm-up). rss is the process's peak
resident memory during the run (sampled every 50 ms), and +MB its excess over the run without
--live; stalls and the longest frame interval come from the run's capture counters. Printed:
medians per way and their ratios against the run without --live; and that no way lost a frame.
"""
from __future__ import annotations

import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]

import drivers.registry  # noqa: E402
from tests.helpers.live_rig import write_protocol  # noqa: E402
from rig.cli.main import main as rig_main  # noqa: E402
from rig.log.reader import LogReader  # noqa: E402

ROUNDS = int(os.environ.get("BENCH_ROUNDS", "3"))
STALLED = 50  # clients of the last way
CRUISE_S = 6.0
SKIP_S = 1.0
CLIENT = ROOT / "tests" / "helpers" / "foxglove_ws_client.py"


class TimedCamera:
    """A camera whose grab() notes when it was called and when it returned."""

    def __init__(self, camera) -> None:
        self._camera = camera
        self.calls: list[float] = []
        self.returns: list[float] = []
        self.cpu: list[float] = []  # process CPU time at each return

    def grab(self, *args, **kwargs):
        self.calls.append(time.perf_counter())
        frame = self._camera.grab(*args, **kwargs)
        self.returns.append(time.perf_counter())
        self.cpu.append(time.process_time())
        return frame

    def __getattr__(self, name):
        return getattr(self._camera, name)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_run(protocol: Path, out: Path, way: str) -> dict:
    cameras: list[TimedCamera] = []
    real = drivers.registry.open_camera

    def timed(*args, **kwargs):
        cameras.append(TimedCamera(real(*args, **kwargs)))
        return cameras[-1]

    argv = ["run", str(protocol), "--realtime", "--out", str(out), "--overwrite", "--plot", str(out.with_suffix(".png"))]
    client = None
    if way != "no live":
        port = _free_port()
        argv += ["--live", f"127.0.0.1:{port}"]
        if way != "live, no client":
            stalled = [] if way == "client" else ["--stall", "--clients", str(STALLED if way.startswith("50") else 1)]
            client = subprocess.Popen([sys.executable, str(CLIENT), f"ws://127.0.0.1:{port}", *stalled],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    drivers.registry.open_camera = timed
    peak = _PeakRss()
    devnull = open(os.devnull, "w")
    saved = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = devnull
    try:
        code = rig_main(argv)
    finally:
        rss = peak.stop()
        sys.stdout, sys.stderr = saved
        devnull.close()
        drivers.registry.open_camera = real
        if client is not None:
            client.kill()
            client.wait()
    if code not in (0, 3):
        raise SystemExit(f"rig run ({way}) exited {code}")
    camera = cameras[-1]
    start = camera.returns[0] + SKIP_S
    busy = [c - r for r, c in zip(camera.returns, camera.calls[1:]) if r > start]
    periods = [b - a for a, b in zip(camera.returns, camera.returns[1:]) if a > start]
    counted = [c for r, c in zip(camera.returns, camera.cpu) if r > start]
    cpu = (counted[-1] - counted[0]) / (len(counted) - 1)
    with LogReader(out) as reader:
        seqs = [payload["seq"] for _, payload in reader.messages("/estimate")]
        images = {t["topic"]: t["count"] for t in reader.summary()["topics"]}["/camera/image"]
        capture = reader.metadata()["capture_path"]
    after_end = capture.get("after_end", 0)
    lost = (seqs[-1] - seqs[0] + 1) - len(seqs) + abs(images - after_end - len(seqs))
    return {"busy": statistics.median(busy), "period": statistics.mean(periods), "cpu": cpu,
            "frames": len(seqs), "lost": lost, "rss": rss, "stalls": capture["stalls"],
            "longest": capture["longest_interval_s"], "code": code}


class _PeakRss:
    """The process's largest resident set size (bytes) from now until stop(), sampled on a thread."""

    def __init__(self, every: float = 0.05) -> None:
        self._process = psutil.Process()
        self.peak = self._process.memory_info().rss
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._sample, args=(every,), daemon=True)
        self._thread.start()

    def _sample(self, every: float) -> None:
        while not self._done.wait(every):
            self.peak = max(self.peak, self._process.memory_info().rss)

    def stop(self) -> int:
        self._done.set()
        self._thread.join()
        return max(self.peak, self._process.memory_info().rss)


def main() -> int:
    ways = ["no live", "live, no client", "client", "stalled client", f"{STALLED} stalled clients"]
    results: dict[str, list[dict]] = {w: [] for w in ways}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        protocol = write_protocol(folder, width=640, height=480, cruise=CRUISE_S)
        rig_main_quiet_warmup(protocol, folder / "warm.mcap")
        for _ in range(ROUNDS):
            for way in ways:
                results[way].append(one_run(protocol, folder / "run.mcap", way))
    keys = ("busy", "period", "cpu", "rss", "longest")
    base = {k: statistics.median(r[k] for r in results["no live"]) for k in keys}
    print(f"rig run --realtime, 640x480 at 30 fps, {CRUISE_S:g} s cruise, medians of {ROUNDS} runs per way "
          f"(load average {os.getloadavg()[0]:.1f})")
    print(f"{'way':<18} {'busy ms/frame':>13} {'ratio':>6} {'period ms':>9} {'ratio':>6} "
          f"{'cpu ms/frame':>12} {'ratio':>6} {'rss MB':>6} {'ratio':>6} {'+MB':>5} {'longest ms':>10} {'ratio':>6} "
          f"{'stalls':>6} {'frames':>6} {'lost':>4} {'exits':>6}")
    for way in ways:
        m = {k: statistics.median(r[k] for r in results[way]) for k in keys}
        frames = min(r["frames"] for r in results[way])
        lost = max(r["lost"] for r in results[way])
        stalls = max(r["stalls"] for r in results[way])
        exits = ",".join(str(r["code"]) for r in results[way])
        print(f"{way:<18} {1e3 * m['busy']:13.3f} {m['busy'] / base['busy']:6.2f} {1e3 * m['period']:9.2f} "
              f"{m['period'] / base['period']:6.3f} {1e3 * m['cpu']:12.3f} {m['cpu'] / base['cpu']:6.2f} "
              f"{m['rss'] / 1e6:6.0f} {m['rss'] / base['rss']:6.2f} {(m['rss'] - base['rss']) / 1e6:5.0f} "
              f"{1e3 * m['longest']:10.1f} {m['longest'] / base['longest']:6.2f} {stalls:6d} {frames:6d} {lost:4d} "
              f"{exits:>6}")
    return 0


def rig_main_quiet_warmup(protocol: Path, out: Path) -> None:
    """One virtual-clock run first: imports, numba's kernels and caches are warm for every way."""
    devnull = open(os.devnull, "w")
    saved = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = devnull
    try:
        rig_main(["run", str(protocol), "--out", str(out)])
    finally:
        sys.stdout, sys.stderr = saved
        devnull.close()


if __name__ == "__main__":
    sys.exit(main())
