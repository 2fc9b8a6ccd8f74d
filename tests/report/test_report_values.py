"""The report's pieces on known inputs: metadata values as people read them, the following error of
a stage that lags by a known time, segments' velocities, and when a track is drawn over time."""
import datetime as dt

import numpy as np
import pytest

from rig.offline.report_data import moving_axes, segment_rows, stage_following
from rig.offline.report_values import human
from rig.report.plots import along_a_line


def test_metadata_values_in_um_dates_and_rounded():
    assert human("start_m", [5.99999999999995e-05, 5e-05, 5e-05, 0.0]) == "[60.0, 50.0, 50.0] um, yaw 0.0 rad"
    assert human("markers_m", [[1e-05, -2.0000000000000003e-05]]) == "[[10.0, -20.0]] um"
    assert human("max_velocity_m_s", [0.001, 0.001]) == "[1000.0, 1000.0] um/s"  # PI's describe()
    assert human("max_acceleration_m_s2", 0.5) == "500000.0 um/s^2"
    assert human("matrix", [[2e6, 0.0, -64.0], [0.0, 2e6, -99.99999999999999]]) == [[2e6, 0.0, -64.0],
                                                                                     [0.0, 2e6, -100.0]]
    assert human("segments", [["stop", 5.0120000000000005, 7.0120000000000005]]) == [["stop", 5.012, 7.012]]
    epoch = 1797931103.2497718
    local = dt.datetime.fromtimestamp(epoch).astimezone().isoformat(timespec="milliseconds")
    assert human("wall_at_origin", epoch) == local  # not 1797930000.0, a Unix time rounded to 6 digits
    assert human("time_offset_ns", 1797931103249771776) == local
    assert human("stats", {"longest_interval_s": 0.03333333400000171, "frames": 373, "ok": True}) == {
        "longest_interval_s": 0.0333333, "frames": 373, "ok": True}
    assert human("origin_s", 0.0) == 0.0 and human("name", "x_m") == "x_m" and human("flag_m", True) is True


def _columns(t: np.ndarray, x: np.ndarray, **extra) -> dict:
    zeros = np.zeros_like(t)
    return {"t_s": t, "x_m": x, "y_m": zeros + 5e-5, "z_m": zeros + 5e-5, "yaw_rad": zeros, **extra}


def test_following_error_of_a_stage_lagging_its_setpoints():
    speed, lag = 6e-6, 0.005  # m/s, s: a ramp followed 5 ms late is 30 nm behind
    t_cmd = np.arange(0.0, 4.0, 0.01)
    t_act = np.arange(-0.5, 4.5, 0.0037)
    commands = _columns(t_cmd, speed * t_cmd)
    actual = _columns(t_act, speed * (t_act - lag))
    axes = moving_axes(commands)
    assert axes == (0,)  # x only: y and z hold, yaw stays
    stage = stage_following(commands, actual, axes)
    (x,) = stage.axes
    assert x.axis == "x" and stage.commands == t_cmd.size and stage.readings == t_act.size
    assert x.error.size == int(np.sum((t_act >= 0.0) & (t_act <= t_cmd[-1])))  # only inside the setpoints' span
    np.testing.assert_allclose(x.error, -speed * lag, rtol=1e-9)
    assert x.rms == pytest.approx(speed * lag) and x.max_abs == pytest.approx(speed * lag)
    assert stage_following(commands, _columns(np.empty(0), np.empty(0)), axes) is None


def test_segments_get_the_velocities_of_their_setpoints():
    t = np.arange(0.0, 3.0, 0.01)
    v = np.where(t < 1.0, 0.0, 6e-6)
    names = np.where(t < 1.0, "hold", "forward").astype(object)
    names[(t >= 1.0) & (t < 1.003)] = "ramp"
    columns = {"t_s": t, "segment": names, "vx_m_s": v, "vy_m_s": 0 * t, "vz_m_s": 0 * t, "yaw_rate_rad_s": 0 * t}
    hold, ramp, forward = segment_rows([["hold", 0.0, 1.0], ["ramp", 1.0, 1.003], ["forward", 1.003, 3.0]], columns)
    assert (hold.setpoints, hold.speed) == (100, (0.0, 0.0))
    assert ramp.setpoints == 1 and ramp.speed is None  # one setpoint cannot tell a ramp's velocity
    assert forward.speed == pytest.approx((6e-6, 6e-6)) and forward.first[0] == forward.last[0] == 6e-6


def test_a_track_along_one_axis_is_drawn_over_time():
    t = np.linspace(0, 2 * np.pi, 200)
    line = np.stack([20 * t, np.full_like(t, 3.0)], axis=-1)[:, None, :]
    circle = np.stack([10 * np.cos(t), 10 * np.sin(t)], axis=-1)[:, None, :]
    still = np.zeros((50, 2, 2))
    assert along_a_line(line) and along_a_line(still) and not along_a_line(circle)
