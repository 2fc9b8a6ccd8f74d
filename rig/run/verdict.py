"""The verdict of a run from what it recorded, written into its log beside the outcome.

The run's own frames (times, frame numbers, flags, estimates, expectations) go through
rig.core.verdict, the same judge rig analyze uses on the log, so a run and its re-analysis with
the run's settings agree.
"""
from __future__ import annotations

from estimator.models import get_model
from rig.core.accuracy import check as accuracy_check
from rig.core.delay import result_lag
from rig.core.verdict import FrameData, Verdict, VerdictSettings, judge, stage_late_line
from rig.log.outcome import Outcome
from rig.run.capture import CaptureCounters
from rig.run.protocol import LoadedProtocol, marker_offsets
from rig.run.runner import RunRecord


def run_verdict(loaded: LoadedProtocol, record: RunRecord, outcome: Outcome | None, estimator: str, model: str,
                settings: dict, principal_point: tuple[float, float], metrics: dict,
                verdict_settings: VerdictSettings = VerdictSettings(),
                capture: CaptureCounters | None = None, stage_timing: dict | None = None) -> Verdict:
    """The verdict on one run's record (profile time as the run's t, so seconds read as in its plot),
    with the photometric check on the frames the record sampled and the run's lag; capture: the
    capture path's counters, whose overruns say when the host starved the run; stage_timing: the
    stage driver's loop as it ran (the outcome record's), whose missed cycles moved the stage unevenly."""
    protocol = loaded.protocol
    view = protocol.capture
    t, expected, estimated = record.arrays()
    accuracy = accuracy_check(record.samples, t, estimated, record.points, model, principal_point)
    lag, source = result_lag(metrics, estimator, model, dict(settings), view.fps)
    data = FrameData(t=t, seq=record.seqs, flags=record.flags, params=record.params, estimated=estimated,
                     expected=expected, profile_t=t, duration=protocol.profile.duration, fps=view.fps,
                     size=(view.width, view.height), model=model, marks=len(marker_offsets(view)),
                     min_points=get_model(model).min_points, settings=dict(settings), points=record.points,
                     outcome=outcome.verdict_reason() if outcome is not None else None,
                     accuracy=accuracy, lag_s=lag, lag_source=source,
                     starved=capture.starved() if capture is not None else (0, 0.0),
                     stage_late=stage_late_line(stage_timing))
    return judge(data, verdict_settings)


def log_verdict(recorder, t: float, verdict: Verdict) -> None:
    """The `verdict` metadata record and an /events line (warning when not trustworthy)."""
    recorder.metadata("verdict", verdict.as_dict())
    recorder.event(t, "info" if verdict.trustworthy else "warning", f"verdict: {verdict.line()}")
