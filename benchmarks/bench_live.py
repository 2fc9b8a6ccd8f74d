"""What `rig run --live` costs the frame loop, against the same run without it, in one process.

    .venv/bin/python benchmarks/bench_live.py

A simulated run at 640x480, 30 fps, paced in real time (--realtime), four ways, alternated over
ROUNDS rounds: without --live; with --live and no client; with one client (in its own process)
that reads every message, images at the full 30 fps; with one client that subscribes to
everything and never reads again (stalled). The camera is wrapped to time each frame: busy is the
frame loop's work per frame (from grab() returning to the next grab() call), period the time
between frames; cpu is the whole process's CPU time per frame (sender thread and the server's
threads included) between the frames counted. The first second of each run is left out (client connecting, warm-up). Printed:
medians per way and their ratios against the run without --live; and that no way lost a frame.
"""
from __future__ import annotations

import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "live"))

import drivers.registry  # noqa: E402
from live_rig import write_protocol  # noqa: E402
from rig.cli.main import main as rig_main  # noqa: E402
from rig.log.reader import LogReader  # noqa: E402

ROUNDS = 3
CRUISE_S = 6.0
SKIP_S = 1.0
CLIENT = ROOT / "tests" / "live" / "foxglove_ws_client.py"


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

    argv = ["run", str(protocol), "--realtime", "--out", str(out), "--plot", str(out.with_suffix(".png"))]
    client = None
    if way != "no live":
        port = _free_port()
        argv += ["--live", f"127.0.0.1:{port}"]
        if way in ("client", "stalled client"):
            client = subprocess.Popen([sys.executable, str(CLIENT), f"ws://127.0.0.1:{port}"]
                                      + (["--stall"] if way == "stalled client" else []),
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    drivers.registry.open_camera = timed
    devnull = open(os.devnull, "w")
    saved = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = devnull
    try:
        code = rig_main(argv)
    finally:
        sys.stdout, sys.stderr = saved
        devnull.close()
        drivers.registry.open_camera = real
        if client is not None:
            client.kill()
            client.wait()
    if code != 0:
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
    lost = (seqs[-1] - seqs[0] + 1) - len(seqs) + abs(images - len(seqs))
    return {"busy": statistics.median(busy), "period": statistics.mean(periods), "cpu": cpu,
            "frames": len(seqs), "lost": lost}


def main() -> int:
    ways = ["no live", "live, no client", "client", "stalled client"]
    results: dict[str, list[dict]] = {w: [] for w in ways}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        protocol = write_protocol(folder, width=640, height=480, cruise=CRUISE_S)
        rig_main_quiet_warmup(protocol, folder / "warm.mcap")
        for _ in range(ROUNDS):
            for way in ways:
                results[way].append(one_run(protocol, folder / "run.mcap", way))
    base = {k: statistics.median(r[k] for r in results["no live"]) for k in ("busy", "period", "cpu")}
    print(f"rig run --realtime, 640x480 at 30 fps, {CRUISE_S:g} s cruise, medians of {ROUNDS} runs per way")
    print(f"{'way':<18} {'busy ms/frame':>13} {'ratio':>6} {'period ms':>9} {'ratio':>6} "
          f"{'cpu ms/frame':>12} {'ratio':>6} {'frames':>6} {'lost':>4}")
    for way in ways:
        m = {k: statistics.median(r[k] for r in results[way]) for k in ("busy", "period", "cpu")}
        frames = min(r["frames"] for r in results[way])
        lost = max(r["lost"] for r in results[way])
        print(f"{way:<18} {1e3 * m['busy']:13.3f} {m['busy'] / base['busy']:6.2f} {1e3 * m['period']:9.2f} "
              f"{m['period'] / base['period']:6.3f} {1e3 * m['cpu']:12.3f} {m['cpu'] / base['cpu']:6.2f} "
              f"{frames:6d} {lost:4d}")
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
