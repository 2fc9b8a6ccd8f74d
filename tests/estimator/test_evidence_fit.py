"""The evidence fit (estimator.smoothing.evidence_fit) on chord velocities of known motion: positions
with white tracker noise, differenced per frame pair as fdls does. A slow motion gets a wide window
(its noise averaged out), a step stays a step, a jump is left out."""
import numpy as np

from estimator.smoothing import evidence_fit, segments

DT = 1 / 30
T = np.arange(150) * DT


def chords_of(velocity, noise_px: float, seed: int = 1) -> np.ndarray:
    """(N, 1) chord velocities (row i from frame i - 1 to i, row 0 unused) of positions moving at
    velocity(t), integrated finely, plus white position noise."""
    fine = np.arange(0, T[-1] + 1e-9, DT / 100)
    x = np.interp(T, fine, np.concatenate(([0.0], np.cumsum(velocity(fine[:-1] + DT / 200) * DT / 100))))
    x = x + np.random.default_rng(seed).normal(0.0, noise_px, len(T))
    out = np.zeros((len(T), 1))
    out[1:, 0] = np.diff(x) / DT
    return out


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a ** 2)))


def test_a_slow_sine_is_averaged_without_lag():
    def sine(t):
        return 10.0 * np.sin(2 * np.pi * 0.2 * t)
    chords = chords_of(sine, 0.05)
    fitted, widths, _ = evidence_fit(T, chords, np.zeros_like(chords))
    inner = slice(5, -5)
    raw = rms(chords[1:, 0] - sine(T[1:] - DT / 2))  # a chord belongs to its pair's midpoint
    err = rms(fitted[inner, 0] - sine(T[inner]))
    assert err < raw / 8  # noise averaged over a wide window
    assert widths[inner].min() >= 10
    assert abs(np.argmax(fitted[inner, 0]) - np.argmax(sine(T[inner]))) <= 1  # no lag


def test_a_step_is_not_smeared():
    def step(t):
        return np.where(t < 1.0, 0.0, np.where(t < 3.0, 12.0, -12.0))
    chords = chords_of(step, 0.02)
    fitted, _, _ = evidence_fit(T, chords, np.zeros_like(chords))
    truth = step(T)
    off = np.abs(fitted[:, 0] - truth) > 0.5  # 4 % of the step
    assert off.sum() <= 2  # at most the frames at the two steps
    assert rms(fitted[~off, 0] - truth[~off]) < 0.1


def test_a_jump_is_left_out():
    def still(t):
        return np.full_like(t, 6.0)
    chords = chords_of(still, 0.02)
    chords[60, 0] += 30.0 / DT  # 30 px between two frames: no velocity the fit may follow
    cuts = segments(T, chords)
    assert [lo for lo, _ in cuts] == [0, 60]
    fitted, _, _ = evidence_fit(T, chords, np.full_like(chords, np.nan))
    assert rms(fitted[np.isfinite(fitted[:, 0]), 0] - 6.0) < 0.1


def test_the_standard_error_is_the_fits_own_noise():
    """On white position noise the error each frame's fit reports is what its slope scatters by
    over noise draws: never a fifth under it, at most half over (towards the record's ends, where
    the window is shifted inside), and where no fit reaches it is NaN."""
    def still(t):
        return np.full_like(t, 6.0)
    errors, reported = [], []
    for seed in range(40):
        fitted, _, err = evidence_fit(T, chords_of(still, 0.1, seed), np.zeros((len(T), 1)))
        errors.append(fitted[10:-10, 0] - 6.0)
        reported.append(err[10:-10, 0])
    actual = np.sqrt(np.mean(np.square(errors), axis=0))
    ratio = np.mean(reported, axis=0) / actual
    assert ratio.min() > 0.8 and ratio.max() < 1.5 and np.median(ratio) < 1.2
    _, _, err = evidence_fit(T[:4], chords_of(still, 0.1)[:4], np.zeros((4, 1)))
    assert np.isnan(err).all()  # too short to fit: the estimate given, with no error to claim
