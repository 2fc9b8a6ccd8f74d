"""Foreign logs of real scenes with known motion, written with the mcap libraries: public-domain
images (scikit-image's sample data and the rig's own gravel sample) under translation, rotation,
rigid and affine motion as a ROS 2 bag of raw 640x480 mono8 frames and a Foxglove file of 320x240
JPEG frames, the simulated micrometer tip, and dark discs. `rig analyze` with the default tracker
(auto) must pick the right tracker and keep the worst parameter within 2 % RMSE of its peak (the
discs within 1 %); the frames come from tests/helpers/known_motion.py."""
from __future__ import annotations

import numpy as np
import pytest

from rig.cli.main import main
from tests.helpers import known_motion as km
from tests.helpers.foreign_scenes import T, analyze, theta_for, worst, write_foxglove_jpeg, write_ros2


@pytest.mark.parametrize("image,model,form", [
    ("camera", "translation", "ros2_raw_640"),
    ("immunohistochemistry", "rotation", "ros2_raw_640"),
    ("brick", "rigid", "ros2_raw_640"),
    ("gravel_rig", "affine", "ros2_raw_640"),
    ("immunohistochemistry", "translation", "foxglove_jpeg_320"),
    ("camera", "rotation", "foxglove_jpeg_320"),
    ("gravel_rig", "rigid", "foxglove_jpeg_320"),
    ("gravel_rig", "affine", "foxglove_jpeg_320"),
])
def test_textured_foreign_logs_within_two_percent(image, model, form, tmp_path, capsys):
    width = 640 if form.endswith("640") else 320
    theta = theta_for(model, width)
    frames = km.texture_frames(image, theta, km.Look(width=width, height=width * 3 // 4), T)
    path = tmp_path / f"{form}.mcap"
    (write_ros2 if form.startswith("ros2") else write_foxglove_jpeg)(path, frames)
    t, est, printed = analyze(path, tmp_path, capsys, model, (width, width * 3 // 4))
    assert "tracker auto chose dense" in printed or "tracker auto chose texture" in printed, printed  # by the trial
    assert "tracking lost" not in printed, printed
    assert worst(model, theta, t, est) <= 2.0


@pytest.mark.parametrize("kind", ["x", "circle"])
def test_tip_foreign_log_within_two_percent(kind, tmp_path, capsys):
    frames, model, theta = km.tip_frames(kind, T)
    path = tmp_path / "tip.mcap"
    write_ros2(path, frames)
    t, est, printed = analyze(path, tmp_path, capsys, model, (320, 240))
    assert "tracker auto chose tip" in printed, printed
    exp = None if kind == "x" else np.pi * km.circle_multiple(t)[:, None]
    assert worst(model, theta, t, est, exp) <= 2.0


@pytest.mark.parametrize("model,marks", [("translation", [[20.0, 10.0]]),
                                         ("rigid", [[30.0, 0.0], [-20.0, 22.0]])])
def test_dark_disc_foreign_log_within_one_percent(model, marks, tmp_path, capsys):
    frames = km.mark_frames(model, km.MARK_MOTIONS[model], np.array(marks), T)
    path = tmp_path / "discs.mcap"
    write_foxglove_jpeg(path, frames, quality=95)
    t, est, printed = analyze(path, tmp_path, capsys, model, (320, 240), "--markers", str(len(marks)))
    assert "tracker auto chose marks" in printed, printed
    assert worst(model, km.MARK_MOTIONS[model], t, est) <= 1.0


def test_lost_tracking_is_said_not_hidden(tmp_path, capsys):
    """A lens cap over part of the run: the table comes with a note saying how much was lost."""
    theta = theta_for("translation", 320)
    frames = km.texture_frames("camera", theta, km.Look(width=320, height=240, blank=(60, 75)), T)
    path = tmp_path / "capped.mcap"
    write_ros2(path, frames)
    _, _, printed = analyze(path, tmp_path, capsys, "translation", (320, 240), expect=3)  # not trustworthy
    assert "note: tracking lost on" in printed, printed
    assert "verdict: NOT trustworthy" in printed and "no lock" in printed, printed


def test_a_model_the_track_cannot_support_exits_2(tmp_path, capsys):
    frames, _, _ = km.tip_frames("x", T[:20])
    path = tmp_path / "tip.mcap"
    write_ros2(path, frames)
    capsys.readouterr()
    code = main(["analyze", str(path), "--scale", "1e6", "--center", "159.5,119.5", "--model", "rigid"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "cannot support the rigid model" in err[0], err


def test_features_and_tracker_settings_from_the_command_line(tmp_path, capsys):
    frames, _, _ = km.tip_frames("x", T[:30])
    path = tmp_path / "tip.mcap"
    write_ros2(path, frames)
    base = ["analyze", str(path), "--scale", "1e6", "--center", "159.5,119.5", "--quiet"]
    capsys.readouterr()
    assert main([*base, "--features", "tip", "--set", "template=12"]) == 0
    assert main([*base, "--features", "tip", "--set", "threshold=100"]) == 2
    err = capsys.readouterr().err
    assert "unknown setting 'threshold' for tip (known: template" in err, err
    assert main([*base, "--set", "bogus=1"]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and "M" in err and "template" in err, err
    assert main([*base, "--features", "nonesuch"]) == 2
    assert "unknown tracker 'nonesuch' (known: marks, tip, texture, dense, auto)" in capsys.readouterr().err
