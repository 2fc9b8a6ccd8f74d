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

from estimator.flags import ILL_CONDITIONED, SLIDING_LOST, WARMING_UP
from ground.errors import SettingError

SMOOTHERS = ("auto", "causal", "zero-lag")  # auto: the offline analysis chooses (rig.offline.analysis)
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
    return np.stack([_shifted(mid, chords[1:, j], 0.0, at=t) for j in range(chords.shape[1])], axis=1)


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


def check_smoother(name: str) -> str:
    if name not in SMOOTHERS:
        raise SettingError(f"unknown smoother '{name}' (known: {', '.join(SMOOTHERS)})")
    return name
