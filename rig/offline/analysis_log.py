"""The re-analysed log (`rig analyze --out`, `--live`): the source's frames and metadata with the
new features, estimates and verdict, written as a new MCAP and optionally streamed live as written."""
from __future__ import annotations

import tempfile
from pathlib import Path

from rig.core.estimator_config import EstimatorConfig
from rig.core.files import replacing
from rig.core.pinhole import logged_view
from rig.log.reader import LogReader
from rig.log.writer import Recorder
from rig.offline.analysis import PreparedLog, Result


def write_analysis_log(source: Path, prepared: PreparedLog, result: Result, *, out: str | Path | None = None,
                       overwrite: bool = False, image_topic: str | None = None, live=None) -> None:
    """Write the re-analysis of `source` to `out`, streaming it to `live` (a LivePublisher, which
    the caller closes) as it is written, at the log's own rate; with `live` and no `out` it goes
    to a scratch file that is removed afterwards."""
    if live is not None:
        context = prepared.context
        if context.calibration is not None and context.markers is not None:
            from rig.live.overlay import scene_for

            live.use_scene(scene_for(context.calibration, context.markers, result.model))
    if out:
        with replacing(out, overwrite) as tmp:
            _write(source, tmp, prepared, result, image_topic, live)
        return
    with tempfile.TemporaryDirectory(prefix="rig-live-") as scratch:
        _write(source, Path(scratch) / "analysis.mcap", prepared, result, image_topic, live)


def _copy_metadata(rec: Recorder, meta: dict, source: Path, prepared: PreparedLog, result: Result) -> None:
    """The source's records, but the new analysis's own estimator and verdict."""
    track, context = prepared.track, prepared.context
    for name, values in meta.items():
        if name not in ("estimator", "verdict"):
            rec.metadata(name, values)
    if result.verdict is not None:
        rec.metadata("verdict", {**result.verdict.as_dict(), "source_log": str(source)})
    rec.metadata("estimator", {**EstimatorConfig(result.estimator, result.model, result.settings,
                                                 context.config.features).as_dict(),
                               "effective": result.settings, "source_log": str(source),
                               **({"features_chosen": {"tracker": track.chosen[0], "why": track.chosen[1]}}
                                  if track.chosen else {})})


def _write(source: Path, out: Path, prepared: PreparedLog, result: Result, image_topic: str | None, live) -> None:
    """A new MCAP with the frames, the new features and estimates, and the old metadata + new
    settings; `live` sees every message as it is written."""
    track, context = prepared.track, prepared.context
    row_of = {int(f): k for k, f in enumerate(track.file_index)}
    with LogReader(source) as reader:
        meta = reader.metadata()
        with Recorder(out, time_offset=float(meta.get("clock", {}).get("time_offset", 0.0)),
                      tap=live.offer if live is not None else None) as rec:
            _copy_metadata(rec, meta, source, prepared, result)
            if live is not None:
                from rig.live.pacing import Pace

                pace = Pace()  # a live viewer watches it at the log's own rate
            view = logged_view(meta)  # the source's calibration as a pinhole camera, before the first frame
            for i, frame in enumerate(reader.frames(image_topic)):
                k = row_of.get(i)
                if k is None:  # a frame dropped for a repeated stamp
                    continue
                if live is not None:
                    pace(frame.t)
                if view is not None:
                    rec.camera(frame.t, view, frame.image.shape[1], frame.image.shape[0])
                    view = None
                rec.image(frame)
                pts = track.points[k]
                pixels = context.calibration.to_pixels(pts) if context.calibration is not None else None
                expected = (None if prepared.expected is None
                            else dict(zip(result.params, map(float, prepared.expected[k]))))
                rec.frame_results(frame.t, frame.seq, pixels, pts, result.model, result.estimator,
                                  dict(zip(result.params, map(float, result.estimated[k]))), result.flags[k],
                                  expected, track.states[k].as_dict() if track.states else None)
