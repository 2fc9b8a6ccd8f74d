"""Missed cycles of a 2 ms driver loop on a loaded host: normal priority vs raised (drivers.realtime) vs raised + gc.freeze().

Run: python -m benchmarks.bench_overruns [--seconds S] [--hogs N]

The loop is the shape of the UR driver's cycle: sleep to an absolute 2 ms schedule, then a little
work that allocates (a few lists and floats, as reading a packet and computing a command do).
Beside it, N busy loops (default one per core, at normal priority) load the machine, as other
programs on a lab PC do. Each configuration runs S s in a fresh thread, in this order, all in
the same run: (1) baseline: normal priority; (2) raised: raise_priority() on the loop's thread
(SCHED_FIFO where permitted, else nice -10); (3) raised + gc.freeze() of the set-up's objects.
Printed per configuration: cycles, missed cycles, late cycles, the longest gap, and the missed
cycles and longest gap as ratios to the baseline (lower is better), with what the priority request got.
"""
from __future__ import annotations

import argparse
import gc
import multiprocessing
import os
import threading
import time


from drivers.realtime import CycleOverruns, raise_priority  # noqa: E402

PERIOD = 0.002


def _hog(stop_at: float) -> None:
    while time.monotonic() < stop_at:
        pass


def _loop(seconds: float, raised: bool, result: dict) -> None:
    result["priority"] = raise_priority() if raised else "normal"
    overruns = CycleOverruns(PERIOD)
    ballast = [[float(i)] * 8 for i in range(20000)]  # a heap the collector walks, as the rig's has
    due = last = time.monotonic()
    end = due + seconds
    while True:
        now = time.monotonic()
        if now >= end:
            break
        overruns.add(now - last)
        last = now
        pose = [now * 1e-3 + i for i in range(6)]  # the cycle's allocations
        command = {"v": [p * 0.5 for p in pose], "t": now}
        ballast[int(now * 1e3) % len(ballast)] = command["v"]
        due = max(due + PERIOD, time.monotonic() - PERIOD)
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    result.update(overruns.as_dict())


def _measure(seconds: float, raised: bool) -> dict:
    result: dict = {}
    thread = threading.Thread(target=_loop, args=(seconds, raised, result))
    thread.start()
    thread.join()
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--hogs", type=int, default=len(os.sched_getaffinity(0)))
    args = parser.parse_args()
    stop_at = time.monotonic() + 3 * args.seconds + 5
    hogs = [multiprocessing.Process(target=_hog, args=(stop_at,), daemon=True) for _ in range(args.hogs)]
    for hog in hogs:
        hog.start()
    try:
        time.sleep(0.5)
        rows = [("baseline (normal priority)", _measure(args.seconds, False)),
                ("raised priority", _measure(args.seconds, True))]
        gc.collect()
        gc.freeze()
        rows.append(("raised priority + gc.freeze()", _measure(args.seconds, True)))
    finally:
        for hog in hogs:
            hog.terminate()
    base = rows[0][1]
    print(f"2 ms loop, {args.seconds:g} s each, {args.hogs} busy loop(s) beside it, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"{'configuration':32s} {'cycles':>7s} {'missed':>7s} {'late':>6s} {'longest ms':>11s} "
          f"{'missed x':>9s} {'longest x':>10s}  priority")
    for name, r in rows:
        missed_ratio = r["missed"] / base["missed"] if base["missed"] else float("nan")
        longest_ratio = r["longest_gap_s"] / base["longest_gap_s"] if base["longest_gap_s"] else float("nan")
        print(f"{name:32s} {r['cycles']:7d} {r['missed']:7d} {r['late']:6d} {r['longest_gap_s'] * 1e3:11.1f} "
              f"{missed_ratio:9.3f} {longest_ratio:10.3f}  {r['priority']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
