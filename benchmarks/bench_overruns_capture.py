"""Loop overruns of a real-time run under load, with and without the priority and collector changes.

    .venv/bin/python -m benchmarks.bench_overruns_capture

One CPU hog per core (a busy Python loop at normal priority, started here and ended here) while
`rig run --realtime --live` runs the live tests' protocol at 640x480, 30 fps, four ways alternated
over ROUNDS rounds: as built; without the raised priority of the grab thread and frame loop
(rig.core.host); without the quiet collector (rig.core.collector: no freeze, Python's thresholds);
without either. From each run's `capture_path` record: frame-interval stalls, the longest interval,
the frame loop's and the grab thread's late cycles and those the host starved. Printed: medians per
way and their ratios against the run as built (a ratio over 1: the change helps).
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
from contextlib import contextmanager, nullcontext
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import rig.run.capture as capture  # noqa: E402
from tests.helpers.live_rig import write_protocol  # noqa: E402
from rig.cli.main import main as rig_main  # noqa: E402
from rig.core.collector import CollectorCounts  # noqa: E402
from rig.log.reader import LogReader  # noqa: E402

ROUNDS = int(os.environ.get("BENCH_ROUNDS", "3"))
CRUISE_S = 4.0
HOG = "while True: pass"


@contextmanager
def _normal_priority():
    yield "normal (left as it was: the benchmark's way without priority)"


@contextmanager
def _default_collector():
    yield CollectorCounts()


WAYS = {"as built": {}, "no priority": {"raised_priority": _normal_priority},
        "no gc changes": {"quiet_collector": _default_collector},
        "neither": {"raised_priority": _normal_priority, "quiet_collector": _default_collector}}


@contextmanager
def _way(name: str):
    saved = {attr: getattr(capture, attr) for attr in WAYS[name]}
    for attr, replacement in WAYS[name].items():
        setattr(capture, attr, replacement)
    try:
        yield
    finally:
        for attr, original in saved.items():
            setattr(capture, attr, original)


def _quiet_run(argv: list[str]) -> int:
    devnull = open(os.devnull, "w")
    saved = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = devnull
    try:
        return rig_main(argv)
    finally:
        sys.stdout, sys.stderr = saved
        devnull.close()


def one_run(protocol: Path, out: Path, way: str) -> dict:
    with _way(way):
        code = _quiet_run(["run", str(protocol), "--realtime", "--live", "127.0.0.1:0", "--out", str(out),
                           "--overwrite"])
    if code not in (0, 3):
        raise SystemExit(f"rig run ({way}) exited {code}")
    with LogReader(out) as reader:
        record = reader.metadata()["capture_path"]
    loop, grab = record["overruns"]["frame_loop"], record["overruns"]["grab"]
    return {"stalls": record["stalls"], "longest": record["longest_interval_s"], "loop_late": loop["late"],
            "loop_longest": loop["longest_s"], "grab_late": grab["late"], "starved": loop["starved"] + grab["starved"],
            "untrusted": int(code == 3)}


def main() -> int:
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(os.cpu_count() or 1)]
    results: dict[str, list[dict]] = {w: [] for w in WAYS}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            protocol = write_protocol(folder, width=640, height=480, cruise=CRUISE_S)
            _quiet_run(["run", str(protocol), "--out", str(folder / "warm.mcap")])  # imports and kernels warm
            for _ in range(ROUNDS):
                for way in WAYS:
                    results[way].append(one_run(protocol, folder / "run.mcap", way))
            load = os.getloadavg()[0]
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    keys = ("stalls", "longest", "loop_late", "loop_longest", "grab_late", "starved")
    base = {k: statistics.median(r[k] for r in results["as built"]) for k in keys}
    print(f"rig run --realtime --live, 640x480 at 30 fps, {CRUISE_S:g} s cruise, {len(hogs)} CPU hog(s), "
          f"load average {load:.1f}; medians of {ROUNDS} runs per way, ratio = way / as built")
    print(f"{'way':<14} {'stalls':>6} {'ratio':>6} {'longest ms':>10} {'ratio':>6} {'loop late':>9} {'ratio':>6} "
          f"{'loop max ms':>11} {'ratio':>6} {'grab late':>9} {'ratio':>6} {'starved':>7} {'exit 3':>6}")
    for way in WAYS:
        m = {k: statistics.median(r[k] for r in results[way]) for k in keys}
        ratio = {k: m[k] / base[k] if base[k] else (1.0 if not m[k] else float("inf")) for k in keys}
        untrusted = sum(r["untrusted"] for r in results[way])
        print(f"{way:<14} {m['stalls']:6.0f} {ratio['stalls']:6.2f} {1e3 * m['longest']:10.1f} {ratio['longest']:6.2f} "
              f"{m['loop_late']:9.0f} {ratio['loop_late']:6.2f} {1e3 * m['loop_longest']:11.1f} "
              f"{ratio['loop_longest']:6.2f} {m['grab_late']:9.0f} {ratio['grab_late']:6.2f} {m['starved']:7.0f} "
              f"{untrusted:3d}/{len(results[way])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
