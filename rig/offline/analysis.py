"""Re-analysis of one log, in two picklable stages so a pool or a cluster can run them.

prepare(): stream the frames through the feature extractor (the expensive part, once per log) and
gather what estimation needs: the tracked points, the log's context and the expected values. The
result is a few numbers per frame, cheap to send to another process.
estimate(): run one estimator with one set of settings over a prepared log and score it. A sweep
or a comparison is many estimate() calls on one prepare().

Both are plain functions of their arguments, so results are identical whichever way they run
(inline, process pool, Dask). With the log's own settings and no overrides, the chain repeats the
online one exactly: estimates equal the logged ones bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ground.errors import BadInput, UnknownSetting
from estimator.models import get_model
from estimator.registry import derived_settings, list_settings
from rig.core.calibration import Calibration
from rig.core.estimator_config import (EstimatorConfig, build_estimator, build_extractor, fill_from_expected,
                                       fill_gain, rig_defaults)
from rig.core.expected import expected_params
from rig.core.host import starvation
from rig.core.settings_check import check_config
from rig.core.tracking import chosen, for_new_run, merged_flags, split_settings, tracker_name, with_tracker
from estimator.trackers.registry import list_settings as tracker_settings
from rig.offline.speeds import robust_speed
from estimator.flags import TRACKING_LOST
from estimator.trackers.state import UnsupportedModel
from rig.log.reader import LogReader
from rig.log.recordings import open_log
from rig.offline.verdict import analysis_verdict, read_outcome
from rig.core.series import MotionSeries
from rig.core.verdict import Verdict, stage_late_line
from rig.core.accuracy import FrameSampler, check as accuracy_check
from rig.core.delay import result_lag, settings_delay
from estimator.smoothing import (check_smoother, departure, evidence_fit, forward_backward, fused_flags,
                                 reversed_times, unmeasured)
from rig.log.outcome import Outcome


MIN_SCALE, MAX_SCALE = 1e-3, 1e12  # px per m a foreign log's --scale may give
MAX_PIXELS = 1e6  # |--center| in px
DEFAULT_SMOOTHER = "auto"  # a recording rig did not make: the fit where its verdict holds; else causal, or zero-lag where the causal estimate lags (reason `lags`)


class AnalysisError(BadInput):
    """The log cannot be analysed as asked (bad option for this log); names the reason."""


@dataclass(frozen=True)
class AnalysisOptions:
    """What the user asked for, beyond the log's own settings (argparse args fit this shape)."""

    estimator: str | None = None
    model: str | None = None
    image_topic: str | None = None
    scale: float | None = None  # foreign logs: px per m
    center: str | None = None  # foreign logs: "X,Y" pixel column, row of the image-plane origin
    markers: int | None = None
    features: str | None = None  # the tracker (default: the log's; a foreign log's: auto)
    feature_settings: dict | None = None  # the tracker's settings from --set, over the log's

    def with_settings(self, settings: dict) -> tuple["AnalysisOptions", dict]:
        """KEY=VALUE settings split as `rig analyze --set` and `rig.analyze(**settings)` both split
        them: keys a tracker knows go to the tracker (frames are tracked once per log, with them),
        the others are returned as the estimator's overrides."""
        tracker, estimator = split_settings(settings)
        return (replace(self, feature_settings=tracker) if tracker else self), estimator

    def key(self) -> tuple:
        """These options as a hashable value (feature_settings is a dict), for caching a prepared log."""
        return tuple(tuple(sorted((k, repr(v)) for k, v in value.items())) if isinstance(value, dict) else value
                     for value in (getattr(self, name) for name in self.__dataclass_fields__))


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
    logged_estimator: str | None = None  # the estimator the run itself used (None: foreign log)
    tail: float | None = None  # s a run went on after its profile (None: foreign log)
    starved: tuple[int, float] = (0, 0.0)  # frame deadlines the host missed during the run, longest (s)
    stage_late: str = ""  # the stage driver's loop ran late during the run (rig.core.verdict.stage_late_line)
    estimator_named: bool = False  # the user named the estimator (--estimator): its answer is what was asked

    def after_end(self, t: float) -> bool:
        """Whether a frame at t came after the run's frame loop ended (logged, never estimated)."""
        if self.profile_start is None or self.duration is None or self.tail is None:
            return False
        return t - self.profile_start > self.duration + self.tail


@dataclass
class Track:
    t: np.ndarray  # run time of each frame (s), strictly increasing
    seq: np.ndarray
    points: np.ndarray  # (N, M, 2) image-plane px, NaN where not found
    size: tuple[int, int]  # width, height
    file_index: np.ndarray  # position of each kept frame among the topic's frames in file order
    states: list = field(default_factory=list)  # the tracker's TrackState of each frame
    chosen: tuple[str, str] | None = None  # (tracker, why) when auto chose one
    samples: FrameSampler | None = None  # reduced frame pairs for the photometric check (rig.core.accuracy)
    principal_point: tuple[float, float] | None = None  # pixel column, row of the image-plane origin


@dataclass
class PreparedLog:
    """Everything estimate() needs from one log, small enough to ship to a worker."""

    path: str
    context: LogContext
    track: Track
    expected: np.ndarray | None  # (N, k) for context.config.model, None without expectations
    notes: list[str] = field(default_factory=list)  # what was lost or repaired on the way
    outcome: Outcome | None = None  # how the logged run ended (rig.log.outcome)
    fps: float | None = None  # the capture's nominal frame rate, where the log says it


@dataclass
class Result:
    """One estimator run over one prepared log."""

    path: str
    estimator: str
    model: str
    params: tuple[str, ...]
    settings: dict
    overrides: dict
    frames: int
    estimated: np.ndarray
    flags: list[tuple[str, ...]]
    metrics: dict
    verdict: Verdict | None = None  # the data-quality verdict (rig.offline.verdict)
    notes: list[str] = field(default_factory=list)  # what this estimate's reader must know (the smoother auto chose)
    smoother: str = "causal"  # the estimate's: causal, zero-lag or fit (asked for, or auto's choice)


# ---- context -------------------------------------------------------------------------------

def read_context(reader: LogReader, options: AnalysisOptions) -> LogContext:
    meta = reader.metadata()
    logged = meta.get("estimator")
    missing = [key for key in ("name", "model") if key not in logged] if logged else []
    if missing:  # dropped by the reader as damaged, or never written
        raise AnalysisError(f"{reader.path}: its estimator record has no {' or '.join(missing)}")
    config = EstimatorConfig.from_dict(logged) if logged else EstimatorConfig("smo", "translation",
                                                                              rig_defaults("smo"), for_new_run({}))
    logged_model = config.model if logged else None
    logged_estimator = config.name if logged else None
    if options.estimator and options.estimator != config.name:
        config = config_for(options.estimator, config)
    if options.model:
        get_model(options.model)
        config = EstimatorConfig(config.name, options.model, config.settings, config.features)
    if options.features or options.feature_settings:
        config = EstimatorConfig(config.name, config.model, config.settings,
                                 with_tracker(config.features, options.features, options.feature_settings))
    calibration = Calibration.from_dict(meta["calibration"]) if "calibration" in meta else None
    if options.scale is not None or options.center is not None:
        calibration = _foreign_calibration(options, calibration, recording_scale(meta))
    capture = meta.get("capture", {})
    markers = np.asarray(capture["markers_m"], dtype=float).reshape(-1, 2) if "markers_m" in capture else None
    n_markers = options.markers or (len(markers) if markers is not None else get_model(config.model).min_points)
    protocol = meta.get("protocol", {})
    run = meta.get("run", {})
    return LogContext(config, calibration, n_markers, markers, run.get("profile_start_s"),
                      [tuple(s) for s in protocol.get("segments", [])], float(protocol.get("transient_s", 0.5)),
                      protocol.get("duration_s"), logged_model, logged_estimator, run.get("tail_s"),
                      starvation((meta.get("capture_path") or {}).get("overruns") or {}),
                      stage_late_line((meta.get("outcome") or {}).get("stage_timing")),
                      estimator_named=bool(options.estimator))


def config_for(name: str, logged: EstimatorConfig) -> EstimatorConfig:
    """The log's own config for its own estimator; another estimator gets the rig's defaults."""
    if name == logged.name:
        return logged
    list_settings(name)  # unknown estimator -> ValueError naming the known ones
    return EstimatorConfig(name, logged.model, rig_defaults(name), logged.features)


def recording_scale(meta: dict) -> float | None:
    """px per m from a recording's own pixel size (OME PhysicalSizeX, ND2 voxel size), if it has one."""
    size = (meta.get("recording") or {}).get("pixel_size_m")
    return 1.0 / size if isinstance(size, (int, float)) and size > 0 else None


def recording_notes(reader: LogReader, options: AnalysisOptions) -> list[str]:
    """What a recording's reader must know: frame times nominal rather than measured, and the
    pixel size the file offers as the scale."""
    out = []
    source = getattr(reader, "frame_time_source", None)
    if source and "nominal" in source:
        out.append(f"frame times are {source}: rates, lags and stalls are only as good as that rate")
    scale = recording_scale(reader.metadata())
    if scale is not None:
        used = options.scale is None and options.center is not None
        out.append(f"the file gives a pixel size of {1e6 / scale:g} um: "
                   + (f"used as the scale ({scale:g} px/m)" if used else
                      f"give --center X,Y to use it as the scale ({scale:g} px/m)" if options.scale is None
                      else "--scale given overrides it"))
    return out


def _foreign_calibration(options: AnalysisOptions, calibration: Calibration | None,
                         offered: float | None = None) -> Calibration:
    if options.center is None:
        raise AnalysisError("--scale needs --center X,Y (pixel column, row of the image-plane origin)")
    try:
        cx, cy = (float(v) for v in str(options.center).split(","))
        if not (abs(cx) < MAX_PIXELS and abs(cy) < MAX_PIXELS):  # NaN and inf fail too
            raise ValueError
    except ValueError:
        raise AnalysisError(f"--center {options.center!r}: expected X,Y in pixels (finite, under {MAX_PIXELS:g}), "
                            "e.g. --center 160,120") from None
    scale = (options.scale if options.scale is not None else calibration.scale if calibration
             else offered if offered is not None else 1.0)
    if not MIN_SCALE <= scale <= MAX_SCALE:  # NaN fails too
        raise AnalysisError(f"--scale {scale!r}: must be px per m in {MIN_SCALE:g}..{MAX_SCALE:g}")
    return Calibration(np.array([[scale, 0.0, 0.0], [0.0, scale, 0.0]]), (cx, cy))


# ---- stage 1: frames -> track ----------------------------------------------------------------

Progress = Callable[[int], None]  # called with the number of frames done so far


def extract_track(reader: LogReader, context: LogContext, image_topic: str | None,
                  progress: Progress | None = None, notes: list[str] | None = None,
                  also: dict[str, list] | None = None) -> Track:
    """Stream every frame through the feature extractor; keep only the points. `also`: other
    topics gathered in the same read (LogReader.frames).

    Frames are stamped by the message's own time where it has one, which need not be the file
    order: the track is put in time order and a repeated stamp keeps its first frame (notes say
    how many of each)."""
    extractor = None
    t, seq, points, states = [], [], [], []
    size = (0, 0)
    choice = None
    samples = FrameSampler()
    for frame in reader.frames(image_topic, also):
        if context.after_end(frame.t):
            continue  # the frame that ended the run, and any still buffered then: the run estimated none
        if extractor is None:
            size = (frame.image.shape[1], frame.image.shape[0])
            pp = context.calibration.principal_point if context.calibration else ((size[0] - 1) / 2, (size[1] - 1) / 2)
            try:
                extractor = build_extractor(context.config, context.n_markers, pp)
            except BadInput as exc:  # unknown tracker or setting, a model it cannot support
                raise AnalysisError(f"{reader.path}: features: {exc}") from exc
        t.append(frame.t)
        seq.append(frame.seq)
        samples.add(len(t) - 1, frame.image)
        try:
            points.append(extractor.extract(frame.image))
        except UnsupportedModel as exc:  # auto chose a tracker that cannot support the model
            raise AnalysisError(f"{reader.path}: frame {len(t) - 1}: {exc}") from exc
        states.append(extractor.state)
        if choice is None:
            choice = chosen(extractor)
        if progress is not None and len(t) % 30 == 0:
            progress(len(t))
    if progress is not None:
        progress(len(t))
    if not t:
        raise AnalysisError(f"{reader.path}: the image topic has no frames")
    track = Track(np.asarray(t), np.asarray(seq), _same_width(points), size, np.arange(len(t)), states, choice,
                  samples, pp)
    return _in_time_order(track, notes if notes is not None else [])


def _same_width(points: list[np.ndarray]) -> np.ndarray:
    """(N, M, 2) from per-frame rows: frames before `auto` chose a tracker with more points are all
    NaN, and padded with NaN rows (the estimator sees no points either way)."""
    width = max(len(p) for p in points)
    out = np.full((len(points), width, 2), np.nan)
    for i, p in enumerate(points):
        out[i, :len(p)] = p
    return out


def _in_time_order(track: Track, notes: list[str]) -> Track:
    """Sort by stamp (stable) and drop frames whose stamp repeats an earlier one."""
    back = int(np.sum(np.diff(track.t) < 0))
    order = np.argsort(track.t, kind="stable")
    t = track.t[order]
    keep = np.concatenate(([True], np.diff(t) > 0))
    if back:
        notes.append(f"{back} frame(s) stamped earlier than the frame before them: put back in time order")
    if not keep.all():
        notes.append(f"{int((~keep).sum())} frame(s) repeat an earlier frame's stamp: dropped")
    if not back and keep.all():
        return track
    rows = order[keep]
    states = [track.states[i] for i in rows] if track.states else []
    return Track(track.t[rows], track.seq[rows], track.points[rows], track.size, track.file_index[rows], states,
                 track.chosen, track.samples, track.principal_point)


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


def expected_topics(reader: LogReader, context: LogContext, model_name: str) -> list[str]:
    """The topics expected_for() reads for this model, in the order it tries them (so prepare
    can gather them in the same read of the log as the frames)."""
    names = {t["topic"] for t in reader.summary()["topics"]}
    out = []
    if context.logged_model == get_model(model_name).name and "/expected" in names:
        out.append("/expected")
    if context.calibration is not None and context.markers is not None and "/stage/command" in names:
        out.append("/stage/command")
    return out


def expected_for(reader: LogReader, context: LogContext, model_name: str, track: Track,
                 read: dict[str, list] | None = None) -> np.ndarray | None:
    """Expected parameters at each frame: as logged when the model is the logged one, else recomputed
    from the logged commands; None for foreign logs. `read`: topics already read, (t, payload) each."""
    model = get_model(model_name)
    read = read or {}
    wanted = expected_topics(reader, context, model_name)

    def messages(topic: str) -> list:
        return read[topic] if topic in read else list(reader.messages(topic))

    if "/expected" in wanted:
        by_seq = {m["seq"]: m["params"] for _, m in messages("/expected")}
        if by_seq:
            return np.asarray([[_num(by_seq.get(int(s), {}).get(p)) for p in model.params] for s in track.seq])
    if "/stage/command" not in wanted:
        return None
    cmds = messages("/stage/command")
    if not cmds:
        return None
    traj = _SampledTrajectory(np.array([m["t"] for _, m in cmds]), np.array([m["position"] for _, m in cmds]),
                              np.array([m["velocity"] for _, m in cmds]))
    return expected_params(model, traj, track.t, context.markers, context.calibration)


def _num(v) -> float:
    return math.nan if v is None else float(v)


def prepare(path: str | Path, options: AnalysisOptions, progress: Progress | None = None) -> PreparedLog:
    """Stage 1 for one log: track, context, expected values and notes."""
    notes: list[str] = []
    with open_log(path) as reader:
        context = read_context(reader, options)
        try:  # the log's own settings obey the command line's rules, checked before any frame
            check_config(context.config, context.n_markers)
        except BadInput as exc:
            raise AnalysisError(f"{path}: {exc}") from exc
        # the topic the expected values come from is read with the frames (the model stays put;
        # a fallback, an /expected with no message, reads /stage/command afterwards)
        side: dict[str, list] = {topic: [] for topic in expected_topics(reader, context, context.config.model)[:1]}
        track = extract_track(reader, context, options.image_topic, progress, notes, side)
        notes.extend(tracking_notes(track))
        if context.logged_model is None:
            context.config = _gain_from_track(context.config, track)
        expected = expected_for(reader, context, context.config.model, track, side)
        notes[:0] = list(getattr(reader, "losses", [])) + recording_notes(reader, options)
        outcome = read_outcome(reader)
        fps = reader.metadata().get("capture", {}).get("fps")
    return PreparedLog(str(path), context, track, expected, notes, outcome,
                       float(fps) if isinstance(fps, (int, float)) and fps > 0 else None)


def tracking_notes(track: Track) -> list[str]:
    """What the tracker says a reader of the table must know: the tracker auto chose, and frames
    on which tracking was lost (their estimates are held values, not measurements)."""
    out = []
    if track.chosen is not None:
        out.append(f"tracker auto chose {track.chosen[0]}: {track.chosen[1]}")
    lost = [s for s in track.states if TRACKING_LOST in s.flags]
    if lost:
        reasons = sorted({s.reason for s in lost if s.reason})
        out.append(f"tracking lost on {len(lost)} of {len(track.states)} frames "
                   f"({100 * len(lost) / len(track.states):.1f} %)" + (f": {'; '.join(reasons[:3])}" if reasons else ""))
    return out


def _gain_from_track(config: EstimatorConfig, track: Track) -> EstimatorConfig:
    """A foreign log has no profile to size a switching gain from (derive_settings), but its track
    shows how fast the points move: fill_gain at the fastest outlier-rejected speed, unless set."""
    if "gain" not in derived_settings(config.name).values() or len(track.t) < 3:
        return config
    fastest = robust_speed(track.t, track.points, [s.status for s in track.states])
    return EstimatorConfig(config.name, config.model, fill_gain(config.name, config.settings, fastest),
                           config.features)


def frame_count(path: str | Path, image_topic: str | None = None) -> int:
    """Frames on the image topic by the log's summary (for progress); 0 when unknown."""
    try:
        with open_log(path) as reader:
            listed = reader.summary()["topics"]
    except ValueError:
        return 0
    counts = [t["count"] for t in listed if t["topic"] == image_topic or (image_topic is None and "Image" in t["schema"])]
    return max(counts, default=0)


# ---- stage 2: track -> estimates -> metrics ----------------------------------------------------

def profile_time(track: Track, context: LogContext) -> np.ndarray:
    start = context.profile_start if context.profile_start is not None else float(track.t[0])
    return track.t - start


def series_of(prepared: PreparedLog, params: tuple[str, ...], estimated: np.ndarray) -> MotionSeries:
    """An estimator's output over a prepared log, on profile time, ready to score and plot."""
    c = prepared.context
    return MotionSeries(profile_time(prepared.track, c), tuple(params), estimated, prepared.expected,
                        prepared.track.points, c.segments, c.transient, c.duration)


def estimate_track(track: Track, config: EstimatorConfig, overrides: dict) -> tuple:
    """Run one estimator over a track, frame by frame as online: (estimator, values (N,k), flags)."""
    est = build_estimator(config, overrides)
    values, flags = [], []
    states = track.states or [None] * len(track.t)
    for t, seq, pts, state in zip(track.t, track.seq, track.points, states):
        e = est.update(float(t), pts, int(seq))
        values.append([e.params[p] for p in est.model.params])
        flags.append(merged_flags(e.flags, state))
    return est, np.asarray(values, dtype=float).reshape(len(track.t), -1), flags


def unknown_setting(estimator: str, tracker: str, given: dict, error: UnknownSetting) -> UnknownSetting:
    """The error for a --set key neither the estimator nor the tracker knows (--set reaches both):
    with a close match, that match and the settings of its owner; else both lists, labelled."""
    import difflib

    from estimator.registry import estimator_class

    own = [*list_settings(estimator), *estimator_class(estimator).ALIASES]
    tracked = list(tracker_settings(tracker))
    unknown = [k for k in given if k not in own and k not in tracked]
    if not unknown:
        return UnknownSetting(str(error))
    key = unknown[0]
    match = difflib.get_close_matches(key, own + tracked, n=1, cutoff=0.6)
    if match:
        kind, names = (f"estimator {estimator}", own) if match[0] in own else (f"tracker {tracker}", tracked)
        return UnknownSetting(f"unknown setting '{key}': did you mean '{match[0]}'? (the {kind}'s settings: "
                              f"{', '.join(names)})")
    return UnknownSetting(f"unknown setting '{key}' (estimator {estimator}: {', '.join(own)}; "
                          f"tracker {tracker}: {', '.join(tracked)})")


def estimate(prepared: PreparedLog, estimator: str | None = None, overrides: dict | None = None) -> Result:
    """Stage 2: one estimator (default: the log's, or the one asked for) with overrides, scored."""
    config = prepared.context.config if estimator is None else config_for(estimator, prepared.context.config)
    if config.name != prepared.context.logged_estimator:  # the run's own settings stay exactly as logged
        settings = fill_from_expected(config.name, config.settings, prepared.expected, prepared.track.t)
        config = EstimatorConfig(config.name, config.model, settings, config.features)
    overrides = dict(overrides or {})
    asked = check_smoother(str(overrides.pop("smoother", DEFAULT_SMOOTHER)))
    try:
        est, values, flags = estimate_track(prepared.track, config, overrides)
        smoother, notes, scored = asked, [], None
        departed = fit_error = None
        context = prepared.context
        recording = asked == "auto" and estimator is None and not overrides and not context.estimator_named \
            and context.logged_estimator is None
        if recording and not any(r.code == "uncertain"  # (which needs no photometric check)
                                 for r in _scored(prepared, est, values, flags, "causal", photometric=False)[1].reasons):
            # the default analysis of a recording no run of rig's made: no run to repeat and no
            # estimator named or tuned to compare (sweep, compare), so the fit where its evidence
            # holds; not where the causal estimate scatters over its limit: at that noise floor a
            # tracker's bias is as likely as its noise, and the fit takes out only the noise
            fitted, fit_departed, fit_errors = _fitted(prepared.track, config, values)
            fit_scored = _scored(prepared, est, fitted, flags, "fit", fit_departed, fit_errors)
            if fit_scored[1].trustworthy:
                smoother, values, departed, fit_error, scored = "fit", fitted, fit_departed, fit_errors, fit_scored
                notes.append("smoother auto chose fit (offline only): a recording rig did not make, and the fit's "
                             "own checks hold; --smooth causal gives the causal estimate")
        if asked == "auto" and smoother == "auto":  # causal, unless the causal estimate's verdict says it lags
            scored = _scored(prepared, est, values, flags, "causal")
            lags = next((r for r in scored[1].reasons if r.code == "lags"), None)
            smoother = "causal" if lags is None else "zero-lag"
            if lags is not None:
                notes.append(f"smoother auto chose zero-lag (offline only), as the causal estimate lags: {lags.text}; "
                             "--smooth causal gives the causal estimate")
        if smoother == "zero-lag":
            values, flags, departed = _zero_lag(prepared.track, config, overrides, values, flags, est, prepared.fps)
            scored = None
        elif smoother == "fit" and scored is None:
            values, departed, fit_error = _fitted(prepared.track, config, values)
        metrics, verdict = scored or _scored(prepared, est, values, flags, smoother, departed, fit_error)
    except UnknownSetting as exc:  # an unknown key: the close match, and the names of its kind only
        raise unknown_setting(config.name, tracker_name(config.features), overrides, exc) from exc
    if asked in ("zero-lag", "fit"):  # asked for (auto's choice is the result's smoother, not an override)
        overrides["smoother"] = asked
    return Result(prepared.path, est.name, est.model.name, tuple(est.model.params), dict(est.settings), overrides,
                  len(prepared.track.t), values, flags, metrics, verdict, notes, smoother)


def _scored(prepared: PreparedLog, est, values: np.ndarray, flags: list, smoother: str,
            departed: np.ndarray | None = None, fit_error: np.ndarray | None = None,
            photometric: bool = True) -> tuple[dict, Verdict]:
    """The metrics against the expected values (if any) and the data-quality verdict of one estimate
    (departed: a zero-lag estimate's or a fit's departure from the chord velocities, fit_error: a
    fit's standard error per frame, estimator.smoothing; photometric False: without the frames'
    photometric check, for a decision that needs none of its reasons)."""
    params = tuple(est.model.params)
    metrics = series_of(prepared, params, values).metrics()
    fps = prepared.fps or _frame_rate(prepared.track.t)
    lag, source = (0.0, "zero-lag") if smoother in ("zero-lag", "fit") and not metrics else \
        result_lag(metrics, est.name, est.model.name, dict(est.settings), fps)
    accuracy = _accuracy(prepared.track, values, est.model.name) if photometric else None
    return metrics, analysis_verdict(prepared, params, values, flags, est.model.name, est.settings,
                                     accuracy=accuracy, lag=(lag, source), departed=departed, fit_error=fit_error)


def _zero_lag(track: Track, config: EstimatorConfig, overrides: dict, values: np.ndarray, flags: list, est,
              fps: float | None):
    """The forward run and a run over the time-reversed track fused per frame by their evidence
    against the frame pairs' chord velocities (estimator.smoothing): offline only, it uses frames
    after each instant. Returns the estimate, its flags and its departure from the chords."""
    rows = slice(None, None, -1)
    backward = Track(reversed_times(track.t), track.seq[rows], track.points[rows], track.size,
                     track.file_index[rows], track.states[rows] if track.states else [])
    _, back_values, back_flags = estimate_track(backward, config, overrides)
    _, chords, _ = estimate_track(track, config_for("fdls", config), {})
    delay = settings_delay(est.name, est.model.name, dict(est.settings), fps or _frame_rate(track.t)) or 0.0
    fused, shares = forward_backward(track.t, values, back_values, delay, chords)
    return fused, fused_flags(track.t, delay, flags, back_flags, shares), departure(track.t, fused, chords)


def _fitted(track: Track, config: EstimatorConfig, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame pairs' chord velocities fitted between velocity steps at the bandwidth the data
    choose (estimator.smoothing.evidence_fit): offline only, it uses frames after each instant.
    Frames no fit reaches keep the causal estimate. Returns the estimate, its departure from the
    chords and its standard error per frame."""
    _, chords, chord_flags = estimate_track(track, config_for("fdls", config), {})
    fitted, _, errors = evidence_fit(track.t, chords, values, unmeasured(chord_flags))
    return fitted, departure(track.t, fitted, chords), errors


def _frame_rate(t: np.ndarray) -> float:
    dt = np.diff(t)
    return 1.0 / float(np.median(dt[dt > 0])) if np.any(dt > 0) else 30.0


def _accuracy(track: Track, values: np.ndarray, model: str) -> dict | None:
    """The photometric check's numbers on the track's sampled frames (rig.core.accuracy)."""
    if track.samples is None or track.principal_point is None:
        return None
    rows = np.full(int(track.file_index.max()) + 1, -1) if len(track.t) else np.zeros(0, dtype=int)
    rows[track.file_index] = np.arange(len(track.t))
    return accuracy_check(track.samples, track.t, values, track.points, model, track.principal_point, rows)
