"""HIL runs over the wire-level simulators, repeated, with or without busy loops beside them: how
often a real-time run ends trustworthy, how often it ends naming a starved host (exit 3 with the
overruns said, as it must when the host could not keep up) and how often it ends any other way (a
defect: an opaque abort, a wrong verdict), with the stage's following error (RMS/max per moving
axis, and the best lag: the shift of the readings' times that minimises the RMS, with that RMS,
so a timing misalignment is told from a tracking error) and the driver loop's missed cycles per run.

Run: python -m benchmarks.table_hil_load [--runs N] [--busy] [--cases NAME,...] [--keep DIR]

--busy starts one CPU-bound loop per core at normal priority for the whole table (a lab PC's other
work). The load average is printed beside each run.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.log import tables
from rig.log.reader import LogReader
from rig.offline.report_data import moving_axes, stage_following
from simulators.pty_link import SimulatorProcess
from simulators.ur_sim.process import URSimulatorProcess

ROOT = Path(__file__).resolve().parents[1]
STARVED = "other programs were using the CPU"  # how a verdict or an abort names a starved host


@dataclass(frozen=True)
class Case:
    name: str
    protocol: str
    simulator: str  # "pi" or "ur"
    options: str  # stage spec options after '?'


CASES = (
    Case("pi-translation-stream", "nanocube_translation_x", "pi", "mode=stream"),
    Case("pi-translation-wave", "nanocube_translation_x", "pi", "mode=wave"),
    Case("pi-circle-stream", "nanocube_circle", "pi", "mode=stream"),
    Case("pi-circle-wave", "nanocube_circle", "pi", "mode=wave"),
    Case("ur-square-stream", "ur_rigid_square", "ur", "mode=stream"),
    Case("ur-square-table", "ur_rigid_square", "ur", "mode=table"),
)


def _hog(stop_at: float) -> None:
    while time.monotonic() < stop_at:
        pass


def _simulator(kind: str):
    return SimulatorProcess("simulators.pi_gcs_sim") if kind == "pi" else URSimulatorProcess()


def _stage_spec(case: Case, sim) -> str:
    address = sim.pty if case.simulator == "pi" else sim.host
    return f"{case.simulator}:{address}?{case.options}"


LAGS = np.arange(-0.01, 0.0101, 0.00025)  # s: the time shifts _best_lag tries


def _best_lag(axis) -> tuple[float, float]:
    """The shift of the readings' times (s; negative: the stage ahead of its setpoints) that
    minimises the RMS of actual - commanded, and that RMS: a timing misalignment shows as a best
    lag away from 0 with an RMS well under the one at lag 0."""
    def rms(lag: float) -> float:
        t = axis.actual_t - lag
        inside = (t >= axis.command_t.min()) & (t <= axis.command_t.max())
        return float(np.sqrt(np.mean((axis.actual[inside] - np.interp(t[inside], axis.command_t, axis.commanded)) ** 2)))
    errors = [rms(lag) for lag in LAGS]
    best = int(np.argmin(errors))
    return float(LAGS[best]), errors[best]


def _following(reader: LogReader) -> str:
    """Each moving axis's RMS and max following error (um, or mrad for yaw), and its best lag."""
    base = tables.time_base(reader)
    commands, actual = tables.commands(reader, base), tables.actual(reader, base)
    following = stage_following(commands, actual, moving_axes(commands))
    if following is None or not following.axes:
        return "-"
    parts = []
    for axis in following.axes:
        unit, scale = ("mrad", 1e3) if axis.axis == "yaw" else ("um", 1e6)
        lag, best = _best_lag(axis)
        parts.append(f"{axis.axis} {scale * axis.rms:.2f}/{scale * axis.max_abs:.2f} {unit} "
                     f"(lag {1e3 * lag:+.2f} ms: {scale * best:.2f})")
    return ", ".join(parts)


def _missed(meta: dict) -> str:
    overruns = (meta.get("outcome", {}).get("stage_timing") or {}).get("overruns") or {}
    if not overruns:
        return "-"
    return f"{overruns.get('missed', 0)} of {overruns.get('cycles', 0)}, longest {1e3 * overruns.get('longest_gap_s', 0):.0f} ms"


def run_once(case: Case, out: Path) -> dict:
    with _simulator(case.simulator) as sim:
        load = os.getloadavg()[0]
        done = subprocess.run([sys.executable, "-m", "rig.cli", "run", f"protocols/{case.protocol}.py", "--stage",
                               _stage_spec(case, sim), "--realtime", "--out", str(out)],
                              cwd=ROOT, capture_output=True, text=True, timeout=300)
    lines = (done.stdout + done.stderr).strip().splitlines()
    verdict = next((line for line in reversed(lines) if "trustworthy" in line or line.startswith("rig:")), lines[-1])
    row = {"case": case.name, "exit": done.returncode, "load": load, "verdict": verdict.strip(),
           "following": "-", "missed": "-"}
    if out.exists():
        with LogReader(out) as reader:
            row["following"] = _following(reader)
            row["missed"] = _missed(reader.metadata())
    if done.returncode == 0:
        row["kind"] = "trustworthy"
    elif done.returncode == 3 and STARVED in done.stdout + done.stderr:
        row["kind"] = "starvation named"
    else:
        row["kind"] = "OTHER"
        row["verdict"] = " / ".join(line.strip() for line in lines[-6:])  # all of what it said, to look into
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--busy", action="store_true", help="one busy loop per core beside the runs")
    parser.add_argument("--cases", default="", help="comma-separated case names (default: all)")
    parser.add_argument("--keep", type=Path, help="write the runs' logs into this folder (default: a temporary one)")
    args = parser.parse_args()
    if args.keep is not None and args.keep.exists() and any(args.keep.iterdir()):
        parser.error(f"--keep {args.keep}: not empty (the runs' logs are never written over)")
    wanted = set(filter(None, args.cases.split(",")))
    cases = [c for c in CASES if not wanted or c.name in wanted]
    hogs = []
    if args.busy:
        stop_at = time.monotonic() + 24 * 3600
        hogs = [multiprocessing.Process(target=_hog, args=(stop_at,), daemon=True)
                for _ in range(len(os.sched_getaffinity(0)))]
        for hog in hogs:
            hog.start()
    rows = []
    try:
        with tempfile.TemporaryDirectory() as scratch:
            folder = args.keep or scratch
            Path(folder).mkdir(parents=True, exist_ok=True)
            for case in cases:
                for k in range(args.runs):
                    row = run_once(case, Path(folder) / f"{case.name}_{k}.mcap")
                    rows.append(row)
                    print(f"{row['case']:24} run {k + 1}  load {row['load']:4.1f}  exit {row['exit']}  "
                          f"{row['kind']:16}  following {row['following']}  missed {row['missed']}  | "
                          f"{row['verdict'] if row['kind'] == 'OTHER' else row['verdict'][:160]}", flush=True)
    finally:
        for hog in hogs:
            hog.terminate()
    print(f"\n{'case':24} {'runs':>4} {'trustworthy':>11} {'starved, said':>13} {'other':>5}")
    for case in cases:
        mine = [r for r in rows if r["case"] == case.name]
        kinds = [r["kind"] for r in mine]
        print(f"{case.name:24} {len(mine):4} {kinds.count('trustworthy'):11} {kinds.count('starvation named'):13} "
              f"{kinds.count('OTHER'):5}")
    print(f"busy loops: {len(hogs)}; load average at the end {os.getloadavg()[0]:.1f}")
    return 1 if any(r["kind"] == "OTHER" for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
