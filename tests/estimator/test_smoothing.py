"""The zero-lag smoother (estimator.smoothing) on a causal estimate of known motion: a first-order
low-pass of the chord velocities, run forward and over the reversed record as an estimator is,
against the exact velocity. Scored as the corpus is: RMSE % of the peak outside 0.5 s after the
start and each change."""
import numpy as np

from estimator.flags import WARMING_UP
from estimator.smoothing import _shifted, forward_backward, fused_flags

DT = 1 / 30
TAU = 0.067  # s: the low-pass's time constant, about the SMO's delay at rig's defaults
DELAY = TAU + DT / 2  # its delay on a ramp, plus half a frame: a chord belongs to its pair's midpoint
T = np.arange(150) * DT


def lowpass(u: np.ndarray, tau: float = TAU) -> np.ndarray:
    a = DT / (tau + DT)
    y = np.zeros_like(u)
    for k in range(1, len(u)):
        y[k] = y[k - 1] + a * (u[k] - y[k - 1])
    return y


def chords(x: np.ndarray) -> np.ndarray:
    out = np.zeros_like(x)
    out[1:] = np.diff(x) / DT
    return out


def runs(velocity, noise_px: float = 0.02 * DT, tau: float = TAU):
    """(forward, backward in its own order, chords, truth at the frames) for positions that move
    at velocity(t) (integrated finely), with a little position noise."""
    fine = np.arange(0, T[-1] + 1e-9, DT / 100)
    x = np.interp(T, fine, np.concatenate(([0.0], np.cumsum(velocity(fine[:-1] + DT / 200) * DT / 100))))
    x = x + np.random.default_rng(1).normal(0.0, noise_px, len(T))
    return lowpass(chords(x), tau)[:, None], lowpass(chords(x[::-1]), tau)[:, None], chords(x)[:, None], velocity(T)


def rmse_pct(estimate: np.ndarray, truth: np.ndarray, changes: tuple[float, ...]) -> float:
    keep = np.ones(len(T), dtype=bool)
    for c in changes:
        keep &= ~((T >= c) & (T < c + 0.5))
    return 100 * float(np.sqrt(np.mean((estimate[keep, 0] - truth[keep]) ** 2)) / np.max(np.abs(truth)))


def plain_average(forward: np.ndarray, backward: np.ndarray) -> np.ndarray:
    """The former zero-lag smoother: both runs shifted by the delay, averaged."""
    return 0.5 * (_shifted(T, forward[:, 0], DELAY) + _shifted(T, -backward[::-1, 0], -DELAY))[:, None]


def step(t):
    return np.where(t < 1, 0.0, np.where(t < 3, 1.0, -1.0))


def sine(t):
    return np.where(t < 0.5, 0.0, np.sin(np.pi * (t - 0.5)))


def test_velocity_steps_stay_where_they_are():
    forward, backward, chord, truth = runs(step)
    fused, shares = forward_backward(T, forward, backward, DELAY, chord)
    changes = (0.0, 1.0, 3.0)
    # both shifted runs start each step before it; averaged they lead it by a third of the step
    assert np.max(np.abs(plain_average(forward, backward)[(T >= 0.7) & (T < 1), 0])) > 0.3
    for change in changes[1:]:  # before each step the forward run as it ran holds the frame: no lead
        before = (T >= change - 0.3) & (T < change)
        assert np.max(np.abs(fused[before, 0] - truth[before])) < 0.02
        assert np.mean(shares[before, 2]) > 0.5
    assert rmse_pct(fused, truth, changes) < 0.5 < rmse_pct(forward, truth, changes)  # the causal run: 0.67 %
    assert rmse_pct(plain_average(forward, backward), truth, changes) > 5
    assert np.allclose(shares.sum(axis=1), 1.0)


def test_a_sine_loses_its_lag_and_the_reversed_run_its_warm_up():
    forward, backward, chord, truth = runs(sine)
    fused, shares = forward_backward(T, forward, backward, DELAY, chord)
    changes = (0.0, 0.5)
    assert rmse_pct(forward, truth, changes) > 15  # the causal run's lag
    # what is left is mostly the low-pass's amplitude loss at 0.5 Hz, which no shift removes
    loss_pct = 100 * (1 - 1 / np.hypot(1, np.pi * TAU)) / np.sqrt(2)
    assert rmse_pct(fused, truth, changes) < loss_pct + 0.8 < rmse_pct(plain_average(forward, backward), truth, changes)
    end = slice(-6, None)  # the reversed run starts here from rest, mid-motion: the forward run holds these frames
    assert np.max(np.abs(fused[end, 0] - truth[end])) < 0.11 < np.max(np.abs(plain_average(forward, backward)[end, 0] - truth[end]))
    assert np.all(shares[end, 1] + shares[end, 3] < 0.1)


def test_a_run_warming_up_flags_only_the_frames_it_holds():
    forward, backward, chord, _ = runs(sine)
    _, shares = forward_backward(T, forward, backward, DELAY, chord)
    warm = [(WARMING_UP,) if k < 7 else () for k in range(len(T))]  # each run's first 7 frames, in its own order
    lost = [("tracking_lost",) if k == 100 else () for k in range(len(T))]
    flags = fused_flags(T, DELAY, [w + l for w, l in zip(warm, lost)], warm, shares)
    warming = [k for k, f in enumerate(flags) if WARMING_UP in f]
    assert warming and max(warming) < 7  # not the record's end, where the reversed run warms up: shares say who holds it
    assert all(WARMING_UP in flags[k] for k in range(len(T)) if shares[k, 2] >= 0.5 and k < 7)
    assert [k for k, f in enumerate(flags) if "tracking_lost" in f] == [100]  # a frame's own flags stay on it


def test_a_step_just_after_a_frame_leaves_the_frames_either_side_their_own_levels():
    """A fast estimator (tau 0.01 s) and velocity steps a few ms after a frame, as rig's own step
    run has them: the chord over the step mixes both levels and the shifted runs straddle it, so a
    reference interpolated across it put part of the step onto the frame before. A frame's velocity
    is of its instant: the frame before the step has the first level, the frame after it the second."""
    def late_step(t):
        return np.where(t < 1 + 0.004, 0.0, np.where(t < 3 + 0.004, 1.0, -1.0))

    forward, backward, chord, truth = runs(late_step, tau=0.01)
    fused, _ = forward_backward(T, forward, backward, 0.01 + DT / 2, chord)
    for change in (1.0, 3.0):
        side = np.abs(T - change) < 1.5 * DT  # the frame at the change (before it) and the one after
        assert np.max(np.abs(fused[side, 0] - truth[side])) < 0.05, (fused[side, 0], truth[side])
