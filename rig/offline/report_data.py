"""What `rig report` shows of the hardware, read from one log: the stage's commanded against its
actual pose with the following error, the frame intervals with the drops and stalls the verdict
counts, the run's events and the protocol's segments.

Times are seconds from the profile start (a log without one: its first tracked frame), the time
base of the other plots. Positions stay in m and rad here; the page converts at its edge.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.frame_timing import Stall, find_stalls
from rig.core.verdict import VerdictSettings
from rig.log import tables
from rig.log.reader import LogReader
from rig.offline.analysis import PreparedLog, profile_time

AXES = ("x", "y", "z", "yaw")
MOVING_SPAN = (1e-9, 1e-9, 1e-9, 1e-6)  # an axis moves when its setpoints span more than this (m, m, m, rad)
CONSTANT_SPEED = 1e-3  # a segment's speed is one number when its setpoints' speeds agree within this fraction
TIME_SLACK_S = 1e-9  # setpoint times are run-clock floats: one at a segment's start may read a nanosecond early


@dataclass(frozen=True)
class AxisFollowing:
    """One moving axis: the setpoints, the readings, and actual - commanded at each reading inside
    the setpoints' span (the commanded pose interpolated linearly between setpoints)."""

    axis: str
    command_t: np.ndarray
    commanded: np.ndarray  # m (rad for yaw)
    actual_t: np.ndarray
    actual: np.ndarray
    error_t: np.ndarray
    error: np.ndarray

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.error ** 2))) if self.error.size else float("nan")

    @property
    def max_abs(self) -> float:
        return float(np.max(np.abs(self.error))) if self.error.size else float("nan")


@dataclass(frozen=True)
class StageFollowing:
    axes: tuple[AxisFollowing, ...]  # the moving ones; none when the stage stood still
    commands: int
    readings: int


@dataclass(frozen=True)
class FrameIntervals:
    """Each frame's interval since the one before (s), at the later frame's time; the nominal
    interval and the stall threshold as the verdict judged them (None: no interval to judge)."""

    t: np.ndarray
    interval: np.ndarray
    nominal: float | None
    threshold: float | None
    drops: tuple[tuple[float, int], ...]  # (time of the frame after the gap, frame numbers missing)
    stalls: tuple[Stall, ...]

    @property
    def dropped(self) -> int:
        return sum(missing for _, missing in self.drops)


@dataclass(frozen=True)
class SegmentRow:
    """A protocol segment and the setpoints logged inside it: speed range (m/s) and the velocity
    (x, y, z in m/s, yaw rate in rad/s) of its first and last setpoint; None with fewer than two."""

    name: str
    start: float
    end: float
    setpoints: int
    speed: tuple[float, float] | None
    first: np.ndarray | None
    last: np.ndarray | None


@dataclass(frozen=True)
class HardwareView:
    stage: StageFollowing | None  # None: the log has no stage setpoints or no readings
    intervals: FrameIntervals
    events: dict[str, np.ndarray]  # rig.log.tables.events' columns (t_s from the same origin)
    segments: tuple[SegmentRow, ...]
    moving_axes: tuple[int, ...]  # indexes into AXES of the axes the setpoints move


def _time_base(reader: LogReader, meta: dict, prepared: PreparedLog) -> tables.TimeBase:
    base = tables.time_base(reader, meta)
    if base.source == "profile start" or not len(prepared.track.t):
        return base
    return tables.TimeBase(float(prepared.track.t[0]), base.offset_ns, "first frame")


def moving_axes(commands: dict[str, np.ndarray]) -> tuple[int, ...]:
    """The axes whose setpoints span more than MOVING_SPAN."""
    out = []
    for i, name in enumerate(tables.POSE):
        values = commands.get(name, np.empty(0))
        values = values[np.isfinite(values)]
        if values.size and float(values.max() - values.min()) > MOVING_SPAN[i]:
            out.append(i)
    return tuple(out)


def stage_following(commands: dict[str, np.ndarray], actual: dict[str, np.ndarray],
                    axes: tuple[int, ...]) -> StageFollowing | None:
    """Commanded vs actual per moving axis; None when the log lacks either topic's messages."""
    if not len(commands.get("t_s", ())) or not len(actual.get("t_s", ())):
        return None
    ct, at = commands["t_s"], actual["t_s"]
    rows = []
    for i in axes:
        name = tables.POSE[i]
        cmd, act = commands[name], actual[name]
        ck, ak = np.isfinite(cmd), np.isfinite(act)
        inside = ak & (at >= ct[ck].min()) & (at <= ct[ck].max())
        error = act[inside] - np.interp(at[inside], ct[ck], cmd[ck])
        rows.append(AxisFollowing(AXES[i], ct[ck], cmd[ck], at[ak], act[ak], at[inside], error))
    return StageFollowing(tuple(rows), len(ct), len(at))


def frame_intervals(prepared: PreparedLog, stats: dict) -> FrameIntervals:
    """The tracked frames' intervals; nominal interval from the verdict's stats, stalls by the
    verdict's own rule (drivers.frame_timing.find_stalls at VerdictSettings.stall_factor)."""
    t = profile_time(prepared.track, prepared.context)
    seq = np.asarray(prepared.track.seq, dtype=np.int64)
    nominal = stats.get("nominal_interval_s")
    factor = VerdictSettings().stall_factor
    gaps = np.diff(seq) - 1
    drops = tuple((float(t[k + 1]), int(gaps[k])) for k in np.nonzero(gaps > 0)[0])
    stalls = tuple(find_stalls(t, seq, nominal, factor)) if nominal else ()
    return FrameIntervals(t[1:], np.diff(t), nominal, factor * nominal if nominal else None, drops, stalls)


def segment_rows(segments: list, commands: dict[str, np.ndarray]) -> tuple[SegmentRow, ...]:
    """Each (name, start, end) segment with the setpoints logged inside it under its name."""
    t = commands.get("t_s", np.empty(0))
    names = commands.get("segment", np.empty(0, dtype=object))
    velocity = np.stack([commands[v] for v in tables.VELOCITY], axis=1) if len(t) else np.empty((0, 4))
    rows = []
    for name, start, end in segments:
        if not all(isinstance(x, (int, float)) for x in (start, end)):
            continue  # the schema lets a field be a string: not a segment one can place
        inside = (t >= start - TIME_SLACK_S) & (t < end - TIME_SLACK_S) & (names == name)
        v = velocity[inside]
        if len(v) < 2:
            rows.append(SegmentRow(str(name), float(start), float(end), len(v), None, None, None))
            continue
        speed = np.linalg.norm(v[:, :3], axis=1)
        low, high = float(speed.min()), float(speed.max())
        if high - low <= CONSTANT_SPEED * high:
            low = high = float(np.mean(speed))
        rows.append(SegmentRow(str(name), float(start), float(end), len(v), (low, high), v[0], v[-1]))
    return tuple(rows)


def hardware_view(reader: LogReader, meta: dict, prepared: PreparedLog, stats: dict) -> HardwareView:
    """Everything the report's hardware sections draw, from one open log."""
    base = _time_base(reader, meta, prepared)
    commands, actual = tables.commands(reader, base), tables.actual(reader, base)
    axes = moving_axes(commands)
    segments = meta.get("protocol", {}).get("segments", [])
    return HardwareView(stage_following(commands, actual, axes), frame_intervals(prepared, stats),
                        tables.events(reader, base), segment_rows(segments, commands), axes)
