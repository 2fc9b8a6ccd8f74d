"""The verdict on a fit (estimator.smoothing.evidence_fit): the fit averages the frame-to-frame
scatter away, so its own standard error stands in for it; its departure from the chords counts
only beyond the chords' noise; and what roughness it keeps is a tracker's error, judged tighter."""
from __future__ import annotations

import numpy as np

from estimator.smoothing import WINDOW
from rig.core.verdict import FrameData, VerdictSettings, judge

N, FPS, PEAK = 150, 30.0, 10.0
T = np.arange(N) / FPS


def fit_data(estimated, departed, fit_error) -> FrameData:
    return FrameData(t=T, seq=np.arange(N), flags=[()] * N, params=("b1",), estimated=estimated.reshape(N, 1),
                     fps=FPS, departed=departed.reshape(N, 1), fit_error=fit_error.reshape(N, 1))


def window_means(x: np.ndarray) -> np.ndarray:
    return np.convolve(x, np.ones(WINDOW) / WINDOW, mode="same")


def codes(data: FrameData) -> list[str]:
    return [r.code for r in judge(data).reasons]


def test_a_departure_that_is_the_chords_noise_is_no_reason():
    rng = np.random.default_rng(3)
    noise = window_means(rng.normal(0.0, 0.15 * PEAK, N))  # 5-frame means: ~6.7 % of the peak
    data = fit_data(np.full(N, PEAK), noise, np.full(N, 0.01 * PEAK))
    assert 1.4826 * np.median(np.abs(noise)) > VerdictSettings().max_unfollowed_pct / 100 * PEAK  # the old test failed it
    assert codes(data) == []


def test_a_departure_that_lasts_is_unfollowed():
    rng = np.random.default_rng(3)
    lasting = 0.06 * PEAK * np.sign(np.sin(2 * np.pi * T / 2.0))  # the fit off by 6 % for a second at a time
    data = fit_data(np.full(N, PEAK), lasting + window_means(rng.normal(0.0, 0.02 * PEAK, N)), np.full(N, 0.01 * PEAK))
    verdict = judge(data)
    assert [r.code for r in verdict.reasons] == ["unfollowed"]
    assert "the fit of b1" in verdict.reasons[0].text and verdict.stats["unfollowed_pct"] > 4


def test_a_fit_whose_own_error_is_large_is_uncertain():
    data = fit_data(np.full(N, PEAK), np.zeros(N), np.full(N, 0.08 * PEAK))
    verdict = judge(data)
    assert [r.code for r in verdict.reasons] == ["uncertain"]
    assert verdict.reasons[0].text.startswith("the fit of b1 has a standard error of +-0.8")


def test_roughness_a_fit_keeps_is_judged_tighter_than_a_causal_estimates():
    rng = np.random.default_rng(5)
    rough = PEAK + rng.normal(0.0, 0.025 * PEAK, N)  # 2.5 % RMS about its median
    causal = FrameData(t=T, seq=np.arange(N), flags=[()] * N, params=("b1",), estimated=rough.reshape(N, 1), fps=FPS)
    assert "excursions" not in codes(causal)
    assert "excursions" in codes(fit_data(rough, np.zeros(N), np.full(N, 0.001 * PEAK)))
