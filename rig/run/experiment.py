"""One experiment end to end: derive the settings, open the rig, check, run, log, score.

`run_protocol()` is what `rig run` does, callable from Python: it returns a RunOutcome with the
log's path and the scores instead of printing them. Nothing moves before the whole profile has
passed the stage's limits, and whatever ends the run, the stage is stopped and the log closed.
"""
from __future__ import annotations

import datetime as dt
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ground.errors import BadInput
from rig.core.calibration import Calibration
from rig.core.estimator_config import EstimatorConfig, derive_settings
from rig.core.expected import marker_states
from rig.core.series import MotionSeries
from rig.core.files import LogFile
from rig.core.settings_check import check_config
from rig.core.verdict import Verdict
from rig.log.outcome import Outcome
from rig.log.writer import Recorder
from rig.run.calibrate import load_calibration
from rig.run.capture import CaptureCounters
from rig.run.field_of_view import check_field_of_view
from rig.core.tracking import build_tracker, chosen, for_new_run, gain_points
from rig.run.protocol import LoadedProtocol, ProtocolError, as_start_pose, load_protocol, marker_offsets
from rig.run.runner import RunRecord, Runner
from rig.run.verdict import log_verdict, run_verdict

LOG_FOLDER = Path("logs")


@dataclass
class RunOutcome:
    """What one run produced: where its log is, and expected against estimated."""

    log: Path
    protocol: str
    estimator: str
    model: str
    frames: int
    dropped: int
    series: MotionSeries
    metrics: dict[str, dict]
    calibration: Calibration
    outcome: Outcome | None = None  # complete, or aborted when the camera stream ended early
    verdict: Verdict | None = None  # the data-quality verdict (rig.core.verdict)
    notes: list[str] = field(default_factory=list)  # what the tracker says (choice, lost frames)
    capture: CaptureCounters | None = None  # what the camera delivered and the capture path lost (rig.run.capture)

    def __repr__(self) -> str:
        """The log, the run's size and its scores on one line (not the series' arrays)."""
        rmse = ", ".join(f"{p}={m['rmse']:.4g}" for p, m in self.metrics.items())
        verdict = None if self.verdict is None else ("trustworthy" if self.verdict.trustworthy else "not trustworthy")
        ended = None if self.outcome is None else self.outcome.status
        return (f"RunOutcome(log={str(self.log)!r}, protocol={self.protocol!r}, estimator={self.estimator!r}, "
                f"model={self.model!r}, frames={self.frames}, dropped={self.dropped}, rmse=({rmse}), "
                f"outcome={ended!r}, verdict={verdict!r})")




def fresh_log(name: str, folder: Path = LOG_FOLDER) -> LogFile:
    """A new log folder/<name>_<time>[-n].mcap, created exclusively (its plot name free as well)."""
    return LogFile.fresh(folder, name, f"{dt.datetime.now():%Y%m%d-%H%M%S}")


def open_rig(stage_spec: str, camera_spec: str, capture, realtime: bool, seed: int):
    """Clock, stage and camera from their specs; a virtual clock only when nothing real is attached
    (real devices keep real time) and real time was not asked for."""
    from drivers.clock import MonotonicClock, VirtualClock
    from drivers.registry import SceneView, is_simulated, open_camera, open_stage
    from rig.run.devices import check_specs

    check_specs(stage_spec, camera_spec)
    simulated = is_simulated(stage_spec) and is_simulated(camera_spec)
    clock = VirtualClock() if simulated and not realtime else MonotonicClock()
    stage = open_stage(stage_spec, clock, seed=seed)
    scene = capture.calibration()
    view = SceneView(scene.matrix, scene.principal_point, marker_offsets(capture), capture.width, capture.height,
                     capture.fps, capture.marker_radius_px, capture.scene)
    return clock, stage, open_camera(camera_spec, clock, stage, view, seed=seed)


def estimator_config(loaded: LoadedProtocol, calibration: Calibration) -> EstimatorConfig:
    """The protocol's estimator with the settings the rig derives from its motion (logged as is)."""
    protocol = loaded.protocol
    capture, spec = protocol.capture, protocol.estimator
    features = for_new_run({**capture.features, **spec.features})
    markers = marker_offsets(capture)
    try:  # the tracker's settings and whether it can support the model, before anything moves
        build_tracker(features, len(markers), calibration.principal_point, spec.model)
    except BadInput as exc:
        raise ProtocolError(f"{loaded.path}: features: {exc}") from exc
    tracked = plate_offsets(gain_points(features, markers, capture.width, capture.height), protocol.start,
                            calibration)
    try:
        settings = derive_settings(spec.name, spec.model, spec.settings, protocol.trajectory(),
                                   markers, calibration, capture.fps, tracked)
    except BadInput as exc:
        raise ProtocolError(f"{loaded.path}: estimator: {exc}") from exc
    config = EstimatorConfig(spec.name, spec.model, settings, features)
    try:
        check_config(config, len(markers))  # the features, by the rules offline uses
    except BadInput as exc:
        raise ProtocolError(f"{loaded.path}: capture: {exc}") from exc
    return config


def plate_offsets(points: np.ndarray, start, calibration: Calibration) -> np.ndarray:
    """Image-plane points (px) at the start pose -> offsets on the plate (m), as Capture.markers."""
    if not len(points):
        return np.zeros((0, 2))
    pose = as_start_pose(start)
    world = (np.asarray(points, dtype=float) - calibration.matrix[:, 2]) @ np.linalg.inv(calibration.linear).T
    c, s = np.cos(pose[3]), np.sin(pose[3])
    return (world - pose[:2]) @ np.array([[c, -s], [s, c]])  # R(yaw)^T (world - p), as rows


def run_protocol(protocol: str | Path | LoadedProtocol, *, stage: str = "sim", camera: str = "sim",
                 out: str | Path | LogFile | None = None, calibration: str | Path | Calibration | None = None,
                 realtime: bool = False, seed: int = 0, overwrite: bool = False,
                 progress: Callable[[float, float, str], None] | None = None, live=None,
                 params: dict | None = None, metadata: dict | None = None,
                 records: dict[str, dict] | None = None) -> RunOutcome:
    """Run a protocol script on the rig the specs name and log it to `out` (default: a fresh name
    under logs/; an existing file only with overwrite). The log is claimed before anything opens
    and written in place (rig.core.files.LogFile), so a crashed run leaves it readable and a second
    run aiming at it is refused. `live` (a rig.live LivePublisher) sees every message as it is logged. `params`
    replace defaults of the script's PARAMS (logged as the `params` record); `metadata` is the
    user's KEY -> value (the `user` record, e.g. sample and operator); `records` are further
    metadata records, name -> values (a campaign's `campaign` record). Raises
    ProtocolError or LimitError (bad input, nothing moved), StageError or CameraError (a fault:
    stage stopped, log closed) and Interrupted (Ctrl-C or a terminating signal)."""
    loaded = protocol if isinstance(protocol, LoadedProtocol) else load_protocol(protocol, params)
    capture = loaded.protocol.capture
    # the protocol's view is what a simulated camera sees; a measured calibration, if given, is
    # what the expected values and the feature coordinates use
    if isinstance(calibration, (str, Path)):
        calibration = load_calibration(calibration)
    calibration = calibration or capture.calibration()
    config = estimator_config(loaded, calibration)
    # every mark in view all the way, through the calibration the run will use: nothing has moved
    check_field_of_view(loaded.protocol.profile, as_start_pose(loaded.protocol.start), marker_offsets(capture),
                        calibration, capture.width, capture.height, capture.marker_radius_px, where=str(loaded.path))

    if out is not None and not isinstance(out, LogFile):
        Path(out).parent.mkdir(parents=True, exist_ok=True)
    log = out if isinstance(out, LogFile) else LogFile(out, overwrite) if out else fresh_log(loaded.protocol.name)
    try:
        return _run_logged(loaded, log, config, calibration, stage, camera, realtime, seed, progress, live,
                           metadata, records)
    finally:
        if log is not out:
            log.abandon()  # released; removed if nothing was recorded


def _run_logged(loaded: LoadedProtocol, log: LogFile, config: EstimatorConfig, calibration: Calibration,
                stage: str, camera: str, realtime: bool, seed: int, progress, live, metadata: dict | None,
                records: dict[str, dict] | None) -> RunOutcome:
    """run_protocol once its log is claimed: a run refused before the start leaves no log."""
    capture = loaded.protocol.capture
    try:
        clock, stage_driver, camera_driver = open_rig(stage, camera, capture, realtime, seed)
    except BaseException:
        log.abandon()
        raise
    try:
        runner = Runner(loaded, stage_driver, camera_driver, clock, config, calibration, progress=progress)
        runner.check()
        path = log.begin()
    except BaseException:
        stage_driver.close()
        log.abandon()
        raise
    # log times are wall-clock: the wall time at which the rig clock read runner.origin
    wall_at_origin = time.time() - (clock.now() - runner.origin)
    previous = signal.getsignal(signal.SIGINT)
    try:
        with Recorder(path, time_offset=wall_at_origin, tap=live.offer if live is not None else None) as recorder:
            if loaded.params:
                recorder.metadata("params", loaded.params)
            if metadata:
                recorder.metadata("user", {str(k): str(v) for k, v in metadata.items()})
            for name, values in (records or {}).items():
                recorder.metadata(name, values)
            if live is not None:
                from rig.live.overlay import scene_for

                live.use_scene(scene_for(calibration, marker_offsets(capture), runner.estimator.model))
            try:
                record = runner.run(recorder)
            finally:
                _ignore_interrupts()  # a second Ctrl-C must not cut the log short while it closes
            series = run_series(loaded, record, calibration)
            verdict = run_verdict(loaded, record, runner.outcome, runner.estimator.name, config.model,
                                  runner.estimator.settings, calibration.principal_point, series.metrics(),
                                  capture=runner.capture, stage_timing=runner.stage_timing)
            log_verdict(recorder, runner.run_time(clock.now()), verdict)
    finally:
        _restore_interrupts(previous)  # also after a fault: an ignored SIGINT would outlive the run
    return RunOutcome(path, loaded.protocol.name, config.name, config.model, record.frames, record.dropped, series,
                      series.metrics(), calibration, runner.outcome, verdict, run_notes(runner, record), runner.capture)


def run_notes(runner: Runner, record: RunRecord) -> list[str]:
    """The tracker auto chose, and frames on which tracking was lost (held values, not estimates)."""
    out = []
    choice = chosen(runner.extractor)
    if choice is not None:
        out.append(f"tracker auto chose {choice[0]}: {choice[1]}")
    if record.lost:
        out.append(f"tracking lost on {record.lost} of {record.frames} frames "
                   f"({100 * record.lost / max(record.frames, 1):.1f} %)")
    return out


def run_series(loaded: LoadedProtocol, record: RunRecord, calibration: Calibration) -> MotionSeries:
    """A run's estimates against expectations, with where the command put the marks, for scoring."""
    protocol = loaded.protocol
    profile, trajectory = protocol.profile, protocol.trajectory()
    t, expected, estimated = record.arrays()
    tp = np.clip(t, 0.0, profile.duration)
    poses, vels = trajectory.position(tp), trajectory.velocity(tp)
    markers = marker_offsets(protocol.capture)
    reference = np.asarray([marker_states(p, v, markers, calibration)[0] for p, v in zip(poses, vels)])
    return MotionSeries(t, record.params, estimated, expected, record.points, profile.segment_bounds(),
                        protocol.transient, profile.duration, reference)


def _ignore_interrupts() -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _restore_interrupts(previous) -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, previous if previous is not None else signal.default_int_handler)
