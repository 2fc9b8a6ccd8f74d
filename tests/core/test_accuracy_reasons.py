"""The verdict's accuracy reasons on made-up frames: each fires on its numbers (named thresholds
of VerdictSettings) and not on a clean result; the lag is in the stats, measured or from the
estimator's settings."""
import numpy as np
import pytest

from rig.core.delay import result_lag, settings_delay
from rig.core.verdict import FrameData, VerdictSettings, judge, stage_late_line

GOOD = {"pairs": 20, "changed_pct": 40.0, "explained_pct": {"none": 0.0, "estimate": 90.0, "aligned": 97.0},
        "residual": {"none": 40.0, "estimate": 1.4, "aligned": 1.3}, "static_pct": 2.0, "disagreement_pct": 0.0,
        "shift_px": 2.0, "points_on_static_pct": 0.0, "warp": "translation"}


def _frames(n=300, noise=0.0, accuracy=None, **kw) -> FrameData:
    t = np.arange(n) / 30.0
    est = 10.0 + noise * np.random.default_rng(1).standard_normal((n, 1))
    return FrameData(t=t, seq=np.arange(n), flags=[()] * n, params=("b1",), estimated=est,
                     expected=np.full((n, 1), 10.0), fps=30.0, size=(320, 240), accuracy=accuracy, **kw)


def _codes(data, settings=VerdictSettings()):
    return [r.code for r in judge(data, settings).reasons]


def test_a_clean_result_passes_with_its_numbers_in_the_stats():
    v = judge(_frames(noise=0.05, accuracy=GOOD, lag_s=0.07, lag_source="measured"))
    assert v.trustworthy, v.line()
    assert v.stats["photometric"]["explained_pct"]["estimate"] == 90.0
    assert v.stats["lag_s"] == 0.07 and v.stats["lag_source"] == "measured"
    assert v.stats["uncertainty"]["b1"] == pytest.approx(0.05, rel=0.25) and v.stats["uncertainty_pct"] < 1


@pytest.mark.parametrize("change,code,number", [
    ({"explained_pct": {"none": 0.0, "estimate": 0.5, "aligned": 33.0}}, "unexplained", "explains 0 %"),
    ({"disagreement_pct": 13.3}, "disagrees", "13 % of its 2 px shift"),
    ({"static_pct": 21.0, "points_on_static_pct": 13.0}, "static_layer", "covers 21 %"),
])
def test_each_photometric_reason_fires_on_its_numbers(change, code, number):
    v = judge(_frames(accuracy={**GOOD, **change}))
    assert [r.code for r in v.reasons] == [code]
    assert number in v.reasons[0].text, v.reasons[0].text


def test_the_thresholds_are_settings():
    bad = {**GOOD, "disagreement_pct": 7.0, "static_pct": 21.0, "points_on_static_pct": 13.0}
    assert _codes(_frames(accuracy=bad)) == ["disagrees", "static_layer"]
    loose = VerdictSettings(max_disagreement_pct=8.0, max_static_points_pct=15.0)
    assert _codes(_frames(accuracy=bad), loose) == []
    # a static layer with no tracked point on it is named in the stats, not a reason
    assert _codes(_frames(accuracy={**GOOD, "static_pct": 40.0})) == []
    # too few sampled pairs (a log under a few seconds): numbers in the stats, no judgement
    assert _codes(_frames(accuracy={**bad, "pairs": 3})) == []
    # too little of the image changes for the photometric check to judge how much is explained
    assert _codes(_frames(accuracy={**GOOD, "changed_pct": 1.0, "explained_pct": {"estimate": 0.0}})) == []


def test_a_noisy_estimate_is_uncertain():
    v = judge(_frames(noise=1.0))  # 10 % of the 10 px/s peak, frame to frame
    assert [r.code for r in v.reasons] == ["uncertain"]
    assert "b1 scatters by +-" in v.reasons[0].text and "limit 5 %" in v.reasons[0].text
    assert judge(_frames(noise=0.3)).trustworthy  # 3 %


def test_the_lag_from_the_settings_grows_with_the_filter():
    short, long = (settings_delay("smo", "translation", {"tau_p": tau, "ramp": True, "M": 40.0}, 30.0)
                   for tau in (0.02, 0.1))
    assert 0.02 < short < long < 0.3
    assert result_lag({"b1": {"lag_s": 0.083}}, "smo", "translation", {}, 30.0) == (0.083, "measured")
    assert result_lag({}, "smo", "translation", {"tau_p": 0.1}, 30.0)[1] == "settings"
    assert settings_delay("kalman", "rotation", {}, 30.0) > 0


def _circling(omega: float, lag: float, n=300) -> FrameData:
    """b1 = 10 sin(omega t) px/s, the estimate trailing it by `lag`, as a causal estimator would."""
    t = np.arange(n) / 30.0
    est = (10.0 * np.sin(omega * (t - lag)))[:, None]
    return FrameData(t=t, seq=np.arange(n), flags=[()] * n, params=("b1",), estimated=est,
                     expected=(10.0 * np.sin(omega * t))[:, None], fps=30.0, size=(320, 240),
                     lag_s=lag, lag_source="measured")


def test_a_motion_that_changes_within_the_lag_lags():
    # pi rad/s with a 65 ms lag: about 14 % of the peak between estimate and truth, the estimate's
    # own change within the lag says so without the truth
    v = judge(_circling(np.pi, 0.065))
    assert [r.code for r in v.reasons] == ["lags"], v.line()
    assert 8.0 < v.stats["lag_drift_pct"] < 20.0 and "65 ms lag" in v.reasons[0].text
    # the thesis's pi/5 rad/s with the same lag: under 5 %, as its error is
    slow = judge(_circling(np.pi / 5, 0.065))
    assert slow.trustworthy and slow.stats["lag_drift_pct"] < 5.0
    # a constant motion never drifts within the lag, however long the lag
    assert judge(_frames(lag_s=0.3, lag_source="settings")).stats["lag_drift_pct"] < 0.1
    assert _codes(_circling(np.pi, 0.065), VerdictSettings(max_lag_drift_pct=20.0)) == []


def test_brief_excursions_fail_where_the_median_scatter_does_not():
    # a step in b1 (kept by the running median) with a spike of 3 frames every second (left out by
    # scatter's median, as the exposure steps of a gain-stepped log leave them)
    data = _frames()
    est = np.where(data.t < 5.0, 10.0, 5.0)
    est[np.arange(len(est)) % 30 < 3] += 6.0
    v = judge(FrameData(**{**data.__dict__, "estimated": est[:, None]}))
    assert [r.code for r in v.reasons] == ["excursions"], v.line()
    assert v.stats["uncertainty_pct"] < 1.0 and v.stats["excursion_pct"] > 4.0
    assert judge(FrameData(**{**data.__dict__, "estimated": np.where(data.t < 5.0, 10.0, 5.0)[:, None]})).trustworthy


def test_an_estimator_restart_after_a_lost_frame_is_no_excursion():
    """A frame without lock (a jump the tracker withheld), then the estimator's restart transient:
    the running-median window after the reacquired frame is the estimator's own transient, not an
    excursion; the lost frame is counted (1 of 300: under no_lock's limit). The same dip with no
    reacquired lock before it is an excursion."""
    data = _frames()
    est = np.full(len(data.t), 10.0)
    est[151:156] = [10.0, 6.0, 4.0, 7.0, 9.0]  # warming up after the restart at frame 151
    flags = [()] * len(data.t)
    flags[150], flags[151] = ("no_features", "tracking_lost"), ("warming_up", "tracking_reacquired")
    restarted = judge(FrameData(**{**data.__dict__, "estimated": est[:, None], "flags": flags}))
    assert restarted.trustworthy and restarted.stats["no_lock"] == 1, restarted.line()
    unexplained = judge(FrameData(**{**data.__dict__, "estimated": est[:, None]}))
    assert [r.code for r in unexplained.reasons] == ["excursions"], unexplained.line()


def test_a_stage_loop_that_ran_late_is_named_in_the_motion_reasons():
    """A setpoint stream the host paused moves the stage itself unevenly: the excursions it makes
    say so, with the driver's own count; the sentence comes from the outcome record as logged, and
    a malformed record (read from a file) adds nothing rather than failing."""
    data = _frames()
    est = np.where(data.t < 5.0, 10.0, 5.0)
    est[np.arange(len(est)) % 30 < 3] += 6.0
    timing = {"mode": "stream", "priority": "SCHED_FIFO 20",
              "overruns": {"period_s": 0.01, "cycles": 1187, "missed": 18, "late": 3, "longest_gap_s": 0.1376}}
    late = stage_late_line(timing)
    assert late == "the host missed 18 of 1205 10 ms cycles, longest gap 138 ms: other programs were using the CPU"
    v = judge(FrameData(**{**data.__dict__, "estimated": est[:, None], "stage_late": late}))
    assert [r.code for r in v.reasons] == ["excursions"]
    assert "the stage driver's loop ran late" in v.line() and late in v.line()
    quiet = {**timing, "overruns": {**timing["overruns"], "missed": 0, "late": 0, "longest_gap_s": 0.0}}
    assert stage_late_line(quiet) == ""
    for broken in (None, {}, {"overruns": None}, {"overruns": {"period_s": "x"}}, {"overruns": {"period_s": -1}},
                   {"overruns": {**timing["overruns"], "cycles": float("inf")}}):
        assert stage_late_line(broken) == ""
    # a reason of another kind (a stall is the camera's) is left as it was
    dropped = judge(FrameData(**{**data.__dict__, "seq": np.delete(np.arange(len(data.t) + 10), range(50, 60)),
                                 "stage_late": late}))
    assert dropped.reasons and all("stage driver" not in r.text for r in dropped.reasons)


def test_a_smooth_fast_circle_is_no_excursion():
    """A zero-lag estimate of a pi rad/s circle from rest, without expectations (a foreign log): the
    running median flattens its peaks and cuts the step onto the first one off, which its twicing
    gives back and the estimate's own step leaves out; a slip of 5 frames at a peak still counts."""
    t = np.arange(180) / 30.0
    on = (t >= 0.5) & (t < 5.0)
    circle = np.where(on[:, None], 30.0 * np.c_[np.sin(np.pi * (t - 0.5)), np.cos(np.pi * (t - 0.5))], 0.0)
    circle += 0.1 * np.random.default_rng(2).standard_normal(circle.shape)
    data = FrameData(t=t, seq=np.arange(180), flags=[()] * 180, params=("b1", "b2"), estimated=circle,
                     fps=30.0, size=(320, 240))
    v = judge(data)
    assert v.trustworthy and v.stats["excursion_pct"] < 3.0, v.line()
    slipped = circle.copy()
    slipped[60:65, 0] += 12.0
    assert _codes(FrameData(**{**data.__dict__, "estimated": slipped})) == ["excursions"]
