"""The host-minus-controller clock offset behind every UR sample's host time (drivers.clock_offset)."""
from __future__ import annotations

import numpy as np

from drivers.clock_offset import OFFSET_SLEW, OffsetTracker
from drivers.ur.stage import OFFSET_WINDOW

PERIOD = 0.002  # s, 500 Hz RTDE


def track(offsets: np.ndarray, delays: np.ndarray) -> np.ndarray:
    """The estimate after each packet, for true offsets and read delays per packet."""
    tracker = OffsetTracker(OFFSET_WINDOW)
    out = np.empty(len(offsets))
    for k, (offset, delay) in enumerate(zip(offsets, delays)):
        device_t = 100.0 + k * PERIOD
        tracker.add(device_t, device_t + offset + delay)
        out[k] = tracker.offset
    return out


def test_a_busy_spell_longer_than_the_window_does_not_step_the_offset():
    """2 s of 0.1-0.3 ms read delays, then 4 s in which every packet is read 3-5 ms late (a loaded
    host): a plain window minimum steps up by ~3 ms when the last fast packet ages out."""
    rng = np.random.default_rng(1)
    n_calm, n_busy = int(2.0 / PERIOD), int(4.0 / PERIOD)
    delays = np.concatenate([rng.uniform(0.1e-3, 0.3e-3, n_calm), rng.uniform(3e-3, 5e-3, n_busy)])
    estimate = track(np.full(len(delays), 0.25), delays)
    error = estimate - 0.25
    assert error[:n_calm].max() < 0.3e-3
    assert error.max() < 0.1e-3 + 0.3e-3 + OFFSET_SLEW * 4.0  # at most the slew over the busy spell
    assert np.diff(estimate).max() <= OFFSET_SLEW * PERIOD + 1e-12  # no step up, ever


def test_real_drift_is_followed_both_ways():
    """Controller clock 80 ppm slow, then 80 ppm fast: the estimate stays within 0.3 ms."""
    rng = np.random.default_rng(2)
    n = int(20.0 / PERIOD)
    t = np.arange(n) * PERIOD
    drift = np.where(t < 10.0, 80e-6 * t, 80e-6 * 10.0 - 80e-6 * (t - 10.0))
    delays = rng.uniform(0.05e-3, 0.4e-3, n)
    error = track(0.25 + drift, delays) - (0.25 + drift)
    assert np.abs(error[int(1.0 / PERIOD):]).max() < 0.3e-3
