"""The verdict of one analysis: the log's frames and outcome and one estimator's run over them.

rig.core.verdict judges; this module only gathers its inputs from a prepared log and a result,
on profile time as the run did, so a re-analysis with the run's settings repeats the run's verdict.
"""
from __future__ import annotations

from estimator.models import get_model
from rig.core.verdict import FrameData, Verdict, VerdictSettings, judge
from rig.log import outcome as outcomes
from rig.log.outcome import Outcome
from rig.log.reader import LogReader


def read_outcome(reader: LogReader) -> Outcome:
    """How the logged run ended, from its metadata and whether the file was finished."""
    return outcomes.read(reader.metadata(), bool(reader.summary().get("complete", True)))


def analysis_verdict(prepared, params: tuple[str, ...], estimated, flags: list, model: str, settings: dict,
                     verdict_settings: VerdictSettings = VerdictSettings(), accuracy: dict | None = None,
                     lag: tuple[float | None, str] = (None, ""), departed=None, fit_error=None) -> Verdict:
    """The verdict on one estimator's run over a prepared log (rig.offline.analysis.PreparedLog)."""
    c, track = prepared.context, prepared.track
    outcome = prepared.outcome
    tp = track.t - (c.profile_start if c.profile_start is not None else float(track.t[0]))
    data = FrameData(t=tp, seq=track.seq, flags=flags, params=tuple(params), estimated=estimated,
                     expected=prepared.expected, profile_t=tp if c.profile_start is not None else None,
                     duration=c.duration, fps=prepared.fps, size=track.size, model=model, marks=c.n_markers,
                     min_points=get_model(model).min_points, settings=dict(settings), points=track.points,
                     outcome=outcome.verdict_reason() if outcome is not None else None,
                     removed=int(track.file_index.max()) + 1 - len(track.t) if len(track.t) else 0,
                     accuracy=accuracy, lag_s=lag[0], lag_source=lag[1],
                     starved=c.starved, stage_late=c.stage_late, departed=departed, fit_error=fit_error)
    return judge(data, verdict_settings)
