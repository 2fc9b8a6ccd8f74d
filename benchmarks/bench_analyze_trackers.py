"""`rig analyze` at 640x480 on one core, per tracker, against bare read + decode in the same run.

    .venv/bin/python -m benchmarks.bench_analyze_trackers [--seconds 10]

Makes one simulated run per scene at 640x480, 30 fps (the thesis's x translation, lengthened):
marks (the camera's dark disc, tracker marks), tip (the micrometer tip, tracker tip) and texture
(the gravel sample, tracker texture), plus the marks run analysed with `--features auto`. Each is
analysed in this process pinned to one core (`--jobs 1`, best of 3 after a warm-up), and the
same log is read and decoded with nothing else done (the floor). Targets: texture >= 200 frames/s,
tip >= 600; marks is compared with today's FeatureExtractor on the same decoded frames (the work
`rig analyze` did per frame before trackers), which it must not fall behind.

Each rate is given twice: by wall time, and by the process's CPU time (frames per second of the
one core's time actually spent on them). On a machine shared with other work the wall rate
measures the share of the core this process got; the CPU rate is the work's own cost, and is
what the targets are judged by (the wall verdict is printed beside it, with the load average).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import cv2  # noqa: E402

from estimator.features import FeatureExtractor  # noqa: E402
from estimator.trackers.registry import make_tracker  # noqa: E402
from rig.cli.main import main as rig_main  # noqa: E402
from rig.log.reader import LogReader  # noqa: E402

TARGETS = {"texture": 200.0, "tip": 600.0}

PROTOCOL = '''
from rig.profiles import constant, dwell, ramp
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um, um_s

V = um_s(6, 0, 0)
PROTOCOL = Protocol(
    name="bench_{scene}", start=um({x0}, 50, 50),
    profile=dwell(0.5) + ramp((0, 0, 0), V, accel=1e-3) + constant(V, {cruise}) + ramp(V, (0, 0, 0), accel=1e-3)
            + dwell(0.5),
    capture=Capture(width=640, height=480, fps=30.0, scene="{scene}", features={{"tracker": "{scene}"}},
                    scale=2.0e6, look_at=um({look}, 50)),
    estimator=EstimatorSpec("smo", model="translation", settings={{"tau_p": 0.1}}),
)
'''


def quiet(argv: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = rig_main(argv)
    return code, out.getvalue()


class Best:
    """The shortest wall and the shortest CPU time of the passes timed with it."""

    def __init__(self) -> None:
        self.wall = self.cpu = float("inf")

    @contextlib.contextmanager
    def timed(self):
        wall, cpu = time.perf_counter(), time.process_time()
        yield
        self.cpu = min(self.cpu, time.process_time() - cpu)
        self.wall = min(self.wall, time.perf_counter() - wall)


def analyze_seconds(log: Path, *extra: str, passes: int = 3) -> Best:
    quiet(["analyze", str(log), "--jobs", "1", "--quiet", "--json", *extra])  # warm-up
    best = Best()
    for _ in range(passes):
        with best.timed():
            code, _ = quiet(["analyze", str(log), "--jobs", "1", "--quiet", "--json", *extra])
        if code != 0:
            raise SystemExit(f"rig analyze {log} exited {code}")
    return best


def decoded(log: Path, passes: int = 3) -> tuple[list, Best]:
    """The log's frames and the best read + decode times of the passes."""
    best, frames = Best(), []
    for _ in range(passes):
        with best.timed():
            with LogReader(log) as reader:
                frames = [f.image for f in reader.frames()]
    return frames, best


def extract_rate(make, frames: list) -> float:
    """Frames per CPU second of a fresh extractor's passes over the frames (the best of 3)."""
    best = Best()
    for _ in range(3):
        extract = make().extract
        with best.timed():
            for image in frames:
                extract(image)
    return len(frames) / best.cpu


def one_core() -> None:
    """Pin this process to one core and OpenCV to one thread (what the targets are stated for)."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cv2.setNumThreads(1)


def one_core_args(description: str) -> argparse.Namespace:
    """--seconds and --passes, with this process on one core (one_core)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--seconds", type=float, default=10.0, help="s of motion in each run")
    ap.add_argument("--passes", type=int, default=3, help="timed passes of each (the best counts)")
    args = ap.parse_args()
    one_core()
    return args


def simulated_run(folder: Path, scene: str, seconds: float) -> Path:
    """The log of PROTOCOL's run of a scene: the mark / tip starts left of the centre and crosses
    it; 6 um/s at 2 px/um for `seconds`."""
    path = folder / f"{scene}.py"
    path.write_text(PROTOCOL.format(scene=scene, x0=50 - 3 * seconds, look=50, cruise=seconds))
    log = folder / f"{scene}.mcap"
    code, _ = quiet(["run", str(path), "--out", str(log), "--quiet"])
    if code != 0:
        raise SystemExit(f"rig run {path} exited {code}")
    return log


def main() -> int:
    args = one_core_args(__doc__.splitlines()[0])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        logs = {}
        for scene in ("marks", "tip", "texture"):
            logs[scene] = simulated_run(tmp, scene, args.seconds)
        for scene, extra in (("marks", ()), ("marks", ("--features", "auto")), ("tip", ()), ("texture", ())):
            frames, floor = decoded(logs[scene], args.passes)
            best = analyze_seconds(logs[scene], *extra, passes=args.passes)
            rows.append((scene, extra[1] if extra else scene, len(frames), best, floor, frames))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"rig analyze, 640x480, one core (best of {args.passes}); baseline: read + decode the same log alone; "
          f"load average {load:.1f}")
    print(f"{'scene':8s} {'tracker':8s} {'fps cpu':>8s} {'fps wall':>8s} {'floor cpu':>9s} {'floor wall':>10s} "
          f"{'ratio':>6s}  target (cpu; wall)")
    for scene, tracker, n, best, floor, frames in rows:
        cpu, wall = n / best.cpu, n / best.wall
        target = TARGETS.get(tracker)
        verdict = "" if target is None else (
            f">= {target:.0f}: {'ok' if cpu >= target else 'MISSED'} ({cpu / target:.2f}x); "
            f"wall {'ok' if wall >= target else 'MISSED'} ({wall / target:.2f}x)")
        if tracker == "marks":
            before = extract_rate(lambda: FeatureExtractor(), frames)
            now = extract_rate(lambda: make_tracker("marks"), frames)
            verdict = (f"extraction alone (cpu): marks tracker {now:.0f} fps, FeatureExtractor (before) "
                       f"{before:.0f} fps ({now / before:.2f}x): {'ok' if now >= before else 'MISSED'}")
        print(f"{scene:8s} {tracker:8s} {cpu:8.0f} {wall:8.0f} {n / floor.cpu:9.0f} {n / floor.wall:10.0f} "
              f"{floor.cpu / best.cpu:6.2f}  {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
