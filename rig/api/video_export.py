"""A run as a video for talks and papers (MP4 or GIF through PyAV): each frame with the overlay the
live view draws (tracked marks green, expected marks orange, velocity arrows: rig.live.overlay.marks)
and the estimated vs expected curves growing at its right, at the log's pace or `speed` x it.

The frame sits at the top left at an integer zoom (1 unless it has fewer than MIN_HEIGHT rows;
nearest neighbour, so a logged pixel stays a block of pixels): pixel (col, row) of the log, centres
at integers (image plane y up turned rows down by the calibration, as the live view does), is at
zoom * (col, row) + (zoom - 1) / 2 in the video. Each frame's presentation time is
(t - t_first) / speed on the log's clock, not a nominal rate, so stalls and drops in the run stay
visible; a frame closer to the last one shown than a player can show (MP4: 1/120 s; GIF: 2
centiseconds, browsers slow shorter delays down) is left out.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rig.api.export import ExportError
from rig.core.files import replacing
from rig.log import topics
from rig.log.recordings import open_log
from rig.report.scales import limits, unit_peaks
from rig.report.tables import unit_of

SUFFIXES = {"mp4": ".mp4", "gif": ".gif"}
FORMATS = tuple(SUFFIXES)
MIN_HEIGHT = 240  # frames smaller than this are zoomed to at least it; larger zooms cost encoding time
PANEL_WIDTH = 1.3  # the curves' width, x the frame's shown height
TIME_BASE = {"mp4": Fraction(1, 90000), "gif": Fraction(1, 100)}  # GIF delays are centiseconds
PRESET = "superfast"  # x264: a few hundred frames in seconds on a small machine
MIN_GAP = {"mp4": 750, "gif": 2}  # ticks between shown frames at the least: MP4 120 frames/s, GIF 2 cs
# RGB, the live view's colours (rig.live.overlay)
TRACKED, EXPECTED, ESTIMATED = (26, 230, 51), (255, 140, 0), (51, 204, 255)
EST_CURVE, EXP_CURVE = (230, 60, 50), (20, 20, 20)
_WHITE, _GRID, _AXIS, _TEXT = (255, 255, 255), (225, 225, 225), (150, 150, 150), (40, 40, 40)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_SHIFT = 4  # cv2 sub-pixel drawing: coordinates in 1/16 px


def _av() -> Any:
    try:
        import av
    except ImportError:
        raise ExportError("MP4 and GIF export need PyAV: pip install 'rig[formats]'") from None
    return av


@dataclass(frozen=True)
class VideoInfo:
    """What was written: the file, frames shown (of the log's), the video's duration, its size."""

    path: Path
    frames: int
    logged_frames: int
    duration_s: float
    width: int
    height: int
    zoom: int


@dataclass(frozen=True)
class _Side:
    """The per-frame messages beside the images, by frame seq, and the commands in time order."""

    features: dict[int, dict]
    estimates: dict[int, dict]
    expected: dict[int, dict]
    command_t: list[float]
    commands: list[dict]

    def command_at(self, t: float) -> dict | None:
        i = bisect_right(self.command_t, t)
        return self.commands[i - 1] if i else None


def _side(reader: Any) -> _Side:
    listed = {t["topic"] for t in reader.summary()["topics"]}

    def by_seq(topic: topics.Topic) -> dict[int, dict]:
        if topic.name not in listed:
            return {}
        return {int(p["seq"]): p for _, p in reader.messages(topic.name) if isinstance(p.get("seq"), int)}

    commands = list(reader.messages(topics.STAGE_COMMAND.name)) if topics.STAGE_COMMAND.name in listed else []
    commands.sort(key=lambda item: item[0])
    return _Side(by_seq(topics.FEATURES), by_seq(topics.ESTIMATE), by_seq(topics.EXPECTED),
                 [t for t, _ in commands], [p for _, p in commands])


def _values(payload: dict | None, params: list[str]) -> list[float]:
    got = (payload or {}).get("params") or {}
    return [float(got[p]) if isinstance(got.get(p), (int, float)) else math.nan for p in params]


class _Panel:
    """The curves beside the frame: one box per parameter, expected (black) and estimated (red)
    drawn up to the frame shown, on the time axis of the whole run."""

    def __init__(self, width: int, height: int, t: np.ndarray, shown: np.ndarray, params: list[str],
                 estimated: np.ndarray, expected: np.ndarray) -> None:
        """t: the samples' rig times (what a frame's time is compared with); shown: the same on
        the run's time base (s from the profile start), the axis drawn."""
        self.image = np.full((height, width, 3), 255, np.uint8)
        self.t, self.shown, self.estimated, self.expected = t, shown, estimated, expected
        self.drawn = 0
        if not len(t):
            params = []  # no estimates: an empty panel
        k = max(len(params), 1)
        left, right, top, bottom = 58, 10, 22, 26
        box_h = (height - top - bottom) // k
        self.t0 = float(shown[0]) if len(shown) else 0.0
        self.t1 = max(float(shown[-1]), self.t0 + 1e-3) if len(shown) else 1.0
        self.x0, self.x1 = left, width - right
        self.boxes: list[tuple[int, int, float, float]] = []
        cv2.putText(self.image, "black: expected   red: estimated", (left, 15), _FONT, 0.45, _TEXT, 1, cv2.LINE_AA)
        peak = unit_peaks(params, expected)
        for j, p in enumerate(params):
            y0, y1 = top + j * box_h + 4, top + (j + 1) * box_h - 14
            lo, hi = self._range(expected[:, j], estimated[:, j], peak.get(unit_of(p), 0.0))
            self.boxes.append((y0, y1, lo, hi))
            cv2.rectangle(self.image, (self.x0, y0), (self.x1, y1), _AXIS, 1)
            if lo < 0 < hi:
                cv2.line(self.image, (self.x0, self._y(j, 0.0)), (self.x1, self._y(j, 0.0)), _GRID, 1)
            for value in (lo, hi):
                cv2.putText(self.image, f"{value:.3g}", (2, self._y(j, value) + 4), _FONT, 0.35, _TEXT, 1, cv2.LINE_AA)
            unit = unit_of(p)
            cv2.putText(self.image, f"{p} [{unit}]" if unit else p, (self.x0 + 4, y0 + 14), _FONT, 0.45, _TEXT, 1,
                        cv2.LINE_AA)
        cv2.putText(self.image, f"{self.t0:.3g}", (self.x0, height - 8), _FONT, 0.4, _TEXT, 1, cv2.LINE_AA)
        end = f"{self.t1:.3g} s"
        (w, _), _ = cv2.getTextSize(end, _FONT, 0.4, 1)
        cv2.putText(self.image, end, (self.x1 - w, height - 8), _FONT, 0.4, _TEXT, 1, cv2.LINE_AA)

    @staticmethod
    def _range(expected: np.ndarray, estimated: np.ndarray, peak: float) -> tuple[float, float]:
        """rig's plot limits (rig.report.scales) of the expected values; without them the
        estimate's own."""
        for values in (expected, estimated):
            if np.isfinite(values).any():
                return limits(values, peak)
        return -1.0, 1.0

    def _x(self, t: float) -> int:
        return int(round(self.x0 + (t - self.t0) / (self.t1 - self.t0) * (self.x1 - self.x0)))

    def _y(self, j: int, value: float) -> int:
        y0, y1, lo, hi = self.boxes[j]
        value = min(max(value, lo), hi)  # a value off the scale sits on the box's edge
        return int(round(y1 - (value - lo) / (hi - lo) * (y1 - y0)))

    def upto(self, t: float) -> np.ndarray:
        """The panel with the curves drawn through the samples at or before rig time t (each
        segment drawn once)."""
        i = int(np.searchsorted(self.t, t + 1e-9, side="right")) - 1
        for n in range(max(self.drawn, 1), i + 1):
            for j in range(len(self.boxes)):
                for series, color in ((self.expected, EXP_CURVE), (self.estimated, EST_CURVE)):
                    a, b = series[n - 1, j], series[n, j]
                    if math.isfinite(a) and math.isfinite(b):
                        cv2.line(self.image, (self._x(self.shown[n - 1]), self._y(j, a)),
                                 (self._x(self.shown[n]), self._y(j, b)), color, 1, cv2.LINE_AA)
        self.drawn = max(self.drawn, i + 1)
        return self.image


def _fixed(xy: np.ndarray) -> list[tuple[int, int]]:
    return [(int(round(x * (1 << _SHIFT))), int(round(y * (1 << _SHIFT)))) for x, y in xy.tolist()]


def _draw_marks(image: np.ndarray, drawn: Any, zoom: int) -> None:
    """The overlay's marks on the zoomed frame, as the live view draws them."""
    offset = (zoom - 1) / 2.0

    def at(points: np.ndarray) -> np.ndarray:
        return points * zoom + offset

    tracked, expected = at(drawn.tracked), at(drawn.expected)
    for centre in _fixed(expected):
        cv2.circle(image, centre, int(10 * zoom * (1 << _SHIFT)), EXPECTED, 2, cv2.LINE_AA, _SHIFT)
    for centre in _fixed(tracked):
        cv2.circle(image, centre, int(6 * zoom * (1 << _SHIFT)), TRACKED, 2, cv2.LINE_AA, _SHIFT)
    for starts, deltas, color in ((expected, drawn.expected_arrows, EXPECTED), (tracked, drawn.estimated_arrows,
                                                                             ESTIMATED)):
        if len(deltas) != len(starts):
            continue
        for start, tip in zip(_fixed(starts), _fixed(starts + deltas * zoom)):
            if start != tip and all(map(math.isfinite, (*start, *tip))):
                cv2.arrowedLine(image, start, tip, color, 2, cv2.LINE_AA, _SHIFT, 0.25)


class _Palette:
    """A fixed GIF palette: the overlay's and the curves' colours, the rest a grey ramp, so a grey
    camera frame keeps its grey levels (within 4 of 255); a pixel maps to the nearest entry
    (Pillow's quantize, which matplotlib brings)."""

    def __init__(self) -> None:
        try:
            from PIL import Image
        except ImportError:
            raise ExportError("GIF export needs Pillow: pip install pillow") from None
        colours = [TRACKED, EXPECTED, ESTIMATED, EST_CURVE, EXP_CURVE, _GRID, _AXIS, _TEXT]
        greys = np.linspace(0, 255, 256 - len(colours)).round()
        rgb = np.array([*colours, *[(g, g, g) for g in greys]], dtype=np.uint8)
        self.argb = np.concatenate([np.full((256, 1), 255, np.uint8), rgb], axis=1)
        self._image = Image
        self._palette = Image.new("P", (1, 1))
        self._palette.putpalette(rgb.tobytes())

    def indices(self, image: np.ndarray) -> np.ndarray:
        return np.asarray(self._image.fromarray(image).quantize(palette=self._palette,
                                                                dither=self._image.Dither.NONE))


def _even(n: int) -> int:
    return n + (n % 2)


def export_video(run: Any, path: str | Path, format: str = "mp4", speed: float = 1.0,
                 overwrite: bool = False) -> VideoInfo:
    """Write run's frames as a video with the overlay and the curves (a temp name renamed on
    success). Returns a VideoInfo.

    Parameters: run (a rig.api.run.Run), path (the .mp4 or .gif to write), format ("mp4" or "gif"),
    speed (x the log's pace), overwrite. Raises ExportError for an unknown format, a speed that is
    not a positive number, a run without frames, or a missing PyAV."""
    if format not in FORMATS:
        raise ExportError(f"--format {format!r}: a video is one of {', '.join(FORMATS)}")
    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
        raise ExportError(f"--speed must be a number > 0, got {speed}")
    av = _av()
    from rig.live.overlay import marks
    from rig.live.play import scene_of

    with open_log(run.spec) as reader:
        scene = scene_of(reader)
        side = _side(reader)
        params = list(scene.model.params) if scene is not None and scene.model is not None else sorted(
            {p for e in side.estimates.values() for p in (e.get("params") or {})})
        samples = sorted((float(e["t"]), seq) for seq, e in side.estimates.items()
                         if isinstance(e.get("t"), (int, float)))
        sample_t = np.array([st for st, _ in samples], dtype=float)
        estimated = np.array([_values(side.estimates[seq], params) for _, seq in samples]).reshape(len(samples), -1)
        expected = np.array([_values(side.expected.get(seq), params) for _, seq in samples]).reshape(len(samples), -1)
        shown = np.asarray(run.time_base.t_s(sample_t), dtype=float) if len(samples) else sample_t
        ticks, gap = TIME_BASE[format], MIN_GAP[format]
        rate = Fraction(1, 1) / ticks / gap  # the stream's nominal rate; each frame has its own pts
        if len(samples) > 1:
            rate = Fraction(round(speed / float(np.median(np.diff(sample_t))) * 1000), 1000)
        kept: list[int] = []
        logged = 0
        state: dict[str, Any] = {}
        with replacing(path, overwrite) as tmp:
            container = av.open(str(tmp), mode="w", format=format)
            try:
                stream = palette = panel = canvas = None
                t_first, zoom, h, w = 0.0, 1, 0, 0
                for frame in reader.frames():
                    logged += 1
                    if stream is None:
                        t_first = frame.t
                    pts = round((frame.t - t_first) / speed / ticks)
                    if kept and pts - kept[-1] < gap:
                        continue  # closer to the last shown frame than a player shows
                    kept.append(pts)
                    image = frame.image if frame.image.ndim == 3 else np.repeat(frame.image[..., None], 3, axis=2)
                    if stream is None:
                        h, w = image.shape[:2]
                        zoom = max(1, math.ceil(MIN_HEIGHT / h))
                        panel = _Panel(int(PANEL_WIDTH * h * zoom), h * zoom, sample_t, shown, params, estimated,
                                       expected)
                        width, height = _even(w * zoom + panel.image.shape[1]), _even(h * zoom)
                        stream = container.add_stream("libx264" if format == "mp4" else "gif", rate=rate)
                        stream.width, stream.height = width, height
                        stream.time_base = ticks
                        if format == "mp4":
                            stream.pix_fmt = "yuv420p"
                            stream.options = {"crf": "20", "preset": PRESET}
                        else:
                            stream.pix_fmt = "pal8"
                            palette = _Palette()
                        canvas = np.full((height, width, 3), 255, np.uint8)
                        state.update(width=width, height=height, zoom=zoom)
                    view = canvas[:h * zoom, :w * zoom]
                    cv2.resize(image, (w * zoom, h * zoom), dst=view, interpolation=cv2.INTER_NEAREST)
                    if scene is not None and frame.seq in side.features:
                        features = side.features[frame.seq]
                        _draw_marks(view, marks(scene, float(features.get("t", frame.t)), features,
                                                side.estimates.get(frame.seq), side.command_at(frame.t)), zoom)
                    label = f"t {float(run.time_base.t_s(frame.t)):.2f} s" + (f"  x{speed:g}" if speed != 1 else "")
                    cv2.putText(view, label, (6, h * zoom - 8), _FONT, 0.5, _WHITE, 1, cv2.LINE_AA)
                    canvas[:h * zoom, w * zoom:w * zoom + panel.image.shape[1]] = panel.upto(frame.t)
                    if palette is not None:
                        out = av.VideoFrame.from_ndarray((palette.indices(canvas), palette.argb), format="pal8")
                    else:
                        out = av.VideoFrame.from_ndarray(canvas, format="rgb24")
                    out.pts, out.time_base = pts, ticks
                    for packet in stream.encode(out):
                        container.mux(packet)
                if stream is None:
                    raise ExportError(f"{run.path}: no frames to export")
                for packet in stream.encode(None):
                    container.mux(packet)
            finally:
                container.close()
    step = int(np.median(np.diff(kept))) if len(kept) > 1 else gap
    return VideoInfo(Path(path), len(kept), logged, float((kept[-1] + step) * ticks),
                     state["width"], state["height"], state["zoom"])
