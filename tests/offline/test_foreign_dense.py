"""`rig analyze LOG --features dense` on foreign logs (a ROS 2 bag of raw frames written with the
mcap libraries): a real image under known rigid motion must come out within 2 % RMSE of its
peak, and a grating moving along its stripes must exit 3 with the tracking loss said."""
from __future__ import annotations

import numpy as np
import pytest
from tests.helpers import known_motion as km
from tests.helpers.foreign_scenes import T, analyze, theta_for, worst, write_ros2

pytestmark = pytest.mark.slow


def test_dense_on_a_foreign_log_gives_the_right_motion(tmp_path, capsys):
    theta = theta_for("rigid", 320)
    frames = km.texture_frames("brick", theta, km.Look(width=320, height=240), T)
    path = tmp_path / "brick.mcap"
    write_ros2(path, frames)
    t, est, printed = analyze(path, tmp_path, capsys, "rigid", (320, 240), "--features", "dense")
    assert "tracking lost" not in printed, printed
    assert worst("rigid", theta, t, est) <= 2.0


def test_dense_on_a_grating_along_its_stripes_exits_3(tmp_path, capsys):
    rng = np.random.default_rng(0)
    stripes = np.tile(120 + 60 * np.sin(2 * np.pi * np.arange(320) / 16.0), (240, 1))
    frames = [np.clip(stripes + rng.normal(0, 2, stripes.shape), 0, 255).astype(np.uint8) for _ in T]
    path = tmp_path / "grating.mcap"
    write_ros2(path, frames)
    _, _, printed = analyze(path, tmp_path, capsys, "translation", (320, 240), "--features", "dense", expect=3)
    assert "does not fix the translation warp" in printed or "tracking lost" in printed, printed
