"""The command line of the offline commands (analyze, sweep, compare, info, report), kept apart
from their work: building the parser loads no analysis module (numba, OpenCV, the MCAP readers),
so `rig --help`, `rig run --help` and `rig sim` start at once and a command loads only what it
uses."""
from __future__ import annotations

from pathlib import Path

from estimator.models import model_help
from estimator.registry import default_lineup, estimator_help
from estimator.smoothing import SMOOTHERS
from estimator.trackers.registry import tracker_help
from rig.cli.catalogue import add_filter_options
from rig.cli.common import deferred
from rig.cli.live import add_live_options
from rig.cli.outputs import add_overwrite_option


def scheduler_address(text: str) -> str:
    """A Dask scheduler address, PROTOCOL://HOST:PORT; anything else is a usage error at once."""
    import argparse
    import re

    if not re.fullmatch(r"(tcp|tls|ws|wss|ucx)://[^\s/:]+:\d{1,5}", text):
        raise argparse.ArgumentTypeError(f"{text!r}: expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786")
    return text


def start_pool_early(args) -> None:
    """A batch that will likely fan out over a local process pool first starts the pool's fork
    server, which then loads the analysis modules while this process loads its own."""
    if may_pool(args):
        from rig.offline.executors import start_fork_server

        start_fork_server()


def may_pool(args) -> bool:
    """Whether a batch command will likely use a local pool: not --jobs 1 or --scheduler, and for
    analyze more than one log (several, or a folder); compare and sweep split their variants."""
    if args.scheduler or args.jobs == 1:
        return False
    if args.command != "analyze":
        return True
    paths = [Path(p) for p in args.log if Path(p).exists()]
    return len(paths) > 1 or any(p.is_dir() for p in paths)


ONE_LOG = "MCAP log (a rig run, or a foreign log with images) or a recording (TIFF, ND2, HDF5, video, image folder)"
ESTIMATOR = estimator_help("the log's")
OVERRIDE = "override an estimator or tracker setting (repeatable)"


def _reading_options(p) -> None:
    """How to read a log: the model to fit, and what a foreign log does not say itself."""
    p.add_argument("--model", help=f"motion model: {model_help()} (default: the log's)")
    p.add_argument("--image-topic", help="image topic (default: the log's only image topic)")
    p.add_argument("--scale", type=float, help="foreign logs: px per m of the image plane")
    p.add_argument("--center", help="foreign logs: X,Y pixel column,row of the image-plane origin")
    p.add_argument("--markers", type=int, help="number of marks to track (default: the log's)")
    p.add_argument("--features", metavar="TRACKER",
                   help=f"tracker: {tracker_help()} (default: the log's; a foreign log's: auto); "
                        "--set reaches its settings too")
    _recording_options(p)


RECORDING_FLAGS = ("fps", "channel", "z", "dataset", "times")


def _recording_options(p) -> None:
    """What a recording that is not MCAP may need said; the same as `PATH?fps=30&channel=1`."""
    p.add_argument("--fps", type=float, help="recordings: frame rate when the file holds no frame times "
                                             "(the verdict then says the times are nominal)")
    p.add_argument("--channel", type=int, help="recordings: the channel of a multi-channel file")
    p.add_argument("--z", type=int, help="recordings: the z plane of a z-stack")
    p.add_argument("--dataset", help="recordings: the HDF5 image dataset, e.g. /entry/data/data")
    p.add_argument("--times", metavar="CSV", help="recordings: frame times in s, one a line (last column)")


def attach_recording_options(args) -> None:
    """--fps and friends onto every log path as its `?key=value` options, so readers see one form."""
    given = {key: getattr(args, key, None) for key in RECORDING_FLAGS}
    if all(value is None for value in given.values()) or not hasattr(args, "log"):
        return
    from rig.log.recordings import with_options

    args.log = ([with_options(p, given) for p in args.log] if isinstance(args.log, list)
                else with_options(args.log, given))


def add_commands(sub) -> None:
    """analyze, sweep, compare, info and report."""
    def common(p, many: bool):
        if many:
            p.add_argument("log", nargs="+", help="MCAP logs or folders of them (rig runs, ROS 2 bags, Foxglove files)")
        else:
            p.add_argument("log", help=ONE_LOG)
        _reading_options(p)
        add_filter_options(p)  # over folders: the catalogue's --where/--since/--until
        p.add_argument("--jobs", type=int, help="worker processes (default: every core this process may use)")
        p.add_argument("--scheduler", metavar="tcp://HOST:PORT", type=scheduler_address,
                       help="run on this Dask distributed scheduler")
        p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                       help="give up reaching the scheduler after S seconds (default 10)")
        p.add_argument("--quiet", action="store_true", help="no progress bar or file notices (for scripts)")
        p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
        add_overwrite_option(p)

    a = sub.add_parser("analyze", help="re-extract features and re-estimate from logs",
                       description="Stream the logged frames through feature extraction and an estimator "
                                   "(the log's own settings unless overridden) and compare against the "
                                   "logged expected motion. Several logs (or folders) give one summary table.")
    common(a, many=True)
    a.add_argument("--estimator", help=ESTIMATOR)
    a.add_argument("--set", action="append", metavar="KEY=VALUE", help=OVERRIDE)
    a.add_argument("--csv", metavar="PATH", help="one log: t_s (from the profile start), seq, <param>_<unit>, ..., "
                                                 "<param>_expected_<unit>, ..., <param>_error_<unit>, ..., flags per "
                                                 "frame ('-' for stdout); several: the summary table")
    a.add_argument("--out", metavar="NEW.mcap", help="write a new log with the new features and estimates")
    add_live_options(a)  # the re-analysis streamed to a Foxglove WebSocket view as it is written
    a.add_argument("--plot", metavar="PNG", help="write expected vs estimated plot")
    a.add_argument("--smooth", choices=SMOOTHERS,
                   help="zero-lag: fuse the estimator run forward and over the time-reversed frames, so its filter's "
                        "lag cancels (offline only); fit: the frame pairs' chord velocities fitted between velocity steps over "
                        "windows the data choose (offline only); causal: the estimate a run makes; auto (the default): zero-lag "
                        "where the causal estimate lags a changing motion, else causal (same as --set smoother=...)")
    a.set_defaults(func=deferred("rig.cli.analyze", "cmd_analyze", start_pool_early))

    s = sub.add_parser("sweep", help="run an estimator over a grid of settings on logs",
                       description="Every combination of the --set values on every log: one summary table. "
                                   "Frames are read and tracked once per log.")
    common(s, many=True)
    s.add_argument("--estimator", help=ESTIMATOR)
    s.add_argument("--set", action="append", metavar="KEY=V1,V2", help="a setting and its values (repeatable)")
    s.add_argument("--csv", metavar="PATH", help="write the summary table as CSV")
    s.set_defaults(func=deferred("rig.cli.analyze", "cmd_sweep", start_pool_early))

    c = sub.add_parser("compare", help="side-by-side metrics of several estimators on one log")
    common(c, many=False)
    c.add_argument("--estimators", default=default_lineup(),
                   help=f"comma-separated, NAME or NAME:KEY=VALUE[:KEY=VALUE] (default: {default_lineup()})")
    c.add_argument("--plot", metavar="PNG", help="RMSE against lag, sweeping each estimator's smoothing knob "
                                               "(its KNOB: smo/stsmo tau_p, kalman q)")
    c.set_defaults(func=deferred("rig.cli.compare", "cmd_compare", start_pool_early))

    i = sub.add_parser("info", help="topics, counts, duration, metadata of a log")
    i.add_argument("log")
    _recording_options(i)
    i.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    i.add_argument("--full", action="store_true", help="metadata values whole (they are cut at 160 characters)")
    i.add_argument("--quiet", action="store_true", help="print nothing; the exit code says (with --verify)")
    i.add_argument("--verify", action="store_true",
                   help="read every chunk, checking CRCs and decompression; exit 1 if any is damaged")
    i.set_defaults(func=deferred("rig.cli.info", "cmd_info"))

    r = sub.add_parser("report", help="analyse a log and write a self-contained HTML report",
                       description="Analyse LOG as `rig analyze` does and write one HTML file that opens "
                                   "offline: expected vs estimated, the tracks over a logged frame, the error "
                                   "histogram, metrics, metadata, calibration, settings and notes.")
    r.add_argument("log", help=ONE_LOG + "; a folder: every run's report and one summary page linking them "
                               "(runs grouped by the varied parameters, error against each), FOLDER/summary.html")
    r.add_argument("-o", "--out", metavar="REPORT.html", help="HTML file to write (default: next to the log)")
    _reading_options(r)
    r.add_argument("--estimator", help=ESTIMATOR)
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help=OVERRIDE)
    r.add_argument("--quiet", action="store_true", help="no progress bar or file notice (for scripts)")
    add_overwrite_option(r)
    r.set_defaults(func=deferred("rig.cli.report", "cmd_report"))
