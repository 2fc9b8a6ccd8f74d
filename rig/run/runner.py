"""The RunEngine: executes a protocol on a Stage and a Camera, safely, and records everything.

Order of work: check the whole trajectory against the stage limits and look at the camera with
the run's tracker (nothing moves before that), log metadata, move to the start, settle, look at
the camera again, start the trajectory, then per frame: drain actual positions, log the commanded
samples, extract features, estimate, log expected vs estimated. A tracker whose choice cannot
support the model, or that finds nothing to track at the start pose, stops the run before the
trajectory starts (a ValueError: bad input).
Whatever happens (Ctrl-C, a driver fault, an exception), the stage is stopped first and the
caller's recorder is closed, so every captured frame stays readable.
"""
from __future__ import annotations

import math
import platform
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np

from ground.errors import BadInput, RigError
from drivers.interfaces import Camera, CameraError, Clock, Stage
from drivers.trigger import TriggerSchedule
from rig.core.calibration import Calibration
from rig.core.version import VERSION
from rig.core.pinhole import pinhole_view
from rig.core.estimator_config import EstimatorConfig, build_estimator, build_extractor
from rig.core.expected import expected_params
from rig.core.tracking import chosen, merged_flags
from estimator.flags import TRACKING_LOST
from estimator.trackers.state import LOCKED, REACQUIRED, TrackState
from rig.core.accuracy import FrameSampler
from rig.core.verdict import flag_bits, flags_of_bits
from rig.log import outcome as outcomes
from rig.log.outcome import Outcome
from rig.run.capture import CapturePath, capture_path
from rig.run.protocol import LoadedProtocol, as_start_pose, marker_offsets
from rig.run.stage_limits import check_profile

COMMAND_RATE = 100.0  # Hz, /stage/command samples (the profile is exact; this is for plotting)
LEAD = 0.2  # s of frames before the profile starts, so the estimator starts at rest (stage-triggered too)
TAIL = 0.2  # s of frames after the profile ends
FRAME_TIMEOUT = 2.0  # s without a frame before the camera (and so the run) gives up
STAMP_LAG = 10.0  # s the frames' stamps may lag the clock past the profile's end before the run gives up
LOOK_FRAMES = 10  # frames a look at the camera gives its tracker to lock (auto: its own `frames` and one more)
AT_START_PX = 0.5  # the stage stands at the start pose when it would move the view by less than this


class NothingToTrack(BadInput):
    """At the start pose the run's tracker finds nothing to track: the view, the scene or the
    features are wrong, found before the trajectory starts."""


def frames_before_motion(camera: Camera) -> bool:
    """Whether the camera gives frames while the stage stands still: not one fired by the stage's
    trigger output or by a hardware line (its frames come with the trajectory, so it cannot be
    looked at before)."""
    if getattr(camera, "trigger", None) is not None:  # the simulated camera, trigger=stage
        return False
    return not str(getattr(getattr(camera, "settings", None), "trigger", "off")).startswith("line")


class Interrupted(RigError):
    """Ctrl-C or SIGTERM during a run; args[0] names the signal."""

    @property
    def signal(self) -> str:
        return str(self.args[0]) if self.args else "SIGINT"


class Columns:
    """A growable float table: a few numbers per frame in one array, so memory stays small and a
    long run does not pile up Python objects (8 bytes per value, capacity doubling)."""

    def __init__(self, width: int):
        self._data = np.empty((1024, width))
        self._n = 0

    def append(self, row) -> None:
        if self._n == len(self._data):
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
        self._data[self._n] = row
        self._n += 1

    def array(self) -> np.ndarray:
        return self._data[: self._n]

    def __len__(self) -> int:
        return self._n


class RunRecord:
    """What the report and the plot need, per frame; the log holds everything else."""

    def __init__(self, params: tuple[str, ...], n_markers: int):
        self.params = params
        self.n_markers = n_markers
        k = len(params)
        self._rows = Columns(3 + 2 * k + 2 * n_markers)  # t, seq, flag bits, estimated, expected, points
        self.flagged = 0  # frames with any estimator flag
        self.lost = 0  # frames whose tracker lost its target or found too few points
        self.dropped = 0
        self.samples = FrameSampler()  # reduced frame pairs for the verdict's photometric check

    @property
    def frames(self) -> int:
        return len(self._rows)

    def add(self, t: float, estimated, expected, points: np.ndarray, flags, seq: int = 0) -> None:
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(points) > self.n_markers:  # auto chose a tracker with more points: earlier rows were NaN
            self._widen(len(points))
        elif len(points) < self.n_markers:
            points = np.vstack([points, np.full((self.n_markers - len(points), 2), np.nan)])
        self._rows.append(np.concatenate([[t, seq, flag_bits(flags)], estimated, expected, np.ravel(points)]))
        self.flagged += bool(flags)
        self.lost += TRACKING_LOST in flags

    def _widen(self, n: int) -> None:
        old, k = self._rows.array(), len(self.params)
        self._rows = Columns(3 + 2 * k + 2 * n)
        for row in old:
            self._rows.append(np.concatenate([row, np.full(2 * (n - self.n_markers), np.nan)]))
        self.n_markers = n

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, expected (N, k), estimated (N, k))."""
        a, k = self._rows.array(), len(self.params)
        return a[:, 0], a[:, 3 + k:3 + 2 * k], a[:, 3:3 + k]

    @property
    def points(self) -> np.ndarray:
        """Tracked image-plane points (N, M, 2)."""
        k = len(self.params)
        return self._rows.array()[:, 3 + 2 * k:].reshape(-1, self.n_markers, 2)

    @property
    def seqs(self) -> np.ndarray:
        return self._rows.array()[:, 1].astype(np.int64)

    @property
    def flags(self) -> list[tuple[str, ...]]:
        """Each frame's estimator flags among those the verdict counts (rig.core.verdict.FLAGS)."""
        return [flags_of_bits(int(b)) for b in self._rows.array()[:, 2]]


def software_metadata() -> dict:
    try:
        revision = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=2,
                                  cwd=Path(__file__).resolve().parent).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        revision = ""
    return {"version": VERSION, "git_revision": revision or "unknown",
            "python": sys.version.split()[0], "platform": platform.platform()}


class Runner:
    def __init__(self, loaded: LoadedProtocol, stage: Stage, camera: Camera, clock: Clock,
                 config: EstimatorConfig, calibration: Calibration,
                 progress: Callable[[float, float, str], None] | None = None):
        self.loaded = loaded
        self.protocol = loaded.protocol
        self.stage, self.camera, self.clock = stage, camera, clock
        self.recorder = None
        self.config = config
        self.calibration = calibration
        self.progress = progress
        self.trajectory = self.protocol.trajectory()
        self.markers = marker_offsets(self.protocol.capture)
        self.estimator = build_estimator(config)
        self.extractor = build_extractor(config, len(self.markers), calibration.principal_point)
        self.origin = clock.now()
        self.t0 = math.nan  # profile start, run time
        self.tp = math.nan  # profile time of the latest frame
        self.stream_ended = False  # the camera ran out of frames before the profile did
        self.outcome: Outcome | None = None
        self.stage_timing: dict | None = None  # the stage driver's loop as it ran, once the run ended
        self.capture = None  # rig.run.capture.CaptureCounters once the frame loop has run
        self.seen_start = False  # the camera was looked at with the stage at the start pose (check)
        self.trigger = getattr(camera, "trigger", None)  # frames exposed at the stage's trigger edges
        if isinstance(self.trigger, TriggerSchedule):  # its lead-in: edges from LEAD before the motion
            self.trigger.lead_frames = math.ceil(LEAD * self.trigger.requested_fps - 1e-9)
        else:
            self.trigger = None

    def run_time(self, clock_t: float) -> float:
        """Clock time -> run time (s since the run began), quantised to the log's nanoseconds so a
        re-analysis from the log sees bit-identical timestamps."""
        return round((clock_t - self.origin) * 1e9) / 1e9

    # -- phases ----------------------------------------------------------------------------
    def check(self) -> None:
        """Connect (queries only) and reject the profile if it breaks any limit; nothing has moved.

        The caller closes the stage if this raises."""
        self.stage.connect()
        start = as_start_pose(self.protocol.start)
        check_profile(self.protocol.profile, start, self.stage.limits(), where=str(self.loaded.path))
        self.stage.check(self.trajectory)
        self.camera.open()  # a camera that cannot open fails here, before anything moves
        self.seen_start = False
        try:
            if frames_before_motion(self.camera):
                state = self._look()  # where the stage stands: a choice the model cannot use is refused now
                if self._at_start():  # and what the run starts from: nothing to track is refused too
                    self.seen_start = True
                    self._judge_start(state)
        finally:
            self.camera.close()
        self._warm_up()

    def _at_start(self) -> bool:
        """Whether the stage already stands at the start pose (the view within AT_START_PX of it)."""
        pose = np.zeros(4)
        actual = np.asarray(self.stage.actual().pose, dtype=float)[:4]
        pose[:len(actual)] = actual
        start = as_start_pose(self.protocol.start)
        shift = np.abs(self.calibration.linear @ (pose[:2] - start[:2])).max()
        turn = abs(pose[3] - start[3]) * 0.5 * math.hypot(self.protocol.capture.width, self.protocol.capture.height)
        return bool(shift + turn < AT_START_PX)

    def _look(self) -> TrackState | None:
        """A fresh tracker over the camera's next frames until it locks: a choice of `auto` that
        cannot support the model raises UnsupportedModel. The last frame's state (None: no frame)."""
        tracker = build_extractor(self.config, len(self.markers), self.calibration.principal_point)
        state = None
        for _ in range(max(LOOK_FRAMES, int(tracker.settings.get("frames", 0)) + 1)):
            frame = self.camera.grab()
            if frame is None:
                break
            tracker.extract(frame.image)
            state = tracker.state
            if state.status in (LOCKED, REACQUIRED):
                break
        return state

    def _look_at_start(self) -> None:
        """At the start pose, before the trajectory: what the run's tracker will see first, whatever
        the stage's pose showed before the move (the target may have been out of view there)."""
        self.camera.open()
        try:
            self._judge_start(self._look())
        finally:
            self.camera.close()  # the run's frames start afresh

    def _judge_start(self, state: TrackState | None) -> None:
        """NothingToTrack unless the tracker locked on the view of the start pose (no frame: no judgement)."""
        if state is not None and state.status not in (LOCKED, REACQUIRED):
            raise NothingToTrack(f"{self.loaded.path}: at the start pose the {state.tracker} tracker finds nothing "
                                 f"to track ({state.reason or state.status}): check the view (capture.look_at), "
                                 f"the scene and the features")

    def _warm_up(self) -> None:
        """A throwaway extractor and estimator over a few synthetic frames: loading and compiling
        their kernels on the first real frame would hold the frame loop up (in real time, a stall
        in the data that the verdict rightly counts)."""
        capture = self.protocol.capture
        extractor = build_extractor(self.config, len(self.markers), self.calibration.principal_point)
        estimator = build_estimator(self.config)
        image = np.full((capture.height, capture.width), 200, np.uint8)
        ring = np.stack([np.cos(np.arange(len(self.markers))), np.sin(np.arange(len(self.markers)))], axis=1)
        for k in range(4):
            try:
                extractor.extract(image)  # a blank frame: `auto` may find nothing it supports, that is fine
            except ValueError:
                pass
            estimator.update(k / capture.fps, 20.0 * ring + 0.1 * k, k)

    def write_metadata(self) -> None:
        rec, p = self.recorder, self.protocol
        # one clock-to-wall mapping per run: wall (s) = clock reading - origin_s + time_offset
        rec.record_clock(self.clock, origin_s=self.origin, wall_at_origin=rec.time_offset,
                         mapping="wall = clock - origin_s + time_offset; run time = clock - origin_s",
                         epoch="the wall clock when the run started" if self.clock.is_virtual
                         else "the wall clock read against the monotonic clock at the start")
        rec.metadata("rig", software_metadata())
        rec.metadata("protocol", {"name": p.name, "file": str(self.loaded.path), "sha256": self.loaded.sha256,
                                  "description": p.description, "duration_s": p.profile.duration,
                                  "start_m": list(as_start_pose(p.start)), "transient_s": p.transient,
                                  "segments": p.profile.segment_bounds()})
        rec.metadata("calibration", self.calibration.as_dict())
        rec.metadata("capture", {"width": p.capture.width, "height": p.capture.height, "fps": p.capture.fps,
                                 "markers_m": self.markers.tolist(), "working_distance_m": p.capture.working_distance})
        rec.metadata("estimator", {**self.config.as_dict(), "effective": self.estimator.settings})
        rec.metadata("hardware", {"stage": self.stage.describe(), "camera": self.camera.describe(),
                                  "clock": "virtual" if self.clock.is_virtual else "monotonic"})
        rec.attach(self.loaded.path.name, self.loaded.source.encode(), "text/x-python", 0.0)
        # the calibration as viewers' pinhole camera, before the first frame (a run keeps one calibration);
        # the size is the camera's own, known once check() opened it. After the records, which each
        # close the open chunk: these two messages share the first chunk with the first events
        rec.camera(self.run_time(self.clock.now()), pinhole_view(self.calibration, p.capture.working_distance),
                   int(self.camera.width or p.capture.width), int(self.camera.height or p.capture.height))

    def run(self, recorder) -> RunRecord:
        """Run the checked protocol, logging to `recorder` (which the caller closes)."""
        self.recorder = recorder
        record = RunRecord(tuple(self.estimator.model.params), len(self.markers))
        try:
            self.write_metadata()
            self._event("info", f"protocol {self.protocol.name}: moving to start")
            self.stage.move_to(as_start_pose(self.protocol.start))
            self.clock.sleep_until(self.clock.now() + self.protocol.settle)
            if frames_before_motion(self.camera) and not self.seen_start:
                self._look_at_start()
            self.camera.open()
            setup, lead = 0.0, LEAD  # untriggered: frames from now on, the motion LEAD later
            if self.trigger is not None:  # the stage's edges from LEAD on (its time to set up), motion lead_frames later
                setup, lead = LEAD, self.trigger.lead_frames / self.trigger.requested_fps
            planned = self.clock.now() + setup + lead
            t0_clock = self.stage.start(self.trajectory, planned)  # later when the stage's upload outlasted the lead
            self.t0 = self.run_time(t0_clock)
            recorder.metadata("run", {"profile_start_s": self.t0, "lead_s": lead, "tail_s": TAIL})
            if t0_clock > planned:
                self._event("warning", f"the stage's set-up outlasted the {setup + lead:.3f} s lead: the profile "
                                       f"starts {t0_clock - planned:.3f} s later than planned")
            self._event("info", "profile started")
            # real time: grab and log off the frame loop (rig.run.capture)
            with capture_path(self.camera, recorder, self.clock, self.stage, self.run_time) as path:
                self.capture = path.counters
                self._loop(record, path)
            self._event("info", f"profile finished: {record.frames} frames, {record.dropped} dropped")
            self._end(record, Outcome(outcomes.ABORTED, "the camera stream ended before the profile did")
                      if self.stream_ended else Outcome(outcomes.COMPLETE))
        except KeyboardInterrupt as exc:
            self._safe_stop()
            name = str(exc.args[0]) if exc.args else "SIGINT"
            self._event("error", f"interrupted by {name}: stage stopped")
            self._end(record, Outcome(outcomes.INTERRUPTED, "stage stopped", name))
            raise Interrupted(name) from None
        except BaseException as exc:
            self._safe_stop()
            self._event("error", f"run aborted: {type(exc).__name__}: {exc}")
            self._end(record, Outcome(outcomes.ABORTED, f"{type(exc).__name__}: {exc}"))
            raise
        finally:
            self._safe_stop()
            self._safe_close()
        return record

    def _loop(self, record: RunRecord, path: CapturePath) -> None:
        camera, rec, traj, model = path.camera, path.recorder, self.trajectory, self.estimator.model
        duration = traj.duration
        next_command = self.t0
        last_seq: int | None = None
        segment = None
        give_up = self.t0 + duration + TAIL + STAMP_LAG  # by then a frame must have ended the loop
        choice: tuple[str, str] | None = None
        while True:
            frame = camera.grab(FRAME_TIMEOUT)
            if self.run_time(self.clock.now()) > give_up:
                raise CameraError(f"{camera.name}: frames stopped arriving in time (the stamps stand still "
                                  f"or lag by more than {STAMP_LAG:g} s)")
            if frame is None:
                self._event("warning", "camera stream ended before the profile did")
                self.stream_ended = True
                break
            frame = replace(frame, t=self.run_time(frame.t))  # the camera's rig-clock stamp, as run time
            t = frame.t
            tp = t - self.t0
            self.tp = tp
            if tp > duration + TAIL:
                rec.image(frame)  # the frame that ends the run was captured: logged, not estimated
                path.counters.after_end += 1
                break
            for sample in self.stage.poll():
                rec.actual(type(sample)(self.run_time(sample.t), sample.pose, sample.device_t))
            if next_command <= t:
                next_command = self._record_commands(rec, next_command, t)
            if last_seq is not None and frame.seq > last_seq + 1:
                lost = frame.seq - last_seq - 1
                record.dropped += lost
                rec.event(t, "warning", f"{lost} frame(s) dropped before seq {frame.seq}")
            last_seq = frame.seq
            name = traj.segment_name(tp) if 0 <= tp <= duration else ("hold" if tp < 0 else "end")
            if name != segment:
                rec.event(t, "info", f"segment {name} at profile t={tp:.3f} s")
                segment = name

            rec.image(frame)  # first: a frame once captured is in the log, whatever fails next
            points = self.extractor.extract(frame.image)
            state = self.extractor.state
            if choice is None and (choice := chosen(self.extractor)) is not None:
                self._record_choice(rec, t, *choice)
            estimate = self.estimator.update(t, points, frame.seq)
            flags = merged_flags(estimate.flags, state)
            expected = expected_params(model, traj, np.array([tp]), self.markers, self.calibration)[0]
            params = model.params
            expected_d = dict(zip(params, map(float, expected)))
            rec.frame_results(t, frame.seq, self.calibration.to_pixels(points), points, model.name,
                              self.estimator.name, estimate.params, flags, expected_d, state.as_dict(),
                              frame.device_t)

            record.samples.add(record.frames, frame.image)
            record.add(tp, [estimate.params[p] for p in params], expected, points, flags, frame.seq)
            if self.progress is not None:  # live comparison on the progress line
                moving_first = sorted(params, key=lambda p: -abs(expected_d[p]))  # what matters fits the width
                live = "  ".join(f"{p} {estimate.params[p]:+.4g} (exp {expected_d[p]:+.4g})" for p in moving_first)
                self.progress(min(max(tp / duration, 0.0), 1.0), tp, live)

    def _record_choice(self, rec, t: float, name: str, why: str) -> None:
        """The tracker `auto` chose, and why: an event, and `features_chosen` in the estimator record."""
        rec.event(t, "info", f"tracker auto chose {name}: {why}")
        rec.metadata("estimator", {"features_chosen": {"tracker": name, "why": why}})

    def _record_commands(self, rec, first: float, until: float) -> float:
        """Log the commanded samples due from run time `first` up to `until`; returns the next due time."""
        traj, duration = self.trajectory, self.trajectory.duration
        n = int(math.floor((until - first) * COMMAND_RATE + 1e-9)) + 1
        times = np.round(first + np.arange(n) / COMMAND_RATE, 9)
        tc = times - self.t0
        positions, velocities = traj.position(tc), traj.velocity(tc)
        for t, tci, p, v in zip(times, tc, positions, velocities):
            rec.command(float(t), p, v, traj.segment_name(tci) if 0 <= tci <= duration else "hold")
        return float(np.round(first + n / COMMAND_RATE, 9))

    # -- cleanup ---------------------------------------------------------------------------
    def _end(self, record: RunRecord, outcome: Outcome) -> None:
        """Write how the run ended (an `outcome` record and an event), last thing before the close."""
        t = self.run_time(self.clock.now())
        tp = self.tp if math.isfinite(self.tp) else None
        self.outcome = Outcome(outcome.status, outcome.reason, outcome.signal, t, tp)
        if self.recorder is None:
            return
        try:
            values = outcomes.record(self.outcome, record.frames, record.dropped)
            timing = self.stage_timing = self._stage_timing()
            if timing is not None:
                values["stage_timing"] = timing
            self.recorder.metadata("outcome", values)
        except Exception:  # a recorder that failed cannot take it; the log then reads as cut short
            return
        level = "info" if outcome.status == outcomes.COMPLETE else "error"
        self._event(level, f"outcome: {self.outcome.line()}")

    def _stage_timing(self) -> dict | None:
        """The stage driver's real-time loop as it ran (cycles it missed, the priority it got), where
        the driver counts them; None when it does not or cannot say any more (its process died)."""
        try:
            described = self.stage.describe()
        except Exception:  # noqa: BLE001 - a dead driver has no more to say; the outcome still gets written
            return None
        keys = ("mode", "overruns", "priority", "process_priority")
        timing = {k: described[k] for k in keys if isinstance(described, dict) and k in described}
        return timing or None

    def _event(self, level: str, message: str) -> None:
        if self.recorder is None:
            return
        try:
            self.recorder.event(self.run_time(self.clock.now()), level, message)
        except Exception:  # the log may already be closed after a fault; the stop matters more
            pass

    def _safe_stop(self) -> None:
        try:
            self.stage.stop()
        except Exception as exc:
            self._event("error", f"stop failed: {exc}")

    def _safe_close(self) -> None:
        for close in (self.camera.close, self.stage.close):
            try:
                close()
            except Exception as exc:
                self._event("warning", f"close failed: {exc}")
