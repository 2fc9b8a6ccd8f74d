"""`rig` command line: run, analyze, compare, info, sim.

Exit codes (DESIGN.md): 0 ok, 1 runtime failure, 2 bad input, 130 interrupted. Errors are one line
on stderr naming what is wrong; --debug adds the traceback.
"""
from __future__ import annotations

import argparse
import datetime as dt
import os
import shutil
import signal
import sys
import time
import traceback
from pathlib import Path

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class BadInput(ValueError):
    """Usage errors found by the CLI itself."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own exit code is 2 as well, but keep it to one line
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _parse_set(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise BadInput(f"--set {item!r}: expected KEY=VALUE, e.g. --set tau_p=0.05")
        out[key.strip()] = value.strip()
    return out


class Progress:
    """A one-line progress bar with a live readout on a terminal; silent when stderr is not one."""

    def __init__(self, label: str, stream=None, enabled: bool | None = None):
        self.label, self.stream = label, stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self._last = -1.0
        self._last_write = 0.0
        self._start = time.monotonic()

    def __call__(self, fraction: float, t: float | None, live: str = "") -> None:
        now = time.monotonic()
        if not self.enabled or (now - self._last_write < 0.1 and fraction < 1.0):
            return
        self._last, self._last_write = fraction, now
        width = 24
        bar = "#" * int(round(fraction * width))
        clock = "" if t is None else f"t={t:6.2f} s  "
        line = f"{self.label} [{bar:<{width}}] {100 * fraction:5.1f}%  {self._eta(fraction, now)}{clock}{live}"
        columns = shutil.get_terminal_size((100, 20)).columns
        self.stream.write("\r" + line[: columns - 1].ljust(columns - 1))
        self.stream.flush()

    def _eta(self, fraction: float, now: float) -> str:
        """Remaining time at the average rate so far; blank until there is a rate to go by."""
        elapsed = now - self._start
        if fraction >= 1.0:
            return f"{elapsed:5.1f} s  "
        if fraction < 0.02 or elapsed < 0.5:
            return ""
        left = elapsed * (1.0 - fraction) / fraction
        return f"ETA {left:4.0f} s  " if left < 600 else f"ETA {left / 60:4.0f} min  "

    def done(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


# ---- commands ------------------------------------------------------------------------------

def _fresh_log_path(name: str) -> Path:
    """logs/<name>_<time>.mcap, never an existing file (two runs in one second get -2, -3, ...)."""
    stem = Path("logs") / f"{name}_{dt.datetime.now():%Y%m%d-%H%M%S}"
    path, n = stem.with_suffix(".mcap"), 1
    while path.exists():
        n += 1
        path = Path(f"{stem}-{n}.mcap")
    return path


def _open_rig(args, capture):
    """Clock, stage and camera from --stage/--camera; a virtual clock only when nothing real is
    attached (real devices keep real time) and --realtime was not asked for."""
    from drivers.clock import MonotonicClock, VirtualClock
    from drivers.registry import SceneView, is_simulated, open_camera, open_stage
    from rig.run.protocol import marker_offsets

    simulated = is_simulated(args.stage) and is_simulated(args.camera)
    clock = VirtualClock() if simulated and not args.realtime else MonotonicClock()
    stage = open_stage(args.stage, clock, seed=args.seed)
    scene = capture.calibration()
    view = SceneView(scene.matrix, scene.principal_point, marker_offsets(capture), capture.width, capture.height,
                     capture.fps, capture.marker_radius_px)
    return clock, stage, open_camera(args.camera, clock, stage, view, seed=args.seed)


def cmd_run(args) -> int:
    import numpy as np

    from rig.run.calibrate import load_calibration
    from rig.core.estimator_config import EstimatorConfig, derive_settings
    from rig.core.expected import marker_states
    from rig.core.metrics import score
    from rig.report.plots import plot_run
    from rig.run.protocol import load_protocol, marker_offsets
    from rig.log.writer import Recorder
    from rig.report.tables import metrics_table
    from rig.run.runner import Runner

    loaded = load_protocol(args.protocol)
    protocol = loaded.protocol
    capture = protocol.capture
    markers = marker_offsets(capture)
    # the protocol's view is what a simulated camera sees; a measured calibration, if given, is what
    # the expected values and the feature coordinates use
    calibration = load_calibration(args.calibration) if args.calibration else capture.calibration()
    trajectory = protocol.trajectory()
    spec = protocol.estimator
    try:
        settings = derive_settings(spec.name, spec.model, spec.settings, trajectory, markers, calibration,
                                   capture.fps)
    except ValueError as exc:
        raise BadInput(f"{loaded.path}: estimator: {exc}") from None
    config = EstimatorConfig(spec.name, spec.model, settings, dict(capture.features))

    clock, stage, camera = _open_rig(args, capture)
    progress = Progress(protocol.name)
    runner = Runner(loaded, stage, camera, clock, config, calibration, progress=progress)
    try:
        runner.check()
    except BaseException:
        stage.close()
        raise

    out = Path(args.out) if args.out else _fresh_log_path(protocol.name)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_path = Path(args.plot) if args.plot else out.with_suffix(".png")
    wall_offset = time.time() - runner.origin
    with Recorder(out, time_offset=wall_offset) as recorder:
        try:
            record = runner.run(recorder)
        finally:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the log short
            progress.done()
            print(f"log: {out}", file=sys.stderr)
    signal.signal(signal.SIGINT, signal.default_int_handler)

    t, expected, estimated = record.arrays()
    metrics = score(t, expected, estimated, record.params, protocol.profile.segment_bounds(), protocol.transient,
                    protocol.profile.duration)
    print(f"{protocol.name}: {record.frames} frames ({record.dropped} dropped), estimator {config.name}, "
          f"model {config.model}")
    print(metrics_table(metrics, um_per_px=1e6 / calibration.scale))
    points = record.points
    tp = np.clip(t, 0.0, protocol.profile.duration)
    poses, vels = trajectory.position(tp), trajectory.velocity(tp)
    reference = np.asarray([marker_states(p, v, markers, calibration)[0] for p, v in zip(poses, vels)])
    plot_run(plot_path, f"{protocol.name}: {config.name} / {config.model}", t, record.params, estimated, expected,
             points, reference, protocol.profile.segment_bounds())
    print(f"plot: {plot_path}")
    return EXIT_OK


def cmd_calibrate(args) -> int:
    from rig.run.calibrate import grid, measure
    from rig.core.estimator_config import EstimatorConfig, build_extractor
    from rig.run.protocol import as_start_pose, load_protocol, marker_offsets

    protocol = load_protocol(args.protocol).protocol
    capture = protocol.capture
    markers = marker_offsets(capture)
    centre = as_start_pose(protocol.start)
    if args.centre:
        try:
            x, y = (float(v) * 1e-6 for v in args.centre.split(","))
        except ValueError:
            raise BadInput(f"--centre {args.centre!r}: expected X,Y in um, e.g. --centre 50,50") from None
        centre[:2] = x, y
    if not (args.span > 0 and 1 <= args.grid <= 15):
        raise BadInput(f"--span must be > 0 um and --grid 1..15, got {args.span}, {args.grid}")
    poses = grid(centre, args.span * 1e-6, args.grid)
    clock, stage, camera = _open_rig(args, capture)
    principal_point = ((capture.width - 1) / 2.0, (capture.height - 1) / 2.0)
    extractor = build_extractor(EstimatorConfig("", "", {}, dict(capture.features)), len(markers), principal_point)
    stage.connect()
    try:
        result = measure(stage, camera, clock, extractor, poses, markers, principal_point)
    finally:
        stage.stop()
        stage.close()
    result.save(args.out, {"stage": stage.describe(), "camera": camera.describe()})
    print(f"calibration: {result.summary()}")
    print(f"written to {args.out}; use it with: rig run PROTOCOL --calibration {args.out}")
    return EXIT_OK


def cmd_sim(args) -> int:
    if args.device == "pi":
        from simulators.pi_gcs_sim import main as pi_main
        return pi_main(args.rest)
    from simulators.ur_sim import main as ur_main
    return ur_main(args.rest)


# ---- parser --------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    from drivers.registry import camera_help, stage_help

    parser = _Parser(prog="rig", description="Run and analyse motion-estimation experiments on a stage + camera rig.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run a protocol script and log it to MCAP",
                         description="Run PROTOCOL on the chosen stage and camera (default: the simulated rig), "
                                     "log everything to MCAP, print expected vs estimated, write a PNG plot.")
    run.add_argument("protocol", help="protocol script, e.g. protocols/nanocube_translation_x.py")
    run.add_argument("--stage", default="sim", help=f"{stage_help()} (default: sim)")
    run.add_argument("--camera", default="sim", help=f"{camera_help()} (default: sim)")
    run.add_argument("--out", help="MCAP file to write (default: logs/<protocol>_<time>.mcap)")
    run.add_argument("--plot", help="PNG plot to write (default: next to the log)")
    run.add_argument("--realtime", action="store_true", help="pace a simulated run in real time")
    run.add_argument("--seed", type=int, default=0, help="random seed of the simulated rig (default 0)")
    run.add_argument("--calibration", metavar="JSON", help="measured calibration from `rig calibrate` (default: "
                                                          "the protocol's capture view)")
    run.set_defaults(func=cmd_run)

    cal = sub.add_parser("calibrate", help="measure the stage -> image calibration on a grid",
                         description="Step the stage over a grid around the protocol's start (or --centre), "
                                     "track the marks, fit the 2x3 affine stage -> image map, write it as JSON.")
    cal.add_argument("protocol", help="protocol whose capture settings (size, marks) to use")
    cal.add_argument("--stage", default="sim", help="as for rig run (default: sim)")
    cal.add_argument("--camera", default="sim", help="as for rig run (default: sim)")
    cal.add_argument("--centre", help="X,Y grid centre in um (default: the protocol's start)")
    cal.add_argument("--span", type=float, default=20.0, help="grid width in um (default 20)")
    cal.add_argument("--grid", type=int, default=3, help="points per side (default 3)")
    cal.add_argument("--out", default="calibration.json", help="file to write (default calibration.json)")
    cal.add_argument("--realtime", action="store_true", help="pace a simulated rig in real time")
    cal.add_argument("--seed", type=int, default=0)
    cal.set_defaults(func=cmd_calibrate)

    sim = sub.add_parser("sim", help="start a wire-level simulated controller (pi or ur)",
                         description="rig sim pi [--tcp PORT] | rig sim ur [--host 127.0.0.1]; pass --help after "
                                     "the device for its options.")
    sim.add_argument("device", choices=["pi", "ur"])
    sim.add_argument("rest", nargs=argparse.REMAINDER, help="options of the simulator")
    sim.set_defaults(func=cmd_sim)

    from rig.cli import offline as offline_cli  # analyze, sweep, compare, info, report

    offline_cli.add_commands(sub)
    return parser


def _error_code(exc: BaseException) -> int:
    from drivers.interfaces import CameraError, LimitError, StageError
    from rig.log.reader import LogError

    if isinstance(exc, (StageError, CameraError)):
        return EXIT_FAILURE
    if isinstance(exc, (LimitError, ValueError, FileNotFoundError, LogError)):
        return EXIT_BAD_INPUT
    return EXIT_FAILURE


def _terminate(signum, frame) -> None:
    """SIGTERM takes the same safe path as Ctrl-C: stop the stage, close the log."""
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.func(args)
    except BrokenPipeError:  # `rig ... | head`: the reader left; not an error of ours
        sys.stdout = open(os.devnull, "w")
        return EXIT_OK
    except KeyboardInterrupt:
        print("rig: interrupted: stage stopped, log closed", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        from rig.run.runner import Interrupted

        if isinstance(exc, Interrupted):
            print("rig: interrupted: stage stopped, log closed", file=sys.stderr)
            return EXIT_INTERRUPTED
        if args.debug:
            traceback.print_exc()
        print(f"rig: error: {exc}", file=sys.stderr)
        return _error_code(exc)


if __name__ == "__main__":
    sys.exit(main())
