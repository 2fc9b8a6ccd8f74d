"""A log's topics as flat columns on one time base: what exports, the Python API and the
catalogue read, so each says the same thing about a log.

Time base: `t_s` is seconds from the profile start (the `run` record's profile_start_s), the
time the plots and metrics use; a log without one (foreign, or cut before the profile began)
counts from its first frame (or first message). `wall_time_ns` is each message's log time, Unix
nanoseconds: exact for rig logs, whose run times are whole nanoseconds. Units are in the column
names (`b1_px_s`, `x_m`, `yaw_rad`), SI except image-plane pixels. Missing numbers (null in the
log) are NaN.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

from ground.errors import BadInput
from rig.log.reader import LogReader

FAMILIES = ("estimates", "expected", "features", "commands", "actual", "events")
"""The tables of a log, one per topic family (estimates carries expected, error and flags beside)."""

UNIT_SUFFIX = {"omega": "rad_s", "b": "px_s", "a": "per_s"}  # parameter group -> unit in a name
POSE = ("x_m", "y_m", "z_m", "yaw_rad")
VELOCITY = ("vx_m_s", "vy_m_s", "vz_m_s", "yaw_rate_rad_s")
_LEVELS = {"DEBUG": "debug", "INFO": "info", "WARNING": "warning", "ERROR": "error", "FATAL": "fatal"}

Columns = dict[str, np.ndarray]


def param_column(param: str, role: str = "") -> str:
    """`b1` -> `b1_px_s`; with role "expected" -> `b1_expected_px_s` (unknown groups: no unit)."""
    unit = UNIT_SUFFIX.get(param.rstrip("0123456789"))
    return "_".join(part for part in (param, role, unit) if part)


@dataclass(frozen=True)
class TimeBase:
    """Run-clock seconds <-> the tables' t_s and wall_time_ns."""

    origin: float  # run-clock s at which t_s = 0
    offset_ns: int  # Unix ns of run-clock 0
    source: str  # "profile start", "first frame" or "first message"

    def t_s(self, t: np.ndarray) -> np.ndarray:
        """Seconds from the origin."""
        return np.asarray(t, dtype=float) - self.origin

    def wall_ns(self, t: np.ndarray) -> np.ndarray:
        """Unix ns of run-clock times (exact for whole-nanosecond run times)."""
        return np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64) + np.int64(self.offset_ns)

    @property
    def start_ns(self) -> int:
        """Unix ns of t_s = 0 (the profile start of a rig run)."""
        return int(round(self.origin * 1e9)) + self.offset_ns


def time_base(reader: LogReader, metadata: dict | None = None) -> TimeBase:
    """The log's time base: its profile start, else its first frame, else its first message."""
    meta = reader.metadata() if metadata is None else metadata
    clock = meta.get("clock", {})
    offset_ns = clock.get("time_offset_ns")
    if offset_ns is None:
        offset_ns = round(float(clock.get("time_offset", 0.0)) * 1e9)
    start = meta.get("run", {}).get("profile_start_s")
    if start is not None:
        return TimeBase(float(start), int(offset_ns), "profile start")
    try:
        first = next(iter(reader.frames()), None)
    except ValueError:  # no image topic (LogError)
        first = None
    if first is not None:
        return TimeBase(float(first.t), int(offset_ns), "first frame")
    return TimeBase(float(reader.summary()["start"] or 0.0), int(offset_ns), "first message")


def _topics(reader: LogReader) -> set[str]:
    return {t["topic"] for t in reader.summary()["topics"]}


def _num(v) -> float:
    return np.nan if v is None else float(v)


def _stamped(base: TimeBase, t: list[float]) -> Columns:
    return {"t_s": base.t_s(t), "wall_time_ns": base.wall_ns(t)}


def _messages(reader: LogReader, topic: str) -> Iterator[tuple[float, dict]]:
    return reader.messages(topic) if topic in _topics(reader) else iter(())


def _per_frame(reader: LogReader, topic: str) -> tuple[list[float], list[int], list[dict], list[list[str]]]:
    """(t, seq, params, flags) of /estimate or /expected."""
    t, seq, params, flags = [], [], [], []
    for ti, m in _messages(reader, topic):
        t.append(ti)
        seq.append(m["seq"])
        params.append(m["params"])
        flags.append(m.get("flags", []))
    return t, seq, params, flags


def _names(rows: list[dict]) -> list[str]:
    """Parameter names in order of first appearance."""
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(row))
    return list(names)


@dataclass
class PerFrame:
    """The logged estimates with the expected values of their frames, as arrays."""

    t: np.ndarray  # run-clock s
    seq: np.ndarray
    params: tuple[str, ...]
    estimated: np.ndarray  # (N, k)
    expected: np.ndarray  # (N, k), NaN where no expectation was logged for the frame
    flags: list[list[str]]


def per_frame(reader: LogReader) -> PerFrame:
    """/estimate joined with /expected by frame seq."""
    t, seq, params, flags = _per_frame(reader, "/estimate")
    _, eseq, eparams, _ = _per_frame(reader, "/expected")
    expected_by_seq = dict(zip(eseq, eparams))
    names = tuple(_names(params))
    est = np.array([[_num(row.get(p)) for p in names] for row in params]).reshape(len(t), len(names))
    exp = np.array([[_num(expected_by_seq.get(s, {}).get(p)) for p in names] for s in seq]).reshape(len(t), len(names))
    return PerFrame(np.asarray(t, dtype=float), np.asarray(seq, dtype=np.int64), names, est, exp, flags)


def estimates(reader: LogReader, base: TimeBase) -> Columns:
    """Per logged estimate: t_s, wall_time_ns, then frame_columns()' seq, each parameter, its
    expected value and error (joined by frame seq; NaN where none was logged) and the flags."""
    rows = per_frame(reader)
    columns = frame_columns(base.t_s(rows.t), rows.seq, rows.params, rows.estimated, rows.expected, rows.flags)
    out = {**_stamped(base, rows.t), **{k: v for k, v in columns.items() if k != "t_s"}}
    out["flags"] = np.array(out["flags"], dtype=object)
    return out


def frame_columns(t_s: np.ndarray, seq: np.ndarray, params: tuple[str, ...], values: np.ndarray,
                  expected: np.ndarray | None = None, flags: list | None = None) -> dict[str, Any]:
    """The per-frame table of an analysis, the one layout `rig analyze --csv` writes and
    `Analysis.to_pandas()` returns: t_s (s from the profile start; foreign logs: the first frame),
    seq, each parameter, its expected value and its error, units in the names (`b1_px_s`,
    `b1_expected_px_s`, `b1_error_px_s`), flags ';'-joined."""
    values = np.asarray(values, dtype=float).reshape(len(t_s), len(params))
    expected = np.full_like(values, np.nan) if expected is None else np.asarray(expected, dtype=float)
    columns: dict[str, Any] = {"t_s": np.asarray(t_s, dtype=float), "seq": np.asarray(seq, dtype=np.int64)}
    for role, table in (("", values), ("expected", expected), ("error", values - expected)):
        for i, p in enumerate(params):
            columns[param_column(p, role)] = table[:, i]
    columns["flags"] = [";".join(f) for f in flags] if flags is not None else [""] * len(t_s)
    return columns


def expected(reader: LogReader, base: TimeBase) -> Columns:
    """Per logged expectation: t_s, wall_time_ns, seq and each parameter's expected value."""
    t, seq, params, _ = _per_frame(reader, "/expected")
    out = {**_stamped(base, t), "seq": np.asarray(seq, dtype=np.int64)}
    for p in _names(params):
        out[param_column(p)] = np.array([_num(row.get(p)) for row in params])
    return out


def features(reader: LogReader, base: TimeBase) -> Columns:
    """Per frame: t_s, wall_time_ns, seq and each tracked point's image-plane px (pK_x_px, pK_y_px;
    origin at the principal point, y up; NaN = lost)."""
    t, seq, points = [], [], []
    for ti, m in _messages(reader, "/features"):
        t.append(ti)
        seq.append(m["seq"])
        points.append(m["points"])
    width = max((len(p) for p in points), default=0)
    grid = np.full((len(points), width, 2), np.nan)
    for i, row in enumerate(points):
        for k, xy in enumerate(row):
            grid[i, k] = [_num(xy[0]), _num(xy[1])]
    out = {**_stamped(base, t), "seq": np.asarray(seq, dtype=np.int64)}
    for k in range(width):
        out[f"p{k}_x_px"], out[f"p{k}_y_px"] = grid[:, k, 0], grid[:, k, 1]
    return out


def _poses(rows: list[list], names: tuple[str, ...]) -> Columns:
    values = np.array([[_num(v) for v in row] for row in rows]).reshape(len(rows), len(names))
    return {name: values[:, i] for i, name in enumerate(names)}


def commands(reader: LogReader, base: TimeBase) -> Columns:
    """Setpoints streamed to the stage: pose (m, rad), velocity (m/s, rad/s) and segment name."""
    t, pos, vel, seg = [], [], [], []
    for ti, m in _messages(reader, "/stage/command"):
        t.append(ti)
        pos.append(m["position"])
        vel.append(m["velocity"])
        seg.append(m["segment"])
    return {**_stamped(base, t), **_poses(pos, POSE), **_poses(vel, VELOCITY),
            "segment": np.array(seg, dtype=object)}


def actual(reader: LogReader, base: TimeBase) -> Columns:
    """Stage poses read back (m, rad), with the controller's own timestamp (s, NaN if none)."""
    t, pos, device = [], [], []
    for ti, m in _messages(reader, "/stage/actual"):
        t.append(ti)
        pos.append(m["position"])
        device.append(_num(m["device_t"]))
    return {**_stamped(base, t), **_poses(pos, POSE), "device_t_s": np.array(device, dtype=float)}


def events(reader: LogReader, base: TimeBase) -> Columns:
    """The run's event log: level, source name and message."""
    t, level, name, text = [], [], [], []
    for ti, m in _messages(reader, "/events"):
        t.append(ti)
        level.append(_LEVELS.get(str(m.get("level", "")), str(m.get("level", "unknown")).lower()))
        name.append(str(m.get("name", "")))
        text.append(str(m.get("message", "")))
    return {**_stamped(base, t), "level": np.array(level, dtype=object), "name": np.array(name, dtype=object),
            "message": np.array(text, dtype=object)}


READERS = {"estimates": estimates, "expected": expected, "features": features, "commands": commands,
           "actual": actual, "events": events}


def read_family(reader: LogReader, family: str, base: TimeBase) -> Columns:
    """One family's columns (FAMILIES); an unknown family is a ValueError naming the known ones."""
    if family not in READERS:
        raise BadInput(f"no table {family!r} (tables: {', '.join(FAMILIES)})")
    return READERS[family](reader, base)
