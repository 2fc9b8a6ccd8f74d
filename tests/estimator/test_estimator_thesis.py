"""Thesis chapter 4 simulation cases (section 4.8 / 4.10): exact trajectories, 50 fps, RMSE over t >= 1 s.

Trajectories integrate the model ODE by RK4 (1 ms steps) and are sampled at the frame rate, so
the only errors are the estimators' own. Bounds are the measured RMSE (comments) with margin.
"""
import numpy as np
import pytest
from tests.helpers.est_synth import rmse, trajectory

from estimator.models import get_model
from estimator.registry import make_estimator, run_batch

FPS, DURATION = 50.0, 10.0
TIMES = np.arange(int(DURATION * FPS) + 1) / FPS


def case_a(t):  # pure rotation, constant parameters (thesis Case 1)
    return np.array([2.0, 0.0, 0.0])


def case_b(t):  # rigid motion, time-varying parameters (thesis Case 2)
    return np.array([2 + 0.5 * np.sin(2 * np.pi * 0.25 * t), 2 * np.cos(2 * np.pi * 0.1 * t),
                     1 + np.sin(2 * np.pi * 0.15 * t)])


def case_c(t):  # affine, time-varying (thesis 4.10); trace 0 keeps the points in view
    return np.array([0.2 * np.sin(0.5 * t), -1.5 + 0.3 * np.cos(0.4 * t), 1.5 + 0.2 * np.sin(0.3 * t),
                     -0.2 * np.sin(0.5 * t), 0.5 * np.sin(0.7 * t), 0.5 * np.cos(0.6 * t)])


CASES = {
    "a": ("rigid", case_a, [[10.0, 0.0], [-5.0, 8.0]]),
    "b": ("rigid", case_b, [[10.0, 0.0], [-5.0, 8.0]]),
    "c": ("affine", case_c, [[10.0, 0.0], [-5.0, 8.0], [-4.0, -9.0]]),
}

# RMSE bounds per parameter (model order); measured values in the comment on each line.
BOUNDS = {
    ("a", "smo", False): [0.002, 0.03, 0.03],  # 0.0008 0.0152 0.0154 (default: boxcar on)
    ("a", "smo", True): [0.02, 0.06, 0.06],  # 0.0108 0.0371 0.0374 (thesis output, boxcar off)
    ("a", "stsmo", False): [1e-4, 0.003, 0.003],  # 0.0000 0.0013 0.0013
    ("a", "fdls", False): [5e-4, 1e-6, 1e-6],  # 0.0003 (chord bias (omega dt)^2/12) 0 0
    ("a", "kalman", False): [1e-4, 1e-4, 1e-4],  # 0 0 0 (the model is exact)
    ("b", "smo", False): [0.045, 0.075, 0.06],  # 0.0281 0.0487 0.0384
    ("b", "smo", True): [0.04, 0.08, 0.07],  # 0.0235 0.0522 0.0450
    ("b", "stsmo", False): [0.045, 0.075, 0.05],  # 0.0275 0.0470 0.0314
    ("b", "fdls", False): [0.009, 0.015, 0.01],  # 0.0056 0.0092 0.0065
    ("b", "kalman", False): [0.06, 0.45, 0.33],  # 0.0371 0.3135 0.2175 (q = 0.1: random walk lags)
    ("c", "smo", False): [0.008, 0.007, 0.004, 0.005, 0.02, 0.02],  # 0.0053 0.0043 0.0021 0.0029 0.0133 0.0123
    ("c", "smo", True): [0.01, 0.015, 0.012, 0.007, 0.04, 0.035],  # 0.0066 0.0100 0.0077 0.0045 0.0261 0.0231
    ("c", "stsmo", False): [0.005, 0.007, 0.004, 0.005, 0.02, 0.017],  # 0.0031 0.0042 0.0020 0.0034 0.0124 0.0113
    ("c", "fdls", False): [0.001, 0.0012, 0.0006, 0.001, 0.004, 0.0035],  # 0.0006 0.0008 0.0004 0.0006 0.0025 0.0023
    ("c", "kalman", False): [0.008, 0.01, 0.005, 0.008, 0.1, 0.1],  # 0.0054 0.0068 0.0032 0.0054 0.0705 0.0649
}


@pytest.fixture(scope="module")
def data():
    out = {}
    for name, (model, theta, p0) in CASES.items():
        m = get_model(model)
        out[name] = (m, trajectory(m, theta, np.array(p0), TIMES), np.array([theta(t) for t in TIMES]))
    return out


@pytest.mark.parametrize("case,estimator,thesis_output", sorted(BOUNDS))
def test_thesis_case_rmse(data, case, estimator, thesis_output):
    model, points, truth = data[case]
    settings = {"boxcar": False} if thesis_output else {}
    estimates = run_batch(make_estimator(estimator, model, **settings), TIMES, list(points))
    err = rmse(estimates, truth, TIMES, model.params, after=1.0)
    assert np.all(err <= BOUNDS[case, estimator, thesis_output]), dict(zip(model.params, err.round(5)))
    assert not any(e.flags for e in estimates if e.t >= 1.0)


def test_noisy_rotation_tradeoff():
    """The thesis-simulation scenario (docs/findings.md): 30 fps, noise 0.05 px, omega 2, b (0.5, -0.3), 5 seeds.

    Measured mean RMSE of omega (findings in brackets): smo thesis output 0.122 (0.121), smo
    default (boxcar) 0.056, smo tau_p = 0.1 0.022 (0.023), fdls 0.176 (0.178), kalman q = 0.01
    0.016 (0.018), stsmo 0.057. The sliding mode adds nothing over its filters; the EKF wins.
    """
    model, times = get_model("rigid"), np.arange(301) / 30.0
    theta = np.array([2.0, 0.5, -0.3])
    points = trajectory(model, lambda t: theta, np.array([[10.0, 0.0], [-5.0, 8.0]]), times)
    runs = [("smo", {"boxcar": False}, 0.14), ("smo", {}, 0.07), ("smo", {"tau_p": 0.1, "boxcar": False}, 0.03),
            ("fdls", {}, 0.2), ("kalman", {"q": 0.01, "r": 0.0025}, 0.022), ("stsmo", {}, 0.07)]
    for name, settings, bound in runs:
        errs = []
        for seed in range(5):
            noisy = points + np.random.default_rng(seed).normal(0.0, 0.05, points.shape)
            estimates = run_batch(make_estimator(name, model, **settings), times, list(noisy))
            errs.append(rmse(estimates, np.tile(theta, (len(times), 1)), times, model.params, after=1.0)[0])
        assert np.mean(errs) <= bound, (name, settings, np.mean(errs))
