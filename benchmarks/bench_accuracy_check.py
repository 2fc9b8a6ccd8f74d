"""What the verdict's truth-free accuracy check costs `rig analyze`, at 640x480 on one core.

    .venv/bin/python -m benchmarks.bench_accuracy_check [--seconds 10] [--passes 3]

Makes the simulated runs of bench_analyze_trackers.py (the x translation at 640x480, 30 fps;
scenes marks, tip, texture) and analyses each in this process pinned to one core (`--jobs 1`, best
of --passes after a warm-up): as shipped, and with the check's frame sampler replaced by one that
keeps nothing (so the photometric check has no pairs and does not run), and the same log read and
decoded with nothing else done. Prints the check's cost as a share of the analysis without it
(target <= 20 %) and both analyses against bare read + decode, by CPU time (the work's own cost on
a shared machine; wall times beside it).
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from benchmarks.bench_analyze_trackers import analyze_seconds, decoded, one_core_args, simulated_run  # noqa: E402
from rig.core.accuracy import FrameSampler  # noqa: E402
from rig.offline import analysis  # noqa: E402

TARGET_PCT = 20.0


class KeepsNothing(FrameSampler):
    """A sampler that keeps no frame: the analysis without the photometric check."""

    def add(self, index, image) -> None:
        return None


def main() -> int:
    args = one_core_args(__doc__.splitlines()[0])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for scene in ("marks", "tip", "texture"):
            log = simulated_run(tmp, scene, args.seconds)
            frames, floor = decoded(log, args.passes)
            with_check = analyze_seconds(log, passes=args.passes)
            shipped, analysis.FrameSampler = analysis.FrameSampler, KeepsNothing
            try:
                without = analyze_seconds(log, passes=args.passes)
            finally:
                analysis.FrameSampler = shipped
            rows.append((scene, len(frames), floor, with_check, without))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"rig analyze with and without the accuracy check, 640x480, one core (best of {args.passes}); "
          f"baseline: read + decode the same log alone; load average {load:.1f}")
    print(f"{'scene':8s} {'frames':>6s} {'with s':>7s} {'without s':>9s} {'decode s':>8s} {'with/decode':>11s} "
          f"{'without/decode':>14s} {'check % (cpu)':>13s} {'check % (wall)':>14s}  target <= {TARGET_PCT:g} %")
    for scene, n, floor, with_check, without in rows:
        cost = 100.0 * (with_check.cpu - without.cpu) / without.cpu
        wall = 100.0 * (with_check.wall - without.wall) / without.wall
        print(f"{scene:8s} {n:6d} {with_check.cpu:7.2f} {without.cpu:9.2f} {floor.cpu:8.2f} "
              f"{with_check.cpu / floor.cpu:11.2f} {without.cpu / floor.cpu:14.2f} {cost:13.1f} {wall:14.1f}  "
              f"{'ok' if cost <= TARGET_PCT else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
