"""Tracker contract: registry and settings, per-frame state, lost tracking reported (NaN, never
zeros), and models a track cannot support refused with UnsupportedModel."""
import json

import numpy as np
import pytest
from tests.helpers.known_motion import mark_frames, plane_warps, texture_frames, tip_frames, times, Look

from estimator.features import FeatureExtractor
from estimator.registry import make_estimator, run_batch
from estimator.trackers.registry import TRACKERS, from_features, list_settings, make_tracker
from estimator.trackers.state import LOCKED, LOST, REACQUIRED, TOO_FEW_POINTS, UnsupportedModel

T = times()


def test_registry_and_settings():
    assert set(TRACKERS) == {"marks", "tip", "texture", "dense", "auto"}
    with pytest.raises(ValueError, match=r"unknown tracker 'sift' \(known: marks, tip, texture, dense, auto\)"):
        make_tracker("sift")
    with pytest.raises(ValueError, match=r"unknown setting 'foo' for texture \(known: warp, points"):
        make_tracker("texture", foo=1)
    with pytest.raises(ValueError, match="bad value 'x' for setting 'window' of texture: expected int"):
        make_tracker("texture", window="x")
    with pytest.raises(ValueError, match="setting 'window' of texture must be odd"):
        make_tracker("texture", window="20")
    with pytest.raises(ValueError, match="expected one of auto, translation, euclidean, similarity, affine"):
        make_tracker("texture", warp="homography")
    assert make_tracker("tip", min_score="0.7").settings["min_score"] == 0.7  # CLI strings coerced
    assert make_tracker("auto", points="6").settings["points"] == 6  # auto takes every tracker's keys
    with pytest.raises(ValueError, match="setting 'points' of texture must be in 1..64"):
        make_tracker("auto", points=0)
    assert "frames" in list_settings("auto") and "template" in list_settings("auto")
    # a features dict of a log written before trackers: FeatureExtractor settings, meaning marks
    legacy = from_features({"method": "thesis", "threshold": None}, n_points=2)
    assert legacy.name == "marks" and legacy.settings["method"] == "thesis"
    assert from_features({"tracker": "tip"}).name == "tip"


def test_marks_are_feature_extractor_points():
    frames = mark_frames("rigid", {"omega": 0.6}, np.array([[30.0, 0.0], [-20.0, 22.0]]), T[:40])
    fx, tr = FeatureExtractor(n_markers=2), make_tracker("marks", n_points=2)
    for img in frames:
        np.testing.assert_array_equal(tr.extract(img), fx.extract(img))
        assert tr.state.status == LOCKED


def test_more_marks_asked_than_exist_is_reported_not_zeros():
    frames = mark_frames("translation", {"b1": 12.0}, np.array([[20.0, 10.0], [-40.0, -5.0]]), T[:30])
    tr = make_tracker("marks", n_points=3)
    pts = [tr.extract(img) for img in frames]
    st = tr.state.as_dict()
    assert st["status"] == TOO_FEW_POINTS and st["found"] == 2 and st["wanted"] == 3
    assert st["reason"] == "2 marks found, 3 asked for"
    assert all(np.isnan(p).all() for p in pts)
    json.dumps(st)
    out = run_batch(make_estimator("smo", "translation"), T[:30], pts)
    assert all("no_features" in e.flags for e in out)  # the estimator flags it too, value held
    assert tr.state.flags == ("tracking_lost", "too_few_points")


@pytest.mark.parametrize("tracker,kw,model,message", [
    ("tip", {}, "rigid", "tracker 'tip' cannot support the rigid model (it supports: translation, rotation)"),
    ("marks", {"n_points": 1}, "rigid", "model 'rigid' needs at least 2 points, tracker 'marks' gives 1"),
    ("marks", {"n_points": 2}, "affine", "model 'affine' needs at least 3 points, tracker 'marks' gives 2"),
    ("texture", {"warp": "similarity"}, "affine", "tracker 'texture' cannot support the affine model"),
    ("texture", {"warp": "translation"}, "rotation", "tracker 'texture' cannot support the rotation model"),
    ("texture", {"points": 1}, "rigid", "model 'rigid' needs at least 2 points, tracker 'texture' gives 1"),
])
def test_unsupported_model_is_a_clear_error(tracker, kw, model, message):
    with pytest.raises(UnsupportedModel) as err:
        make_tracker(tracker, model=model, **kw)
    assert message in str(err.value)
    assert isinstance(err.value, ValueError)  # the CLI's bad-input path (exit 2)


def test_supported_models():
    assert make_tracker("texture", model="affine").supported_models() == ("translation", "rotation", "rigid", "affine")
    assert make_tracker("texture").supported_models() == ("translation", "rotation", "rigid")
    assert make_tracker("marks", n_points=3).supported_models() == ("translation", "rotation", "rigid", "affine")
    assert make_tracker("tip").supported_models() == ("translation", "rotation")


def test_auto_refuses_a_model_the_scene_cannot_support():
    frames, _, _ = tip_frames("x", T[:3])
    tr = make_tracker("auto", model="rigid")
    with pytest.raises(UnsupportedModel, match="auto chose tip .* cannot support the rigid model"):
        tr.extract(frames[0])


def test_tip_leaving_the_frame_is_lost_then_reacquired():
    frames, _, _ = tip_frames("x", T)
    tr = make_tracker("tip")
    tr.extract(frames[0])
    blank = np.full_like(frames[0], 200)
    seq = [frames[1], frames[2], blank, blank, frames[5], frames[6], frames[7]]
    got = [(tr.extract(img), tr.state) for img in seq]
    assert [s.status for _, s in got] == [LOCKED, LOCKED, LOST, LOST, REACQUIRED, LOCKED, LOCKED]
    assert np.isnan(got[2][0]).all() and np.isnan(got[3][0]).all()  # NaN, never zeros
    assert got[2][1].reason and got[2][1].flags == ("tracking_lost",)
    assert got[4][1].flags == ("tracking_reacquired",)


def test_texture_lost_when_the_view_goes_dark_then_reacquired():
    frames = texture_frames("camera", {"b1": 12.0}, Look(width=320, height=240, blank=(20, 26)), T[:40])
    tr = make_tracker("texture", model="translation")
    states, pts = [], []
    for img in frames:
        pts.append(tr.extract(img))
        states.append(tr.state)
    assert all(s.status == LOCKED for s in states[:20])
    assert all(s.status in (LOST, TOO_FEW_POINTS) for s in states[20:26])
    assert all(np.isnan(p).all() for p in pts[20:26])
    assert "needed" in states[20].reason
    assert states[26].status == REACQUIRED and all(s.status == LOCKED for s in states[27:])
    assert states[10].inliers >= 50 and states[10].inliers + states[10].outliers <= 150


def test_texture_follows_a_jump_past_the_full_resolution_reach():
    # 0.4 s -> 1.9 s between two frames: a 30 px jump the constant-velocity prediction misses,
    # then a prediction 28 px too far; the fine level alone loses it, the pyramid fallback does not
    t = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 1.9, 2.0, 2.1])
    theta = {"b1": 20.0, "b2": -7.0}
    frames = texture_frames("camera", theta, Look(width=320, height=240), t)
    for levels in (2, 0):
        tr = make_tracker("texture", model="translation", levels=levels)
        pts, states = [], []
        for img in frames:
            pts.append(tr.extract(img))
            states.append(tr.state.status)
        true = np.array([pts[0] + a[:2, 2] for a in plane_warps(theta, t)])
        if levels:
            assert states == [LOCKED] * len(t)
            assert np.abs(np.array(pts) - true).max() < 0.1
        else:
            assert np.isnan(pts[5]).all() and states[5] != LOCKED
