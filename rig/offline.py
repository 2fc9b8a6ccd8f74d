"""Offline work on logs: `rig analyze` (re-extract features, re-estimate), `rig compare`, `rig info`.

Frames are streamed from the log (constant memory); only the tracked points, a few numbers per
frame, are kept. With the log's own settings and no overrides, analyze repeats the online chain
exactly, so its estimates equal the logged ones bit for bit.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.models import get_model
from estimator.registry import list_settings
from rig.calibration import Calibration
from rig.estimation import EstimatorConfig, build_estimator, build_extractor, rig_defaults
from rig.expected import expected_params
from rig.logreader import LogReader
from rig.metrics import score
from rig.report import metrics_table, summary_json, write_csv


class AnalysisError(ValueError):
    """The log cannot be analysed as asked (bad option for this log); names the reason."""


@dataclass
class LogContext:
    """What a log says about itself (own logs), or what the user told us (foreign logs)."""

    config: EstimatorConfig
    calibration: Calibration | None
    n_markers: int
    markers: np.ndarray | None
    profile_start: float | None
    segments: list[tuple[str, float, float]]
    transient: float
    duration: float | None
    logged_model: str | None


@dataclass
class Track:
    t: np.ndarray  # run time of each frame (s)
    seq: np.ndarray
    points: np.ndarray  # (N, M, 2) image-plane px, NaN where not found
    size: tuple[int, int]  # width, height


def read_context(reader: LogReader, args) -> LogContext:
    meta = reader.metadata()
    logged = meta.get("estimator")
    config = EstimatorConfig.from_dict(logged) if logged else EstimatorConfig("smo", "translation", {}, {})
    logged_model = config.model if logged else None
    name = getattr(args, "estimator", None)
    if name and name != config.name:
        list_settings(name)  # unknown estimator -> ValueError naming the known ones
        config = EstimatorConfig(name, config.model, rig_defaults(name), config.features)
    if args.model:
        get_model(args.model)
        config = EstimatorConfig(config.name, args.model, config.settings, config.features)
    calibration = Calibration.from_dict(meta["calibration"]) if "calibration" in meta else None
    if args.scale is not None or args.center is not None:
        calibration = _foreign_calibration(args, calibration)
    capture = meta.get("capture", {})
    markers = np.asarray(capture["markers_m"], dtype=float).reshape(-1, 2) if "markers_m" in capture else None
    n_markers = args.markers or (len(markers) if markers is not None else get_model(config.model).min_points)
    protocol = meta.get("protocol", {})
    run = meta.get("run", {})
    return LogContext(config, calibration, n_markers, markers, run.get("profile_start_s"),
                      [tuple(s) for s in protocol.get("segments", [])], float(protocol.get("transient_s", 0.5)),
                      protocol.get("duration_s"), logged_model)


def _foreign_calibration(args, calibration: Calibration | None) -> Calibration:
    if args.center is None:
        raise AnalysisError("--scale needs --center X,Y (pixel column, row of the image-plane origin)")
    try:
        cx, cy = (float(v) for v in args.center.split(","))
    except ValueError:
        raise AnalysisError(f"--center {args.center!r}: expected X,Y in pixels, e.g. --center 160,120") from None
    scale = args.scale if args.scale is not None else (calibration.scale if calibration else 1.0)
    if not scale > 0:
        raise AnalysisError(f"--scale {scale!r}: must be positive px per m")
    return Calibration(np.array([[scale, 0.0, 0.0], [0.0, scale, 0.0]]), (cx, cy))


def extract_track(reader: LogReader, context: LogContext, image_topic: str | None, progress=None) -> Track:
    """Stream every frame through the feature extractor; keep only the points."""
    extractor = None
    t, seq, points = [], [], []
    size = (0, 0)
    for frame in reader.frames(image_topic):
        if extractor is None:
            size = (frame.image.shape[1], frame.image.shape[0])
            pp = context.calibration.principal_point if context.calibration else ((size[0] - 1) / 2, (size[1] - 1) / 2)
            extractor = build_extractor(context.config, context.n_markers, pp)
        t.append(frame.t)
        seq.append(frame.seq)
        points.append(extractor.extract(frame.image))
        if progress is not None and len(t) % 30 == 0:
            progress(len(t))
    if progress is not None:
        progress(len(t))
    if not t:
        raise AnalysisError(f"{reader.path}: the image topic has no frames")
    return Track(np.asarray(t), np.asarray(seq), np.asarray(points, dtype=float), size)


def estimate_track(track: Track, config: EstimatorConfig, overrides: dict) -> tuple:
    """Run one estimator over a track, frame by frame as online: (estimator, values (N,k), flags)."""
    est = build_estimator(config, overrides)
    values, flags = [], []
    for t, seq, pts in zip(track.t, track.seq, track.points):
        e = est.update(float(t), pts, int(seq))
        values.append([e.params[p] for p in est.model.params])
        flags.append(tuple(e.flags))
    return est, np.asarray(values, dtype=float).reshape(len(track.t), -1), flags


class _SampledTrajectory:
    """The commanded motion as logged on /stage/command, interpolated (for models not logged)."""

    def __init__(self, t: np.ndarray, position: np.ndarray, velocity: np.ndarray):
        self.t, self.p, self.v = t, position, velocity
        self.duration = float(t[-1] - t[0])

    def _interp(self, values: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, self.t, values[:, i]) for i in range(values.shape[1])], axis=1)

    def position(self, t):
        return self._interp(self.p, np.atleast_1d(t))

    def velocity(self, t):
        return self._interp(self.v, np.atleast_1d(t))


def expected_for(reader: LogReader, context: LogContext, model, track: Track) -> np.ndarray | None:
    """Expected parameters at each frame: as logged when the model is the logged one, else recomputed
    from the logged commands; None for foreign logs."""
    if context.logged_model == model.name:
        by_seq = {m["seq"]: m["params"] for _, m in reader.messages("/expected")}
        if by_seq:
            return np.asarray([[_num(by_seq.get(int(s), {}).get(p)) for p in model.params] for s in track.seq])
    if context.calibration is None or context.markers is None:
        return None
    cmds = list(reader.messages("/stage/command"))
    if not cmds:
        return None
    traj = _SampledTrajectory(np.array([m["t"] for _, m in cmds]), np.array([m["position"] for _, m in cmds]),
                              np.array([m["velocity"] for _, m in cmds]))
    return expected_params(model, traj, track.t, context.markers, context.calibration)


def _num(v) -> float:
    return math.nan if v is None else float(v)


def _profile_time(track: Track, context: LogContext) -> np.ndarray:
    start = context.profile_start if context.profile_start is not None else float(track.t[0])
    return track.t - start


def metrics_for(track: Track, context: LogContext, params, expected, estimated) -> dict:
    if expected is None:
        return {}
    return score(_profile_time(track, context), expected, estimated, tuple(params), context.segments,
                 context.transient, context.duration)


# ---- commands ------------------------------------------------------------------------------

def _parse_overrides(args) -> dict:
    from rig.cli import _parse_set

    return _parse_set(args.set)


def cmd_analyze(args) -> int:
    from rig.cli import Progress

    overrides = _parse_overrides(args)
    with LogReader(args.log) as reader:
        context = read_context(reader, args)
        progress = Progress("analyze")
        total = max(1, max((t["count"] for t in reader.summary()["topics"] if t["topic"] == args.image_topic
                            or (args.image_topic is None and "Image" in t["schema"])), default=1))
        track = extract_track(reader, context, args.image_topic,
                              progress=(lambda n: progress(min(n / total, 1.0), None, f"{n} frames"))
                              if progress.enabled else None)
        progress.done()
        est, estimated, flags = estimate_track(track, context.config, overrides)
        model = est.model
        expected = expected_for(reader, context, model, track)
        metrics = metrics_for(track, context, model.params, expected, estimated)
        if args.out:
            _write_analysis_log(reader, args, context, track, est, estimated, flags, expected)
    if args.csv:
        write_csv(sys.stdout if args.csv == "-" else args.csv, track.t, model.params, estimated)
    if args.plot:
        from rig.plot import plot_run

        plot_run(args.plot, f"{Path(args.log).name}: {est.name} / {model.name}", _profile_time(track, context),
                 model.params, estimated, expected, track.points, None, context.segments)
    if args.json:
        print(summary_json(model.name, est.name, model.params, len(track.t), metrics, settings=est.settings))
    else:
        human = sys.stderr if args.csv == "-" else sys.stdout  # keep stdout pure CSV when piping
        print(f"{args.log}: {len(track.t)} frames, estimator {est.name}, model {model.name}", file=human)
        print(metrics_table(metrics) if metrics else "no expected values in this log: estimates only", file=human)
        for label, path in (("csv", args.csv), ("plot", args.plot), ("log", args.out)):
            if path and path != "-":
                print(f"{label}: {path}", file=human)
    return 0


def _write_analysis_log(reader: LogReader, args, context: LogContext, track: Track, est, estimated, flags,
                        expected) -> None:
    """A new MCAP with the frames, the new features and estimates, and the old metadata + new settings."""
    from rig.recorder import Recorder

    meta = reader.metadata()
    with Recorder(args.out, time_offset=float(meta.get("clock", {}).get("time_offset", 0.0))) as rec:
        for name, values in meta.items():
            if name != "estimator":
                rec.metadata(name, values)
        rec.metadata("estimator", {**EstimatorConfig(est.name, est.model.name, est.settings,
                                                     context.config.features).as_dict(),
                                   "effective": est.settings, "source_log": str(args.log)})
        for i, frame in enumerate(reader.frames(args.image_topic)):
            rec.image(frame)
            pts = track.points[i]
            if context.calibration is not None:
                rec.annotations(frame.t, frame.seq, context.calibration.to_pixels(pts))
            rec.features(frame.t, frame.seq, pts)
            rec.estimate(frame.t, frame.seq, est.model.name, est.name,
                         dict(zip(est.model.params, map(float, estimated[i]))), flags[i])
            if expected is not None:
                rec.expected(frame.t, frame.seq, dict(zip(est.model.params, map(float, expected[i]))))


# the one knob per estimator that trades noise against lag, swept by `rig compare --plot`
KNOBS: dict[str, tuple[str | None, tuple]] = {
    "smo": ("tau_p", (0.005, 0.01, 0.02, 0.05, 0.1, 0.2)),
    "stsmo": ("tau_p", (0.005, 0.01, 0.02, 0.05, 0.1, 0.2)),
    "kalman": ("q", (0.001, 0.01, 0.1, 1.0, 10.0, 100.0)),
    "fdls": (None, (None,)),
}


def _config_for(name: str, context: LogContext) -> EstimatorConfig:
    if name == context.config.name:
        return context.config
    return EstimatorConfig(name, context.config.model, rig_defaults(name), context.config.features)


def cmd_compare(args) -> int:
    names = [n.strip() for n in args.estimators.split(",") if n.strip()]
    for n in names:
        list_settings(n)
    rows, sweeps = {}, {}
    with LogReader(args.log) as reader:
        context = read_context(reader, args)
        track = extract_track(reader, context, args.image_topic)
        expected = None
        for name in names:
            config = _config_for(name, context)
            est, estimated, _ = estimate_track(track, config, {})
            if expected is None:
                expected = expected_for(reader, context, est.model, track)
            rows[name] = metrics_for(track, context, est.model.params, expected, estimated)
            if args.plot and expected is not None:
                knob, values = KNOBS.get(name, (None, (None,)))
                sweeps[name] = [(value, metrics_for(track, context, est.model.params, expected,
                                                    estimate_track(track, config, {knob: value} if knob else {})[1]))
                                for value in values]
    if args.plot:
        if not sweeps:
            raise AnalysisError(f"{args.log}: no expected values in this log, nothing to plot against")
        from rig.plot import plot_tradeoff

        plot_tradeoff(args.plot, f"{Path(args.log).name}: RMSE against lag ({context.config.model})",
                      {n: (KNOBS.get(n, (None,))[0], s) for n, s in sweeps.items()})
    if args.json:
        print(json.dumps({"model": context.config.model, "frames": len(track.t), "estimators": rows}, default=str))
        return 0
    for name, metrics in rows.items():
        print(f"== {name} ({context.config.model}, {len(track.t)} frames)")
        print(metrics_table(metrics) if metrics else "no expected values in this log")
    if args.plot:
        print(f"plot: {args.plot}")
    return 0


def cmd_info(args) -> int:
    with LogReader(args.log) as reader:
        summary = reader.summary()
        meta = reader.metadata()
    if args.json:
        print(json.dumps({"summary": summary, "metadata": meta}, default=str))
        return 0
    print(f"{args.log}")
    print(f"  duration {summary['duration']:.3f} s, {summary['messages']} messages"
          + ("" if summary.get("complete", True) else "  (file not finished cleanly: recovered by scanning)"))
    for topic in summary["topics"]:
        print(f"  {topic['topic']:<22} {topic['schema']:<28} {topic['count']:>7}")
    for name, values in meta.items():
        text = json.dumps(values, default=str)
        print(f"  [{name}] {text if len(text) < 160 else text[:157] + '...'}")
    return 0


def add_commands(sub) -> None:
    def common(p):
        p.add_argument("log", help="MCAP log (a rig run, or a foreign log with images)")
        p.add_argument("--model", help="motion model: translation, rotation, rigid, affine (default: the log's)")
        p.add_argument("--image-topic", help="image topic (default: the first image topic found)")
        p.add_argument("--scale", type=float, help="foreign logs: px per m of the image plane")
        p.add_argument("--center", help="foreign logs: X,Y pixel column,row of the image-plane origin")
        p.add_argument("--markers", type=int, help="number of marks to track (default: the log's)")

    a = sub.add_parser("analyze", help="re-extract features and re-estimate from a log",
                       description="Stream the logged frames through feature extraction and an estimator "
                                   "(the log's own settings unless overridden) and compare against the "
                                   "logged expected motion.")
    common(a)
    a.add_argument("--estimator", help="smo, fdls, kalman, stsmo (default: the log's)")
    a.add_argument("--set", action="append", metavar="KEY=VALUE", help="override an estimator setting (repeatable)")
    a.add_argument("--csv", metavar="PATH", help="write t,<param>,... per frame ('-' for stdout)")
    a.add_argument("--json", action="store_true", help="print one JSON summary object on stdout")
    a.add_argument("--out", metavar="NEW.mcap", help="write a new log with the new features and estimates")
    a.add_argument("--plot", metavar="PNG", help="write expected vs estimated plot")
    a.set_defaults(func=cmd_analyze)

    c = sub.add_parser("compare", help="side-by-side metrics of several estimators on one log")
    common(c)
    c.add_argument("--estimators", default="smo,fdls,kalman,stsmo", help="comma-separated (default: all)")
    c.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    c.add_argument("--plot", metavar="PNG", help="RMSE against lag, sweeping each estimator's smoothing knob "
                                               "(smo/stsmo tau_p, kalman q)")
    c.set_defaults(func=cmd_compare)

    i = sub.add_parser("info", help="topics, counts, duration, metadata of a log")
    i.add_argument("log")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)
