"""Whether a result can be trusted: a data-quality verdict from the frames and the estimator.

An RMSE says how far the estimate was from the expectation, not whether the data could carry an
estimate at all: a gain below the marks' speed, marks out of view, lost or stalled frames, an
estimate gone to infinity or a run cut short all still give a number. judge() looks at what every
frame says (times, frame numbers, estimator flags, estimates, expected values) and lists each
reason, with its numbers, why the result should not be trusted; none means trustworthy. Pure: the
same verdict online (rig.run) and offline (rig.offline), from the same frames.

Thresholds are VerdictSettings, named and defaulted for a lab (README "Verdict").
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from drivers.frame_timing import STALL_FACTOR, find_stalls
from drivers.realtime import CycleOverruns
from estimator.flags import (CHOICE_CONTESTED, ILL_CONDITIONED, NO_FEATURES, SLIDING_LOST, TOO_FEW_POINTS,
                             TRACKING_LOST, TRACKING_REACQUIRED)
from estimator.smoothing import WINDOW as DEPARTURE_WINDOW
from rig.core.host import starvation_line
from rig.core.metrics import SCATTER_WINDOW, excursion, lag_drift, median_steps, scatter
LOCK_FLAGS = (NO_FEATURES, TOO_FEW_POINTS, TRACKING_LOST)
"""Estimator (and tracker) flags of a frame without lock: too few of the marks were found."""
FLAGS = (*LOCK_FLAGS, SLIDING_LOST, ILL_CONDITIONED, CHOICE_CONTESTED)
"""The flags the verdict counts, in the order of flag_bits (new ones appended: logged bits keep their meaning)."""


@dataclass(frozen=True)
class VerdictSettings:
    """The thresholds, each a named setting. Percentages are of the frames they name."""

    max_dropped_pct: float = 1.0  # frames missing from the counter, % of the frames it numbered
    stall_factor: float = STALL_FACTOR  # a frame interval over this many nominal intervals is a stall
    max_stall_pct: float = 1.0  # stalls the counter does not show (no number missing), % of the frames
    max_gap_s: float = 0.2  # any one frame interval longer than this (s), numbers missing or not
    max_lost_pct: float = 2.0  # moving frames without lock (no_features, too_few_points, tracking_lost)
    max_sliding_lost_pct: float = 2.0  # moving frames flagged sliding_lost
    max_ill_conditioned_pct: float = 2.0  # moving frames flagged ill_conditioned
    max_contested_pct: float = 2.0  # moving frames where auto's runner-up tracker explained the frame better
    divergence_factor: float = 100.0  # an estimate over this many times the peak expected has diverged
    divergence_floor: float = 0.01  # ... where that bound is at least this part of the physical one
    moving_fraction: float = 0.01  # a frame is moving when an expected value is over this part of its peak
    min_pairs: int = 4  # sampled frame pairs the photometric check needs before it judges (a short log: stats only)
    min_changed_pct: float = 2.0  # sampled blocks that must change between frames before the photometric check judges
    min_explained_pct: float = 60.0  # of the changed blocks, the share the estimated motion must explain
    max_disagreement_pct: float = 5.0  # the estimate's warps off an independent alignment that explains better
    static_layer_pct: float = 10.0  # blocks that stay put while the estimate moves: a static layer, named
    max_static_points_pct: float = 10.0  # tracked points that may lie on a named static layer
    max_uncertainty_pct: float = 5.0  # a parameter's frame-to-frame scatter, % of its kind's peak
    max_excursion_pct: float = 4.0  # RMS about the running median, % of peak: under 5 %, as lag and bias add to it
    max_lag_drift_pct: float = 5.0  # how far the estimate moves within its own lag, % of its kind's peak
    max_unfollowed_pct: float = 3.0  # a zero-lag estimate's 5-frame means off the chord velocities' (1.4826 x median), % of peak
    max_fit_excursion_pct: float = 1.5  # a fit's RMS about its running median, % of peak: the fit leaves the chords' noise
    # out, so what stays is a tracker's error that looks like motion (or a step into a circle, which the median cuts)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


@dataclass(frozen=True)
class Reason:
    """code: a short stable name (dropped_frames, stalls, ...); text: one line with the numbers."""

    code: str
    text: str


@dataclass(frozen=True)
class Verdict:
    reasons: tuple[Reason, ...] = ()
    stats: dict = field(default_factory=dict)

    @property
    def trustworthy(self) -> bool:
        return not self.reasons

    def line(self) -> str:
        """'trustworthy', or 'NOT trustworthy: <first reason>; <second>; ...'."""
        if self.trustworthy:
            return "trustworthy"
        return "NOT trustworthy: " + "; ".join(r.text for r in self.reasons)

    def as_dict(self) -> dict:
        return {"trustworthy": self.trustworthy, "reasons": [asdict(r) for r in self.reasons],
                "stats": self.stats}

    @classmethod
    def from_dict(cls, values: dict) -> "Verdict":
        reasons = tuple(Reason(str(r.get("code", "")), str(r.get("text", "")))
                        for r in values.get("reasons", []) if isinstance(r, dict))
        stats = values.get("stats")
        return cls(reasons, stats if isinstance(stats, dict) else {})


@dataclass
class FrameData:
    """What the verdict reads, one row per frame in time order.

    t: frame times (s); seq: the camera's frame numbers; flags: per frame, the estimator's flags;
    estimated / expected: (N, k) over params (expected None without expectations); profile_t:
    time from the profile start (None: unknown, every frame counts as moving); fps: nominal rate
    (None: the median interval); size: image width, height in px; marks: how many marks the log
    tracks and min_points how many the model needs; settings: the estimator's (for the gain hint);
    outcome_reason: why the run did not finish ('' = it did)."""

    t: np.ndarray
    seq: np.ndarray
    flags: list
    params: tuple[str, ...]
    estimated: np.ndarray
    expected: np.ndarray | None = None
    profile_t: np.ndarray | None = None
    duration: float | None = None
    fps: float | None = None
    size: tuple[int, int] | None = None
    model: str = ""
    marks: int | None = None
    min_points: int | None = None
    settings: dict = field(default_factory=dict)
    points: np.ndarray | None = None  # (N, M, 2) image-plane px, for the marks' speed in the gain hint
    outcome: tuple[str, str] | None = None  # (code, text) of a run that did not finish
    removed: int = 0  # frames the reading itself left out (repeated stamps): their numbers are not drops
    accuracy: dict | None = None  # the photometric check's numbers (rig.core.accuracy.check), None: not run
    lag_s: float | None = None  # the estimator's delay: measured against expectations, else from its settings
    lag_source: str = ""  # "measured" or "settings"
    starved: tuple[int, float] = (0, 0.0)  # frame deadlines the host missed, longest (s): rig.core.host.starvation
    departed: np.ndarray | None = None  # (N, k) a zero-lag estimate's departure from the chord velocities (None: causal)
    fit_error: np.ndarray | None = None  # (N, k) a fit's standard error per frame (estimator.smoothing.evidence_fit; None: no fit)
    stage_late: str = ""  # the stage driver's own loop ran late (stage_late_line of the outcome's stage_timing)


def flag_bits(flags) -> int:
    """A frame's flags of FLAGS as one integer (bit i: FLAGS[i]), to store a run's flags compactly."""
    return sum(1 << i for i, name in enumerate(FLAGS) if name in flags)


def flags_of_bits(bits: int) -> tuple[str, ...]:
    return tuple(name for i, name in enumerate(FLAGS) if int(bits) >> i & 1)


def _pct(n: int, of: int) -> float:
    return 100.0 * n / of if of else 0.0


def _unit_group(param: str) -> str:
    return param.rstrip("0123456789")


def moving_mask(data: FrameData, settings: VerdictSettings) -> np.ndarray:
    """Frames where the marks should move: an expected value over moving_fraction of its peak;
    without expectations, the frames within the profile; without a profile, every frame."""
    n = len(data.t)
    if data.expected is not None and data.expected.size:
        magnitude = np.abs(np.nan_to_num(data.expected, nan=0.0))
        peak = magnitude.max(axis=0)
        if np.any(peak > 0):
            return np.any(magnitude > settings.moving_fraction * np.where(peak > 0, peak, np.inf), axis=1)
    if data.profile_t is not None and data.duration is not None:
        return (data.profile_t >= 0) & (data.profile_t <= data.duration)
    return np.ones(n, dtype=bool)


def _physical_bound(param: str, fps: float, size: tuple[int, int] | None) -> float:
    """The fastest a parameter can honestly be seen: a whole image, half a turn or a doubling per
    frame (px/s, rad/s, 1/s)."""
    group = _unit_group(param)
    if group == "b":
        return (max(size) if size else 1e4) * fps
    if group == "omega":
        return math.pi * fps
    return fps  # affine a1..a4 (1/s)


def _nominal_interval(data: FrameData) -> float | None:
    if data.fps and data.fps > 0:
        return 1.0 / data.fps
    dt = np.diff(data.t)
    dt = dt[dt > 0]
    return float(np.median(dt)) if dt.size else None


def _timing(data: FrameData, s: VerdictSettings, stats: dict) -> list[Reason]:
    reasons = []
    seq = np.asarray(data.seq, dtype=np.int64)
    numbers = np.unique(seq)  # frames put back in time order keep their numbers: count by value
    dropped = max(int(numbers[-1] - numbers[0] + 1 - numbers.size) - data.removed, 0) if numbers.size else 0
    numbered = len(seq) + dropped
    stats.update(frames=len(seq), dropped=dropped)
    if _pct(dropped, numbered) > s.max_dropped_pct:
        reasons.append(Reason("dropped_frames", f"{dropped} of {numbered} frames dropped "
                                                f"({_pct(dropped, numbered):.1f} %, limit {s.max_dropped_pct:g} %)"))
    interval = _nominal_interval(data)
    if interval is None:
        stats.update(stalls=0, hidden_stalls=0, longest_interval_s=0.0)
        return reasons
    stalls = find_stalls(data.t, seq, interval, s.stall_factor)
    hidden = [x for x in stalls if x.missing == 0]
    dt = np.diff(data.t)
    longest = float(dt.max()) if dt.size else 0.0
    stats.update(stalls=len(stalls), hidden_stalls=len(hidden), longest_interval_s=longest,
                 nominal_interval_s=interval)
    if _pct(len(hidden), len(seq)) > s.max_stall_pct:
        worst = max(hidden, key=lambda x: x.interval)
        reasons.append(Reason("stalls", f"{len(hidden)} frame-interval stalls over {s.stall_factor:g}x the nominal "
                                        f"{1e3 * interval:.0f} ms with no frame number missing "
                                        f"({_pct(len(hidden), len(seq)):.1f} % of frames, limit {s.max_stall_pct:g} %), "
                                        f"longest {1e3 * worst.interval:.0f} ms"))
    if longest > s.max_gap_s:
        k = int(np.argmax(dt))
        missing = int(max(seq[k + 1] - seq[k] - 1, 0))
        reasons.append(Reason("stall", f"frames stalled for {1e3 * longest:.0f} ms at t={data.t[k + 1]:.2f} s "
                                       f"({missing} frame numbers missing in it; limit {1e3 * s.max_gap_s:.0f} ms)"))
    starved = starvation_line(*data.starved)
    if starved:  # the stalls' and drops' cause, measured: the loops waited for a CPU (a full buffer drops)
        stats.update(host_missed=data.starved[0], host_longest_s=data.starved[1])
        reasons = [Reason(r.code, f"{r.text}: {starved}") if r.code in ("stalls", "stall", "dropped_frames") else r
                   for r in reasons]
    return reasons


def _flag_counts(data: FrameData, moving: np.ndarray) -> dict[str, int]:
    counts = {name: 0 for name in (*FLAGS, "no_lock")}
    for flags, m in zip(data.flags, moving):
        if not m:
            continue
        for name in FLAGS:
            if name in flags:
                counts[name] += 1
        counts["no_lock"] += any(name in flags for name in LOCK_FLAGS)
    return counts


def _marks_speed(data: FrameData) -> float | None:
    """The 99th percentile of the tracked marks' image speed (px/s)."""
    if data.points is None or len(data.t) < 3:
        return None
    dt = np.diff(data.t)
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.linalg.norm(np.diff(data.points, axis=0), axis=2) / dt[:, None]
    speed = speed[np.isfinite(speed)]
    return float(np.percentile(speed, 99)) if speed.size else None


def _flags(data: FrameData, s: VerdictSettings, moving: np.ndarray, stats: dict) -> list[Reason]:
    reasons = []
    n = int(moving.sum())
    counts = _flag_counts(data, moving)
    stats.update(moving_frames=n, no_lock=counts["no_lock"], sliding_lost=counts[SLIDING_LOST],
                 ill_conditioned=counts[ILL_CONDITIONED], choice_contested=counts[CHOICE_CONTESTED])
    if _pct(counts["no_lock"], n) > s.max_lost_pct:
        which = ", ".join(f"{name} {counts[name]}" for name in LOCK_FLAGS if counts[name])
        reasons.append(Reason("no_lock", f"no lock on {counts['no_lock']} of {n} moving frames "
                                         f"({_pct(counts['no_lock'], n):.0f} %, limit {s.max_lost_pct:g} %): {which}"))
    if _pct(counts[SLIDING_LOST], n) > s.max_sliding_lost_pct:
        hint = ""
        gain = data.settings.get("M")
        speed = _marks_speed(data)
        if isinstance(gain, (int, float)) and speed is not None:
            hint = f": gain M={gain:g} against the marks' speed of up to {speed:.3g} px/s"
        reasons.append(Reason("sliding_lost", f"sliding lost on {counts[SLIDING_LOST]} of {n} moving frames "
                                              f"({_pct(counts[SLIDING_LOST], n):.0f} %){hint}"))
    if _pct(counts[ILL_CONDITIONED], n) > s.max_ill_conditioned_pct:
        reasons.append(Reason("ill_conditioned", f"ill-conditioned on {counts[ILL_CONDITIONED]} of {n} moving frames "
                                                 f"({_pct(counts[ILL_CONDITIONED], n):.0f} %): the marks' geometry "
                                                 f"cannot pin the {data.model or 'model'} down"))
    if _pct(counts[CHOICE_CONTESTED], n) > s.max_contested_pct:
        contested = counts[CHOICE_CONTESTED]
        reasons.append(Reason("choice_contested", f"auto's choice of tracker contested on {contested} of {n} moving "
                                                  f"frames ({_pct(contested, n):.0f} %, limit {s.max_contested_pct:g} "
                                                  "%): the tracker beside it followed what moved, the choice may be "
                                                  "on a static layer"))
    return reasons


def _divergence(data: FrameData, s: VerdictSettings, stats: dict) -> list[Reason]:
    est = np.asarray(data.estimated, dtype=float).reshape(len(data.t), -1)
    if not est.size:
        return []
    fps = data.fps or (1.0 / (_nominal_interval(data) or 1.0))
    peaks: dict[str, float] = {}
    if data.expected is not None and data.expected.size:
        for j, p in enumerate(data.params):
            col = np.abs(data.expected[:, j])
            col = col[np.isfinite(col)]
            if col.size:
                peaks[_unit_group(p)] = max(peaks.get(_unit_group(p), 0.0), float(col.max()))
    worst = None
    bad_frames = np.zeros(len(est), dtype=bool)
    for j, p in enumerate(data.params):
        bound = _physical_bound(p, fps, data.size)
        peak = peaks.get(_unit_group(p), 0.0)
        if peak > 0:  # floored: a parameter expected at (numerically) zero still has estimation noise
            bound = min(bound, max(s.divergence_factor * peak, s.divergence_floor * bound))
        col = est[:, j]
        bad = ~np.isfinite(col) | (np.abs(np.nan_to_num(col, nan=np.inf)) > bound)
        bad_frames |= bad
        if bad.any():
            finite = np.abs(col[np.isfinite(col)])
            top = float(finite.max()) if finite.size else math.inf
            if worst is None or top / bound > worst[1] / worst[2]:
                worst = (p, top, bound, int((~np.isfinite(col)).sum()))
    stats["diverged_frames"] = int(bad_frames.sum())
    if worst is None:
        return []
    p, top, bound, nonfinite = worst
    extra = f", not finite on {nonfinite}" if nonfinite else ""
    return [Reason("diverged", f"estimate diverged: {p} reached {top:.3g} (bound {bound:.3g}) on "
                               f"{int(bad_frames.sum())} of {len(est)} frames{extra}")]


def judge(data: FrameData, settings: VerdictSettings = VerdictSettings()) -> Verdict:
    """Every reason not to trust the result, in the order a lab would look: how the run ended, the
    model against the marks, frame timing, lock, the estimator's flags, divergence."""
    reasons: list[Reason] = []
    stats: dict = {}
    if data.outcome is not None:
        reasons.append(Reason(*data.outcome))
    if data.marks is not None and data.min_points is not None and data.marks < data.min_points:
        reasons.append(Reason("model_unsupported", f"model {data.model} needs {data.min_points} marks; "
                                                   f"the log tracks {data.marks}"))
    if len(data.t) == 0:
        reasons.append(Reason("no_frames", "no frames"))
        return Verdict(tuple(reasons), {"frames": 0})
    reasons += _timing(data, settings, stats)
    moving = moving_mask(data, settings)
    reasons += _flags(data, settings, moving, stats)
    reasons += _divergence(data, settings, stats)
    uncertain = _uncertainty(data, settings, moving, stats)
    reasons += uncertain
    reasons += _accuracy(data, settings, stats)
    if data.lag_s is not None:
        stats.update(lag_s=float(data.lag_s), lag_source=data.lag_source)
        reasons += _lag_drift(data, settings, moving, stats)
    reasons += _unfollowed(data, settings, moving, stats)
    excursions = _excursions(data, settings, moving, stats)
    reasons += [] if uncertain else excursions  # noise that fails `uncertain` fails this too: named once
    return Verdict(tuple(_with_stage_late(r, data.stage_late) for r in reasons), stats)


MOTION_REASONS = ("uncertain", "excursions", "lags", "disagrees")
"""Reasons a stage that moved unevenly makes (a setpoint stream that paused, then caught up)."""


def _with_stage_late(reason: Reason, stage_late: str) -> Reason:
    """A motion reason with the stage loop's lateness named: the stage itself moved unevenly."""
    if not stage_late or reason.code not in MOTION_REASONS:
        return reason
    return Reason(reason.code, f"{reason.text}; the stage driver's loop ran late, so the stage itself paused "
                               f"and caught up ({stage_late})")


def stage_late_line(stage_timing: dict | None) -> str:
    """The sentence for an outcome's `stage_timing` whose loop missed cycles ('' when none, or not readable:
    it is read from a log)."""
    try:
        return CycleOverruns.from_dict((stage_timing or {})["overruns"]).line()
    except (KeyError, TypeError, ValueError, OverflowError):
        return ""


def _peaks(data: FrameData, est: np.ndarray, moving: np.ndarray) -> dict[str, float]:
    """Each unit group's peak: of the expected values, else the 99th percentile of the estimate."""
    source = data.expected if data.expected is not None and data.expected.size else None
    peaks: dict[str, float] = {}
    for j, p in enumerate(data.params):
        col = source[:, j] if source is not None else est[moving, j]
        col = np.abs(col[np.isfinite(col)])
        if col.size:
            top = float(col.max()) if source is not None else float(np.percentile(col, 99))
            peaks[_unit_group(p)] = max(peaks.get(_unit_group(p), 0.0), top)
    return peaks


PEAK_FLOOR = 1e-9  # a unit group whose peak is below this is held at rest (omega of a translation): not judged in %


STEP_SHARE = 0.3  # a frame-to-frame change over this part of the peak is a step (a pi rad/s circle: 0.1 at 30 fps)


def _beside_no_step(data: FrameData, peaks: dict[str, float]) -> np.ndarray:
    """Samples not within the running-median window of a step of the expected motion (a frame-to-
    frame change over STEP_SHARE of its peak), or, without expectations, of a step of the estimate
    itself (its running median changing by over STEP_SHARE of its kind's peak from one frame to the
    next: a spike leaves the median be), nor after the tracker's lock came back (the estimator
    restarts there, as after a jump the tracker withheld): there the estimator's own transient is,
    and a step onto a changing motion that the median cuts off, not an excursion. The frames
    without lock are counted by no_lock."""
    n = len(data.t)
    keep = np.ones(n, dtype=bool)
    for t0 in data.t[[TRACKING_REACQUIRED in f for f in data.flags]] if len(data.flags) == n else ():
        keep &= ~((data.t >= t0) & (data.t < t0 + SCATTER_WINDOW))
    if n < 2:
        return keep
    if data.expected is not None and data.expected.size:
        expected = np.nan_to_num(np.asarray(data.expected, dtype=float).reshape(n, -1))
        peak = np.abs(expected).max(axis=0)
        jumps = np.any(np.abs(np.diff(expected, axis=0)) > STEP_SHARE * np.where(peak > 0, peak, np.inf), axis=1)
        steps = data.t[1:][jumps]
    else:
        est = np.asarray(data.estimated, dtype=float).reshape(n, -1)
        steps = np.concatenate([median_steps(data.t, est[:, j], STEP_SHARE * peaks[_unit_group(p)])
                                for j, p in enumerate(data.params) if peaks.get(_unit_group(p), 0.0) > PEAK_FLOOR]
                               or [np.zeros(0)])
    for b in steps:
        keep &= np.abs(data.t - b) >= SCATTER_WINDOW
    return keep


def _uncertainty(data: FrameData, s: VerdictSettings, moving: np.ndarray, stats: dict) -> list[Reason]:
    """A parameter's frame-to-frame scatter, or, for a fit (which averages that scatter away), the
    RMS of its own standard error: either over max_uncertainty_pct of its kind's peak."""
    est = np.asarray(data.estimated, dtype=float).reshape(len(data.t), -1)
    if not est.size or not moving.any():
        return []
    fit = _fit_error(data, moving)
    u = fit if fit is not None else [scatter(data.t[moving], est[moving, j]) for j in range(est.shape[1])]
    peaks = _peaks(data, est, moving)
    stats["uncertainty"] = {p: float(u[j]) for j, p in enumerate(data.params)}
    worst = None
    for j, p in enumerate(data.params):
        peak = peaks.get(_unit_group(p), 0.0)
        if peak > PEAK_FLOOR and np.isfinite(u[j]):
            pct = 100.0 * u[j] / peak
            if worst is None or pct > worst[1]:
                worst = (p, pct, u[j], peak)
    if worst is None:
        return []
    stats["uncertainty_pct"] = worst[1]
    if worst[1] <= s.max_uncertainty_pct:
        return []
    p, pct, value, peak = worst
    what = f"the fit of {p} has a standard error of +-{value:.3g}" if fit is not None else \
        f"{p} scatters by +-{value:.3g} frame to frame"
    return [Reason("uncertain", f"{what}, {pct:.1f} % of its peak {peak:.3g} (limit {s.max_uncertainty_pct:g} %)")]


def _fit_error(data: FrameData, moving: np.ndarray) -> list[float] | None:
    """Per parameter, the RMS of a fit's standard error over the moving frames it fitted; None
    when the estimate is no fit, or the fit reached none of them."""
    if data.fit_error is None:
        return None
    err = np.asarray(data.fit_error, dtype=float).reshape(len(data.t), -1)[moving]
    if not np.isfinite(err).any():
        return None
    with np.errstate(invalid="ignore"):
        return [float(np.sqrt(np.nanmean(err[:, j] ** 2))) if np.isfinite(err[:, j]).any() else math.nan
                for j in range(err.shape[1])]


def _worst_pct(data: FrameData, moving: np.ndarray, measure) -> tuple[str, float] | None:
    """The parameter whose measure(t, values, keep) is the largest % of its unit group's peak, over
    the moving frames away from known steps; None when no parameter can be judged."""
    est = np.asarray(data.estimated, dtype=float).reshape(len(data.t), -1)
    if not est.size or not moving.any():
        return None
    peaks = _peaks(data, est, moving)
    keep = _beside_no_step(data, peaks)[moving]
    worst = None
    for j, p in enumerate(data.params):
        peak = peaks.get(_unit_group(p), 0.0)
        value = measure(data.t[moving], est[moving, j], keep)
        if peak > PEAK_FLOOR and np.isfinite(value) and (worst is None or 100.0 * value / peak > worst[1]):
            worst = (p, 100.0 * value / peak)
    return worst


def _excursions(data: FrameData, s: VerdictSettings, moving: np.ndarray, stats: dict) -> list[Reason]:
    """Brief excursions (spikes at exposure steps, slips) that the median scatter leaves out: each
    adds to the error against any truth that steps or ramps, so their RMS bounds it from below."""
    worst = _worst_pct(data, moving, lambda t, v, keep: excursion(t, v, keep=keep))
    if worst is None:
        return []
    stats["excursion_pct"] = worst[1]
    limit = s.max_excursion_pct if data.fit_error is None else s.max_fit_excursion_pct
    if worst[1] <= limit:
        return []
    what = "brief excursions the frame-to-frame scatter leaves out" if data.fit_error is None else \
        "a fit leaves the chords' noise out, so this is a tracker's error that looks like motion"
    return [Reason("excursions", f"{worst[0]} leaves its running median by {worst[1]:.1f} % of its peak (RMS): "
                                 f"{what} (limit {limit:g} %)")]


def _lag_drift(data: FrameData, s: VerdictSettings, moving: np.ndarray, stats: dict) -> list[Reason]:
    """A motion that keeps changing (a circle, a sine) is trailed by the estimator's lag: the
    estimate's change within that lag is the error the lag alone makes, and no other check sees it."""
    worst = _worst_pct(data, moving, lambda t, v, keep: lag_drift(t, v, float(data.lag_s), keep=keep))
    if worst is None:
        return []
    stats["lag_drift_pct"] = worst[1]
    if worst[1] <= s.max_lag_drift_pct:
        return []
    return [Reason("lags", f"{worst[0]} changes by {worst[1]:.1f} % of its peak within the estimator's "
                           f"{1000 * data.lag_s:.0f} ms lag: a causal estimate trails it by about that much "
                           f"(limit {s.max_lag_drift_pct:g} %; offline, the zero-lag smoother removes it)")]


def _unfollowed(data: FrameData, s: VerdictSettings, moving: np.ndarray, stats: dict) -> list[Reason]:
    """A zero-lag estimate that stays off the frame pairs' chord velocities over several frames:
    every run it was fused from trailed the motion (it changed again before the estimator settled),
    which neither the noise checks nor the lag (zero by construction) see. A fit is judged on what
    stays beyond the chords' own noise: the noise of the departure's 5-frame means, from their
    differences 5 frames apart (a departure that lasts differs little over 5 frames, noise by
    sqrt(2) of itself), is taken out in quadrature."""
    if data.departed is None or not moving.any():
        return []
    dep = np.asarray(data.departed, dtype=float).reshape(len(data.t), -1)
    est = np.asarray(data.estimated, dtype=float).reshape(len(data.t), -1)
    peaks = _peaks(data, est, moving)
    fit = data.fit_error is not None
    worst = None
    for j, p in enumerate(data.params):
        peak, col = peaks.get(_unit_group(p), 0.0), dep[moving, j]
        col = col[np.isfinite(col)]
        if peak > PEAK_FLOOR and col.size:
            off = 1.4826 * float(np.median(np.abs(col)))  # robust: a step's few frames stay out
            if fit and col.size > 2 * DEPARTURE_WINDOW:
                noise = 1.4826 * float(np.median(np.abs(col[DEPARTURE_WINDOW:] - col[:-DEPARTURE_WINDOW]))) / math.sqrt(2)
                off = math.sqrt(max(off * off - noise * noise, 0.0))
            pct = 100.0 * off / peak
            if worst is None or pct > worst[1]:
                worst = (p, pct)
    if worst is None:
        return []
    stats["unfollowed_pct"] = worst[1]
    if worst[1] <= s.max_unfollowed_pct:
        return []
    if fit:
        return [Reason("unfollowed", f"the fit of {worst[0]} stays {worst[1]:.1f} % of its peak off the frame pairs' chord "
                                     f"velocities beyond their noise (1.4826 x the median of 5-frame means, the noise "
                                     f"taken out): a motion the fit's windows smooth over (limit {s.max_unfollowed_pct:g} %)")]
    return [Reason("unfollowed", f"the zero-lag {worst[0]} stays {worst[1]:.1f} % of its peak off the frame pairs' "
                                 f"chord velocities (1.4826 x the median of 5-frame means): the runs it fuses trail a motion that "
                                 f"changes before they settle (limit {s.max_unfollowed_pct:g} %)")]


def _accuracy(data: FrameData, s: VerdictSettings, stats: dict) -> list[Reason]:
    """The photometric reasons: the estimated motion does not explain how the frames change, an
    independent alignment explains them better and disagrees, or the tracked points sit on a
    layer that stays put while the rest moves."""
    a = data.accuracy
    if not a:
        return []
    stats["photometric"] = {k: v for k, v in a.items()}
    if a["pairs"] < s.min_pairs:
        return []
    reasons = []
    explained = a["explained_pct"].get("estimate", 100.0)
    if a["changed_pct"] >= s.min_changed_pct and explained < s.min_explained_pct:
        best = max((k for k in a["explained_pct"] if k != "estimate"), key=lambda k: a["explained_pct"][k],
                   default=None)
        alt = f"; {best} explains {a['explained_pct'][best]:.0f} %" if best else ""
        reasons.append(Reason("unexplained", f"the estimated motion explains {explained:.0f} % of the "
                                             f"{a['changed_pct']:.0f} % of the image that changes between sampled "
                                             f"frames (limit {s.min_explained_pct:g} %){alt}"))
    if a["changed_pct"] >= s.min_changed_pct and a["disagreement_pct"] > s.max_disagreement_pct:
        reasons.append(Reason("disagrees", f"an independent alignment (ECC) explains the frames better and puts them "
                                           f"{a['disagreement_pct']:.0f} % of its {a['shift_px']:.2g} px shift away "
                                           f"from the estimate (median of {a['pairs']} sampled pairs, limit "
                                           f"{s.max_disagreement_pct:g} %)"))
    on_static = a.get("points_on_static_pct", 0.0)
    if a["static_pct"] > s.static_layer_pct and on_static > s.max_static_points_pct:
        reasons.append(Reason("static_layer", f"a static layer (dirt on the optics or a background) covers "
                                              f"{a['static_pct']:.0f} % of the moving image and holds "
                                              f"{on_static:.0f} % of the tracked points (limit "
                                              f"{s.max_static_points_pct:g} %)"))
    return reasons
