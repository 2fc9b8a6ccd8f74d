"""The simulated rig: the stage lags its setpoint like a first-order servo, the camera images the
marks where the calibration says, and a virtual clock makes it deterministic."""
import math

import numpy as np
import pytest

from drivers.clock import VirtualClock
from drivers.interfaces import Camera, Stage
from drivers.sim.camera import SimCamera, SimCameraSettings
from drivers.sim.stage import SimStage
from rig.core.calibration import Calibration
from rig.run.profiles import constant, ramp
from rig.core.units import um, um_s


def _stage():
    clock = VirtualClock()
    stage = SimStage(clock, seed=1)
    stage.connect()
    return clock, stage


def test_sim_stage_follows_a_ramp_with_servo_lag():
    clock, stage = _stage()
    assert isinstance(stage, Stage)
    stage.move_to(um(20, 50, 50))
    assert np.allclose(stage.true_pose()[:3], um(20, 50, 50), atol=1e-9)
    v = um_s(6, 0, 0)
    profile = ramp((0,), v, accel=1e-3) + constant(v, 2.0)
    traj = profile.from_start(um(20, 50, 50))
    stage.poll()  # drain the move's samples
    t0 = clock.now() + 0.1
    stage.start(traj, t0)
    clock.sleep_until(t0 + 1.5)
    samples = stage.poll()
    assert len(samples) == pytest.approx(160, abs=2)  # 100 Hz feedback
    dt = 1.0 / stage.settings.servo_rate
    alpha = 1.0 - math.exp(-dt / stage.settings.servo_lag)
    # in steady state the discretised first-order servo trails a ramp by v * dt * (1/alpha - 1) (~ v * tau)
    expected = traj.position(np.array([1.5]))[0, 0] - 6e-6 * dt * (1.0 / alpha - 1.0)
    assert stage.true_pose()[0] == pytest.approx(expected, abs=2e-10)
    noise = np.std([s.pose[1] for s in samples])
    assert 0.5e-9 < noise < 4e-9  # position noise setting is 2 nm
    stage.stop()
    frozen = stage.true_pose()[0]
    clock.sleep_until(clock.now() + 0.5)
    assert stage.true_pose()[0] == pytest.approx(frozen, abs=1e-10)
    assert stage.commands == ["move_to", "start"]


def test_sim_camera_images_marks_through_the_calibration():
    clock, stage = _stage()
    cal = Calibration.from_view(2e6, um(50, 50), principal_point=(159.5, 119.5))
    markers = np.array([[0.0, 0.0], [10e-6, 0.0]])
    cam = SimCamera(clock, stage.true_pose, cal.matrix, cal.principal_point, markers,
                    SimCameraSettings(noise_sigma=0.0), seed=0)
    assert isinstance(cam, Camera)
    stage.move_to(um(60, 45, 50))
    frame = cam.grab()
    img = frame.image.astype(float)
    # mark 0 at stage (60, 45) um -> image plane (20, -10) px -> pixel (179.5, 129.5): y up, rows down
    for (col, row) in [(179.5, 129.5), (199.5, 129.5)]:
        c, r = int(round(col)), int(round(row))
        patch = 255 - img[r - 10:r + 11, c - 10:c + 11]
        yy, xx = np.mgrid[r - 10:r + 11, c - 10:c + 11]
        bg = np.median(255 - img)
        w = np.clip(patch - bg, 0, None)
        assert (w * xx).sum() / w.sum() == pytest.approx(col, abs=0.05)
        assert (w * yy).sum() / w.sum() == pytest.approx(row, abs=0.05)


def test_sim_camera_drops_frames_and_counts_them():
    clock, stage = _stage()
    cal = Calibration.from_view(2e6, um(50, 50), principal_point=(159.5, 119.5))
    cam = SimCamera(clock, stage.true_pose, cal.matrix, cal.principal_point, np.zeros((1, 2)),
                    SimCameraSettings(drop_probability=0.2), seed=3)
    seqs = [cam.grab().seq for _ in range(200)]
    gaps = sum(b - a - 1 for a, b in zip(seqs, seqs[1:]))
    assert 20 < gaps < 80
    assert all(b > a for a, b in zip(seqs, seqs[1:]))


def test_virtual_runs_are_deterministic():
    def run():
        clock, stage = _stage()
        cal = Calibration.from_view(2e6, um(50, 50), principal_point=(159.5, 119.5))
        cam = SimCamera(clock, stage.true_pose, cal.matrix, cal.principal_point, np.zeros((1, 2)), seed=5)
        return [cam.grab().image.copy() for _ in range(5)]
    a, b = run(), run()
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
