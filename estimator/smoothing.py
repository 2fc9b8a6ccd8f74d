"""Zero-lag smoothing of a causal estimate, for offline re-analysis only.

A causal estimator delays what it sees by its filter (the SMO's tau_p, the Kalman's q). Run the
same estimator once forward and once over the time-reversed frames, where the same delay becomes
a lead. Taken back by the estimator's delay (its group delay, known from its settings) either run
follows a smoothly varying motion without lag, but neither can follow a change of the motion: a
filter's step response shifted by its delay starts before the step, and a shifted run has no data
for the last (forward) or first (backward) delay of the record, where the reversed run is also
still warming up. Near a change the runs as they ran are right on one side each: the forward run
before it (it has seen nothing of it), the backward run after it.

So each frame takes a weighted mean of four candidates (the two shifted runs, the two as run), as
the Chung-Kennedy forward-backward filter does: each candidate's evidence is its mean squared
difference from a zero-lag reference (the chord velocity of each frame pair, interpolated to the
frame times: unbiased but noisy) over a few frames, the past ones for the forward run as run (and
against the chord that ends at each frame: of a step between two frames the first is the forward
run's, which has seen none of it, the second the backward run's), the following ones for the
backward run as run, both sides for the shifted runs; the weight goes as
the inverse square of that evidence plus a floor set by the reference's own scatter, so candidates
that all agree within the noise share the frame and one that stands out from the reference loses
it. Velocities of the reversed run are negated (time runs the other way).
"""
from __future__ import annotations

import numpy as np

from estimator.flags import (ILL_CONDITIONED, NO_FEATURES, SLIDING_LOST, TOO_FEW_POINTS, TRACKING_LOST,
                             TRACKING_REACQUIRED, WARMING_UP)
from ground.errors import SettingError

SMOOTHERS = ("auto", "causal", "zero-lag", "fit")  # auto: the offline analysis chooses (rig.offline.analysis)
CANDIDATES = ("forward shifted", "backward shifted", "forward as run", "backward as run")
WINDOW = 5  # frames a candidate's evidence is averaged over
SHARPNESS = 2.0  # weights go as the evidence's inverse to this power
STATE_FLAGS = (WARMING_UP, ILL_CONDITIONED, SLIDING_LOST)  # flags of the estimator's state, not of the frame
NOISE_FLOOR = 4.0  # the evidence's floor, in units of the reference's scatter: differences within it all count alike


def reversed_times(t: np.ndarray) -> np.ndarray:
    """Times of the frames in reverse order, increasing, starting where t starts."""
    t = np.asarray(t, dtype=float)
    return t[0] + (t[-1] - t[::-1])


def chord_reference(t: np.ndarray, chords: np.ndarray) -> np.ndarray:
    """(N, k) at frame times t from chord velocities (N, k): row i the chord from frame i - 1 to i
    (row 0 unused), which belongs to the pair's midpoint; linear between midpoints."""
    t = np.asarray(t, dtype=float)
    chords = np.asarray(chords, dtype=float).reshape(len(t), -1)
    if len(t) < 3:
        return chords.copy()
    mid = 0.5 * (t[1:] + t[:-1])
    ref = np.stack([_shifted(mid, chords[1:, j], 0.0, at=t) for j in range(chords.shape[1])], axis=1)
    for j in range(chords.shape[1]):
        for k in _straddling(chords[:, j]):  # the chord ending at frame k holds a step: neither end takes it
            ref[k - 1, j], ref[k, j] = chords[k - 1, j], chords[k + 1, j]
    return ref


STEP_SHARE = 0.3  # chords either side of one this part of their peak apart: a step between frames (a pi rad/s circle: 0.2)


def _straddling(chords: np.ndarray) -> list[int]:
    """Rows k of the chords (row k: frame k - 1 to k) whose interval holds a velocity step: its two
    neighbours over STEP_SHARE of the chords' peak apart, the most of the rows beside it. A frame's
    velocity is of its instant, so the frame before that interval has the step's first level and
    the frame after it the second, whatever part of each the chord itself mixes."""
    c = np.asarray(chords, dtype=float)[1:]
    finite = np.isfinite(c)
    if finite.sum() < 3:
        return []
    peak = float(np.percentile(np.abs(c[finite]), 99))
    across = np.zeros(len(c) + 2)
    across[2:-2] = np.nan_to_num(np.abs(c[2:] - c[:-2]))  # across[i + 1]: the neighbours of row i apart
    return [i + 1 for i in range(1, len(c) - 1)
            if across[i + 1] > STEP_SHARE * peak and across[i + 1] >= across[i] and across[i + 1] > across[i + 2]]


def forward_backward(t: np.ndarray, forward: np.ndarray, backward: np.ndarray, delay: float,
                     chords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the zero-lag estimate (N, k), each candidate's share of each frame (N, 4), in CANDIDATES
    order, averaged over the parameters) at frame times t from the forward run's and the reversed
    run's estimates (both (N, k), the reversed one in its own frame order), the estimator's delay
    (s) and the chord velocities (N, k: row i from frame i - 1 to i, row 0 unused; fdls gives them)."""
    t = np.asarray(t, dtype=float)
    fwd = np.asarray(forward, dtype=float).reshape(len(t), -1)
    bwd = -np.asarray(backward, dtype=float).reshape(len(t), -1)[::-1]
    chords = np.asarray(chords, dtype=float).reshape(fwd.shape)
    ref = chord_reference(t, chords)
    out = np.empty_like(fwd)
    shares = np.zeros((len(t), len(CANDIDATES)))
    for j in range(fwd.shape[1]):
        candidates = np.stack([_shifted(t, fwd[:, j], delay), _shifted(t, bwd[:, j], -delay), fwd[:, j], bwd[:, j]])
        weights = _weights(candidates, ref[:, j], chords[:, j])
        out[:, j] = np.sum(weights * np.nan_to_num(candidates), axis=0)
        shares += weights.T / fwd.shape[1]
    return out, shares


def departure(t: np.ndarray, fused: np.ndarray, chords: np.ndarray) -> np.ndarray:
    """(N, k) how far a zero-lag estimate's WINDOW-frame means stand from the chord velocities' (the
    zero-lag reference), per frame: what the fusion could not follow (every candidate trailing a
    motion that changes again before the estimator settles) shows here, as noise mostly does not."""
    fused = np.asarray(fused, dtype=float).reshape(len(t), -1)
    ref = chord_reference(t, chords)
    h = WINDOW // 2
    return np.stack([_window_mean(fused[:, j] - ref[:, j], h, h) for j in range(fused.shape[1])], axis=1)


def fused_flags(t: np.ndarray, delay: float, forward: list[tuple[str, ...]], backward: list[tuple[str, ...]],
                shares: np.ndarray) -> list[tuple[str, ...]]:
    """Each frame's flags: what both runs say of the frame itself (no points, the tracker's flags),
    and a flag of an estimator's state (warming up, ill-conditioned, sliding lost) where the
    candidates that carry it (a shifted run's from the frame it was taken from) hold at least half
    the frame's weight. backward: the reversed run's flags, in its own frame order."""
    t = np.asarray(t, dtype=float)
    backward = backward[::-1]
    ahead = _nearest(t, t + delay)
    behind = _nearest(t, t - delay)
    out = []
    for i in range(len(t)):
        sources = (forward[ahead[i]], backward[behind[i]], forward[i], backward[i])
        flags = [f for f in dict.fromkeys((*forward[i], *backward[i])) if f not in STATE_FLAGS]
        for flag in STATE_FLAGS:
            if sum(share for share, carried in zip(shares[i], sources) if flag in carried) >= 0.5:
                flags.append(flag)
        out.append(tuple(flags))
    return out


def _nearest(t: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Index of the frame nearest each time, clipped to the record."""
    i = np.clip(np.searchsorted(t, at), 1, len(t) - 1) if len(t) > 1 else np.zeros(len(at), dtype=int)
    return np.where(np.abs(at - t[i - 1]) <= np.abs(t[i] - at), i - 1, i) if len(t) > 1 else i


def _weights(candidates: np.ndarray, ref: np.ndarray, chords: np.ndarray) -> np.ndarray:
    """(4, N) weights summing to 1 per frame: inverse evidence (CANDIDATES' windows), floored."""
    ok = np.isfinite(ref)
    if ok.sum() < 3:  # nothing to judge by: the shifted runs alike
        return np.array([[0.5], [0.5], [0.0], [0.0]]) * np.ones(candidates.shape[1])
    floor = (NOISE_FLOOR * _scatter(ref[ok])) ** 2
    # the forward run as run against the chord that ends at each frame (what it has seen), the others
    # against the chords interpolated to the frame times: of a step between two frames, the first
    # is the forward run's (it has seen none of it), the second the backward run's
    against = np.stack([ref, ref, np.concatenate(([np.nan], chords[1:])), ref])
    sq = (candidates - against) ** 2
    sq = np.where(np.isfinite(sq), sq, np.nan)
    past, ahead, around = WINDOW - 1, 0, WINDOW // 2
    evidence = np.stack([_window_mean(sq[0], around, around), _window_mean(sq[1], around, around),
                         _window_mean(sq[2], past, ahead), _window_mean(sq[3], ahead, past)])
    evidence = np.where(np.isfinite(evidence), evidence, np.inf) + floor
    best = evidence.min(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        weights = np.where(best > 0, (best / evidence) ** SHARPNESS, evidence <= 0)  # (the best is 1)
    none = ~np.isfinite(best)  # no candidate can be judged on this frame: the shifted runs alike
    weights[:, none] = np.array([[0.5], [0.5], [0.0], [0.0]])
    return weights / weights.sum(axis=0)


def _window_mean(values: np.ndarray, before: int, after: int) -> np.ndarray:
    """Mean of the finite values from `before` frames before each frame to `after` after it (cut at
    the ends); NaN where the window has none."""
    finite = np.isfinite(values)
    csum = np.concatenate(([0.0], np.cumsum(np.where(finite, values, 0.0))))
    ccount = np.concatenate(([0], np.cumsum(finite)))
    i = np.arange(len(values))
    lo, hi = np.maximum(i - before, 0), np.minimum(i + after + 1, len(values))
    count = ccount[hi] - ccount[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, (csum[hi] - csum[lo]) / count, np.nan)


def _scatter(values: np.ndarray) -> float:
    """The white noise on a series: 1.4826 x the median absolute second difference, over sqrt(6)
    (a second difference of white noise has 6 times its variance); a smooth motion adds little."""
    second = np.diff(values, 2)
    if not len(second):
        return 0.0
    return float(1.4826 * np.median(np.abs(second - np.median(second))) / np.sqrt(6.0))


def _shifted(t: np.ndarray, values: np.ndarray, by: float, at: np.ndarray | None = None) -> np.ndarray:
    """values(at + by) for values given at t (at: t), linear between samples, held at the ends;
    NaN samples left out."""
    at = t if at is None else at
    ok = np.isfinite(values)
    if ok.sum() < 2:
        return values.copy() if at is t else np.full(len(at), values[ok][0] if ok.any() else np.nan)
    return np.interp(at + by, t[ok], values[ok])


# ---- fit: the chord velocities' integral, fitted per segment at the bandwidth the data choose ----------

FIT_DEGREE = 3  # of the local polynomial in the integrated chords (position): velocity quadratic within a window
FIT_HALF_WIDTHS = (2, 3, 4, 5, 6, 8, 10, 12, 15, 18, 22, 27, 33, 40, 50, 60, 75, 90, 110, 135)  # frames
STEP_WINDOW = 5  # frames of chords averaged on each side of a frame boundary when looking for a step
JUMP_THRESHOLD = 30.0  # a jump: a chord this many robust scatters of the chords' differences off both neighbours
STEP_THRESHOLD = 8.0  # a step: the two sides' means this many robust scatters of that difference apart
CONSISTENT = 8.0  # a wider window's slopes may differ from a narrower one's by this times their noise (mean square)
MIN_SEGMENT = 2 * FIT_HALF_WIDTHS[0] + 1  # frames: a shorter segment keeps the estimate given


def evidence_fit(t: np.ndarray, chords: np.ndarray, given: np.ndarray,
                 lost: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(velocities (N, k), the half-width in frames each frame's fit took (N, k), each fitted
    velocity's standard error (N, k)) from the chord velocities (N, k: row i from frame i - 1 to
    i, row 0 unused): between the velocity steps found in the chords, each segment's integral of
    the chords (a position with the tracker's white noise, which a chord velocity carries
    differenced) fitted by local cubics over the widest window whose slopes stay consistent with
    every narrower one's, per segment and parameter, velocity the fit's slope at each frame. A
    window never crosses a step, so a step stays a step; a noisy slow motion gets a wide window,
    a fast-varying one a short one. The standard error is the slope's, from the segment's white
    scatter: what the fit's noise alone leaves (a tracker's slow error, which looks like motion,
    is not in it). Frames outside any segment (too short, no chords) keep `given`, the estimate
    as it was, with a NaN error; `lost` as segments() takes it."""
    t = np.asarray(t, dtype=float)
    chords = np.asarray(chords, dtype=float).reshape(len(t), -1)
    out = np.asarray(given, dtype=float).reshape(chords.shape).copy()
    widths = np.zeros(chords.shape, dtype=int)
    errors = np.full(chords.shape, np.nan)
    for lo, hi in segments(t, chords, lost):
        for j in range(chords.shape[1]):
            c = chords[lo + 1:hi + 1, j]
            s = np.concatenate(([0.0], np.cumsum(c * np.diff(t[lo:hi + 1]))))
            best = _widest_consistent(t[lo:hi + 1], s)
            if best is not None:
                out[lo:hi + 1, j], widths[lo:hi + 1, j], errors[lo:hi + 1, j] = best
    return out, widths, errors


UNMEASURED = (NO_FEATURES, TOO_FEW_POINTS, TRACKING_LOST, TRACKING_REACQUIRED, ILL_CONDITIONED)  # a chord held or jumping


def unmeasured(flags: list[tuple[str, ...]]) -> np.ndarray:
    """(N,) the frames whose chord (from the frame before) is no measurement: held, or across a re-acquisition."""
    return np.array([any(f in UNMEASURED for f in frame) for frame in flags], dtype=bool)


def segments(t: np.ndarray, chords: np.ndarray, lost: np.ndarray | None = None) -> list[tuple[int, int]]:
    """(first, last) frames of each stretch between velocity steps and jumps in the chords
    (N, k), at least MIN_SEGMENT frames long; the frame at a step is in neither.
    A step is a frame boundary where the mean chords of the STEP_WINDOW frames either side differ
    by STEP_THRESHOLD times that difference's robust scatter, less the mean of the differences
    2 STEP_WINDOW frames either side (so a steadily turning motion, whose difference changes
    slowly, is no step), the largest such within STEP_WINDOW frames; a jump, one chord far off its neighbours, is left out of both, as
    is the chord ending at a frame `lost` marks (N: the tracker lost or re-acquired its points)."""
    c = np.asarray(chords, dtype=float).reshape(len(t), -1)[1:]  # chord i - 1 ends at frame i
    n = len(c)
    if n + 1 < MIN_SEGMENT:
        return []
    finite = np.isfinite(c).all(axis=1)
    w = STEP_WINDOW
    # jumps: a chord far off both its neighbours, on the same side (a step is near one of them)
    step = np.diff(c, axis=0)
    scale = np.maximum(1.4826 * np.nanmedian(np.abs(step - np.nanmedian(step, axis=0)), axis=0), 1e-12)
    pad = np.full((1, c.shape[1]), np.nan)
    left, right = np.vstack((pad, step)), np.vstack((step, pad))  # c[k] - c[k-1], c[k+1] - c[k]
    spike = (left * right < 0) & (np.fmin(np.abs(left), np.abs(right)) > JUMP_THRESHOLD * scale)
    bad = ~finite | np.any(spike, axis=1) | (np.zeros(n, dtype=bool) if lost is None else np.asarray(lost)[1:])
    # steps: chords k (frames k -> k + 1) before boundary frame b are c[:b], after it c[b:]
    cs = np.concatenate((np.zeros((1, c.shape[1])), np.cumsum(np.where(bad[:, None], 0.0, c), axis=0)))
    cn = np.concatenate(([0], np.cumsum(~bad)))
    b = np.arange(n + 1)
    lo, hi = np.maximum(b - w, 0), np.minimum(b + w, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        before = (cs[b] - cs[lo]) / (cn[b] - cn[lo])[:, None]
        after = (cs[hi] - cs[b]) / (cn[hi] - cn[b])[:, None]
    d = after - before
    d[(b < w) | (b > n - w)] = np.nan
    # less the mean of the differences 2 STEP_WINDOW frames either side: a smoothly turning motion
    # changes its difference slowly, a step's stands alone
    around = np.full((2, *d.shape), np.nan)
    around[0, 2 * w:], around[1, :-2 * w] = d[:-2 * w], d[2 * w:]
    with np.errstate(invalid="ignore"):
        level = np.nansum(around, axis=0) / np.isfinite(around).sum(axis=0)
    raw, d = d, d - np.where(np.isfinite(level), level, 0.0)
    # the scatter from the quietest quarter of the boundaries (a normal's 25th percentile of |x| is
    # 0.3186 sigma): a record of short legs has steps' windows on most of its boundaries
    spread = np.nanpercentile(np.abs(d - np.nanmedian(d, axis=0)), 25, axis=0) / 0.3186
    peak = np.nanmax(np.abs(c[~bad]), axis=0) if (~bad).any() else np.ones(c.shape[1])
    dev = np.abs(d - np.nanmedian(d, axis=0)) / np.maximum(spread, 1e-6 * peak + 1e-300)
    # a step's own difference carries it; 2 STEP_WINDOW frames off a step the level alone does
    dev[~(np.abs(raw) >= 0.5 * np.abs(d))] = 0.0
    z = np.where(np.isfinite(dev), dev, 0.0).max(axis=1)
    cuts = [int(i) for i in b if z[i] > STEP_THRESHOLD and z[i] == z[max(i - w, 0):i + w + 1].max()]
    # the two chords beside a step may each hold part of it (a step between exposures, a blur):
    # neither stretch uses them, and the frame between keeps the estimate given
    for cut in cuts:
        bad[max(cut - 1, 0):cut + 1] = True
    # a bad chord k cuts between frames k and k + 1 (neither stretch uses it)
    edges = sorted({0, n, *(int(k) for k in np.flatnonzero(bad)), *(int(k) + 1 for k in np.flatnonzero(bad))})
    out = []
    for first, last in zip(edges[:-1], edges[1:]):
        if first < last and not bad[first:last].any() and last - first + 1 >= MIN_SEGMENT:
            out.append((first, last))
    return out


def _widest_consistent(t: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, int, np.ndarray] | None:
    """(slope at each frame, half-width, the slope's standard error at each frame) of the widest
    window whose slopes stay, in mean square over the segment, within CONSISTENT times the noise
    of their difference from every narrower window's (the intersection of confidence intervals,
    over a segment): a window that starts to leave the motion behind differs from the narrower
    ones by more than their noise. The noise is the integral's white scatter (its second
    differences), which a tracker's sub-pixel ripple joins; None if the segment is shorter than
    the narrowest window."""
    sigma2 = _scatter(s) ** 2
    fits: list[tuple[int, np.ndarray, np.ndarray]] = []
    for h in FIT_HALF_WIDTHS:
        if 2 * h + 1 > len(s):
            break
        _, slope, _, var = _local_fit(t, s, h)
        if any(np.mean((slope - narrow) ** 2) > CONSISTENT * sigma2 * max(float(np.mean(narrow_var - var)), 0.0)
               + 1e-30 for _, narrow, narrow_var in fits):
            break
        fits.append((h, slope, var))
    if not fits:
        return None
    h, slope, var = fits[-1]
    return slope, h, np.sqrt(sigma2 * var)


def _local_fit(t: np.ndarray, s: np.ndarray, h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(value, slope, leverage of the frame's own sample, the slope's variance per unit variance of
    the samples) at each frame of a FIT_DEGREE polynomial fitted over the 2h + 1 frames centred on
    it (shifted inside the record at its ends)."""
    n, width = len(t), 2 * h + 1
    start = np.clip(np.arange(n) - h, 0, n - width)
    idx = start[:, None] + np.arange(width)
    scale = max(float(t[-1] - t[0]) / max(n - 1, 1) * h, 1e-12)
    x = (t[idx] - t[:, None]) / scale
    v = x[:, :, None] ** np.arange(FIT_DEGREE + 1)
    normal = np.einsum("nwi,nwj->nij", v, v)
    inverse = np.linalg.inv(normal)
    coef = np.einsum("nij,nwj,nw->ni", inverse, v, s[idx])
    return coef[:, 0], coef[:, 1] / scale, inverse[:, 0, 0], inverse[:, 1, 1] / scale ** 2


def check_smoother(name: str) -> str:
    if name not in SMOOTHERS:
        raise SettingError(f"unknown smoother '{name}' (known: {', '.join(SMOOTHERS)})")
    return name
