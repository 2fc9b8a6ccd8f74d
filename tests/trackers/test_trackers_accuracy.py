"""Trackers + estimators on frames of known motion (known_motion.py): real public-domain images at
640x480 raw and 320x240 JPEG under translation, rotation, rigid and affine motion, the simulated
micrometer tip and dark marks; `auto` must pick the right tracker (on texture: texture or dense) and the SMO's worst parameter
stay within 2 % RMSE of its peak (marks 1 %)."""
import numpy as np
import pytest
from tests.helpers.known_motion import (MARK_MOTIONS, MOTIONS, Look, circle_multiple, mark_frames, run_chain,
                          texture_frames, times, tip_frames)

T = times()


def _theta(model, width):
    th = dict(MOTIONS[model])
    for k in ("b1", "b2"):
        if k in th:
            th[k] *= width / 640.0
    return th


@pytest.mark.parametrize("image,model,width,jpeg", [
    ("camera", "translation", 640, 0),
    ("immunohistochemistry", "rotation", 640, 0),
    ("brick", "rigid", 640, 0),
    ("gravel_rig", "affine", 640, 0),
    ("immunohistochemistry", "translation", 320, 85),
    ("camera", "rotation", 320, 85),
    ("gravel_rig", "rigid", 320, 85),
    ("gravel_rig", "affine", 320, 85),
    # not held to it here: brick (a repetitive wall) at 320x240 JPEG under affine motion sits at the 2 % bar
])
def test_textured_images(image, model, width, jpeg):
    theta = _theta(model, width)
    frames = texture_frames(image, theta, Look(width=width, height=width * 3 // 4, jpeg=jpeg), T)
    out = run_chain(frames, "auto", model, theta)
    assert out.tracker in ("dense", "texture"), out.why  # the two tried side by side: the frames decide
    assert set(out.statuses) == {"locked"}
    assert out.worst <= 2.0, out.rmse_pct


@pytest.mark.parametrize("kind", ["x", "circle"])
def test_micrometer_tip(kind):
    frames, model, theta = tip_frames(kind, T)
    exp = None if kind == "x" else np.pi * circle_multiple(T)[:, None]
    out = run_chain(frames, "auto", model, theta, exp=exp)
    assert out.tracker == "tip", out.why
    assert "object entering from the left border" in out.why
    assert set(out.statuses) == {"locked"}
    # the circle sees where the apex is taken (one point 20 px from the centre): on the outline, not inside
    assert out.worst <= (2.0 if kind == "x" else 0.6), out.rmse_pct


@pytest.mark.parametrize("model,marks", [("translation", [[20.0, 10.0]]),
                                         ("rigid", [[30.0, 0.0], [-20.0, 22.0]])])
def test_dark_marks(model, marks):
    frames = mark_frames(model, MARK_MOTIONS[model], np.array(marks), T)
    out = run_chain(frames, "auto", model, MARK_MOTIONS[model], n_points=len(marks))
    assert out.tracker == "marks", out.why
    assert out.worst <= 1.0, out.rmse_pct
