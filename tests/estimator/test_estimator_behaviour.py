"""Estimator contract: sign convention, flags and holding, streaming == batch, settings handling."""
import numpy as np
import pytest
from tests.helpers.est_synth import rmse, trajectory

from estimator.base import Estimator
from estimator.flags import ESTIMATOR_FLAGS as FLAGS
from estimator.models import get_model
from estimator.registry import ESTIMATORS, list_settings, make_estimator, run_batch

NAMES = sorted(ESTIMATORS)
TIMES = np.arange(151) / 50.0


def ccw(p0: np.ndarray, omega: float, times: np.ndarray) -> np.ndarray:
    """Points rotated counter-clockwise (y up) about the origin, written out with cos/sin."""
    c, s = np.cos(omega * times)[:, None], np.sin(omega * times)[:, None]
    return np.stack([c * p0[:, 0] - s * p0[:, 1], s * p0[:, 0] + c * p0[:, 1]], axis=2)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("model,p0", [("rigid", [[10.0, 0.0], [-5.0, 8.0]]), ("rotation", [[0.0, 12.0]]),
                                      ("affine", [[10.0, 0.0], [-5.0, 8.0], [-4.0, -9.0]])])
def test_counter_clockwise_gives_positive_omega(name, model, p0):
    est = make_estimator(name, model)
    out = run_batch(est, TIMES, list(ccw(np.array(p0), 2.0, TIMES)))[-1]
    omega = out.params["omega"] if "omega" in out.params else (out.params["a3"] - out.params["a2"]) / 2
    assert omega == pytest.approx(2.0, abs=0.02)


@pytest.mark.parametrize("name", NAMES)
def test_streaming_equals_batch_bit_for_bit(name):
    pts = list(ccw(np.array([[10.0, 0.0], [-5.0, 8.0]]), 2.0, TIMES) + np.random.default_rng(1).normal(0, 0.05, (151, 2, 2)))
    pts[40] = None  # a frame without features, and a dropped frame (gap in the times)
    times = np.delete(TIMES, 70)
    pts.pop(70)
    batch = run_batch(make_estimator(name, "rigid"), times, pts)
    est = make_estimator(name, "rigid")
    stream = [est.update(t, p) for t, p in zip(times, pts)]
    assert [(e.t, e.params, e.flags) for e in batch] == [(e.t, e.params, e.flags) for e in stream]
    assert {f for e in batch for f in e.flags} <= set(FLAGS)
    est.reset()
    again = [est.update(t, p) for t, p in zip(times, pts)]
    assert [(e.params, e.flags) for e in again] == [(e.params, e.flags) for e in batch]


@pytest.mark.parametrize("name", NAMES)
def test_coincident_points_flag_ill_conditioned_and_hold(name):
    est = make_estimator(name, "rigid")
    good = ccw(np.array([[10.0, 0.0], [-5.0, 8.0]]), 2.0, TIMES)
    for t, p in zip(TIMES[:100], good[:100]):
        last = est.update(t, p)
    est.update(TIMES[100], None)  # the second marker cannot jump onto the first between two frames
    together = ccw(np.array([[10.0, 0.0], [10.0, 0.0]]), 2.0, TIMES)
    held = [est.update(t, p) for t, p in zip(TIMES[101:], together[101:])]
    assert all("ill_conditioned" in e.flags for e in held[1:])
    values = np.array([list(e.params.values()) for e in held])
    assert np.all(np.isfinite(values))
    np.testing.assert_allclose(values[-1], list(last.params.values()), atol=0.05)


@pytest.mark.parametrize("name", NAMES)
def test_too_few_and_no_features_hold_the_last_value(name):
    est = make_estimator(name, "rigid")
    pts = ccw(np.array([[10.0, 0.0], [-5.0, 8.0]]), 2.0, TIMES)
    for t, p in zip(TIMES[:100], pts[:100]):
        last = est.update(t, p, seq=7)
    assert last.seq == 7 and last.flags == ()
    for t, p, flag in [(TIMES[100], pts[100][:1], "too_few_points"), (TIMES[101], None, "no_features"),
                       (TIMES[102], np.full((2, 2), np.nan), "no_features"),
                       (TIMES[103], np.array([[1.0, 2.0], [np.nan, 3.0]]), "no_features"),
                       (TIMES[104], np.empty((0, 2)), "no_features")]:
        e = est.update(t, p)
        assert e.flags == (flag,) and e.params == last.params
    out = run_batch(est, TIMES[105:], list(pts[105:]))  # features back: estimating again
    assert out[-1].flags == () and out[-1].params["omega"] == pytest.approx(2.0, abs=0.02)


def test_one_point_for_rigid_is_flagged_from_the_start():
    for name in NAMES:
        out = run_batch(make_estimator(name, "rigid"), TIMES[:5], [np.array([[3.0, 4.0]])] * 5)
        assert all(e.flags == ("too_few_points",) and e.params == {"omega": 0.0, "b1": 0.0, "b2": 0.0} for e in out)


def test_gain_below_point_speed_flags_sliding_lost():
    """Points at radius ~10 turning at 2 rad/s move at ~20 px/s."""
    pts = list(ccw(np.array([[10.0, 0.0], [-5.0, 8.0]]), 2.0, TIMES))
    low = run_batch(make_estimator("smo", "rigid", M=15), TIMES, pts)
    assert all("sliding_lost" in e.flags for e in low[10:])
    ok = run_batch(make_estimator("smo", "rigid", M=25), TIMES, pts)
    assert not any("sliding_lost" in e.flags for e in ok)
    truth = np.tile([2.0, 0.0, 0.0], (len(TIMES), 1))
    assert rmse(ok, truth, TIMES, ("omega", "b1", "b2"), after=1.0)[0] < 0.005  # measured 0.0004
    assert rmse(low, truth, TIMES, ("omega", "b1", "b2"), after=1.0)[0] > 0.1  # 0.19: what the flag is for
    weak = run_batch(make_estimator("stsmo", "rigid", L=10), TIMES, pts)
    assert all("sliding_lost" in e.flags for e in weak[10:])


def test_combined_control_carries_speed_beyond_the_switching_gain():
    """u = D sigma + M sgn(sigma): with D = 150 (the appendix's value) M = 5 suffices for 20 px/s."""
    pts = list(ccw(np.array([[10.0, 0.0], [-5.0, 8.0]]), 2.0, TIMES))
    out = run_batch(make_estimator("smo", "rigid", M=5.0, D=150.0), TIMES, pts)
    assert not any("sliding_lost" in e.flags for e in out)
    truth = np.tile([2.0, 0.0, 0.0], (len(TIMES), 1))
    assert rmse(out, truth, TIMES, ("omega", "b1", "b2"), after=1.0)[0] < 0.01  # measured 0.0058


def test_warming_up_then_clean():
    out = run_batch(make_estimator("smo", "rigid"), TIMES, list(ccw(np.array([[10.0, 0.0], [-5.0, 8.0]]), 2.0, TIMES)))
    warm = [e.t for e in out if "warming_up" in e.flags]
    assert warm[0] == 0.0 and max(warm) <= 0.25  # 4 x (2 zeta/wn + tau_c + tau_p) = 0.204 s
    assert all(e.flags == () for e in out if e.t > 0.25)
    for name in ("fdls", "kalman"):
        assert [e.flags for e in run_batch(make_estimator(name, "rigid"), TIMES[:3], [np.eye(2)] * 3)] == [
            ("warming_up",), (), ()]


@pytest.mark.parametrize("name,settings,bound", [
    ("smo", {"ramp": True}, [0.003, 0.06, 0.06]),  # measured 0.0014 0.0344 0.0310
    ("stsmo", {"ramp": True}, [0.006, 0.05, 0.05]),  # 0.0029 0.0256 0.0242
    ("fdls", {}, [0.003, 0.001, 0.001]),  # 0.0013 0.0003 0.0002
    ("kalman", {}, [0.001, 0.001, 0.001]),  # 0.0000 0.0001 0.0001
    # The appendix's step input: each longer frame lets the interpolator catch up, so the
    # frame-averaged speed alternates high/low around a drop (+-0.3 rad/s). Measured 0.217.
    ("smo", {}, [0.3, 0.1, 0.1]),
])
def test_dropped_frames_lengthen_the_step(name, settings, bound):
    """10 % of the frames missing (seeded): the sub-step follows the actual timestamps."""
    model, times = get_model("rigid"), np.arange(301) / 30.0
    keep = np.random.default_rng(0).random(301) > 0.1
    keep[0] = True
    theta = np.array([2.0, 0.5, -0.3])
    pts = trajectory(model, lambda t: theta, np.array([[10.0, 0.0], [-5.0, 8.0]]), times)
    out = run_batch(make_estimator(name, model, **settings), times[keep], list(pts[keep]))
    err = rmse(out, np.tile(theta, (keep.sum(), 1)), times[keep], model.params, after=1.0)
    assert np.all(err <= bound), err


def test_time_must_increase():
    est = make_estimator("smo", "rigid")
    est.update(1.0, np.eye(2))
    with pytest.raises(ValueError, match="does not follow"):
        est.update(1.0, np.eye(2))


def test_settings_are_complete_and_effective():
    est = make_estimator("smo", "rigid", tau_p="0.05", substeps="100", boxcar="false", M=60)
    assert isinstance(est, Estimator) and est.name == "smo" and est.model is get_model("rigid")
    assert set(est.settings) == set(list_settings("smo"))
    assert (est.settings["tau_p"], est.settings["substeps"], est.settings["boxcar"], est.settings["M"]) == (0.05, 100, False, 60.0)
    assert type(est.settings["substeps"]) is int and type(est.settings["M"]) is float
    assert list_settings("smo")["substeps"] == 200 and list_settings("smo")["tau_c"] == 0.001
    for name in NAMES:
        assert make_estimator(name, "rigid").settings == list_settings(name)


def test_the_smo_gain_answers_to_gain_and_rho():
    """`--set gain=20` (the name papers and the issue use) sets M; both at once is refused."""
    assert make_estimator("smo", "rigid", gain="20").settings["M"] == 20.0
    assert make_estimator("smo", "rigid", rho=25).settings["M"] == 25.0
    assert "gain" not in make_estimator("smo", "rigid", gain=20).settings
    with pytest.raises(ValueError, match=r"^setting 'M' of smo given twice, as 'gain' and as 'M'$"):
        make_estimator("smo", "rigid", gain=20, M=40)
    with pytest.raises(ValueError, match=r"^unknown setting 'gain' for kalman"):
        make_estimator("kalman", "rigid", gain=20)


def test_unknown_names_and_bad_values():
    with pytest.raises(ValueError, match=r"^unknown estimator 'x' \(known: smo, stsmo, kalman, fdls\)$"):
        make_estimator("x", "rigid")
    with pytest.raises(ValueError, match=r"^unknown estimator 'x'"):
        list_settings("x")
    with pytest.raises(ValueError, match=r"^unknown model 'xyz'"):
        make_estimator("smo", "xyz")
    with pytest.raises(ValueError, match=r"^unknown setting 'tau_x' for smo \(known: M \(or gain, rho\), D, tau_c, tau_p, substeps, "):
        make_estimator("smo", "rigid", tau_x=1)
    for key, value in [("tau_p", "fast"), ("substeps", "2.5"), ("boxcar", "maybe"), ("M", "nan"), ("substeps", True)]:
        with pytest.raises(ValueError, match=rf"^bad value .* for setting '{key}' of smo: expected "):
            make_estimator("smo", "rigid", **{key: value})
    for key, value in [("substeps", 0), ("tau_p", -1.0), ("M", "0")]:
        with pytest.raises(ValueError, match=rf"^setting '{key}' of smo must be "):
            make_estimator("smo", "rigid", **{key: value})
    with pytest.raises(ValueError, match=r"^setting 'r' of kalman must be > 0"):
        make_estimator("kalman", "rigid", r="0")
