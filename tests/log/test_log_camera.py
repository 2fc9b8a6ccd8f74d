"""The camera a log carries (/camera/calibration, /tf) images the sample plane exactly as rig's
calibration does. The messages are read back with the mcap library and decoded from the file's own
schemas (mcap-protobuf), and the projection is plain pinhole math written here, with scipy's
quaternion: nothing of rig's calibration code is in the check. Pixels are Foxglove's: y down,
(0, 0) at the top-left corner of the top-left pixel, i.e. OpenCV's pixel centres + 0.5."""
from __future__ import annotations

import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from rig.core.calibration import Calibration
from rig.core.pinhole import WORKING_DISTANCE, pinhole_view
from rig.log.writer import Recorder

W, H = 320, 240
CENTRE = ((W - 1) / 2, (H - 1) / 2)
OFFSET = 1_700_000_000.25

rng = np.random.default_rng(7)
SHEARED = Calibration(np.array([[2.1e6, 0.3e6, -40.0], [-0.2e6, 1.7e6, 25.0]]), CENTRE)  # a measured-like fit
CALIBRATIONS = {
    "straight": Calibration.from_view(2e6, (50e-6, 50e-6), principal_point=CENTRE),
    "turned": Calibration.from_view(5e5, (-1e-3, 2e-3), rotation=2.5, principal_point=(100.0, 80.0)),
    "half-turn": Calibration.from_view(2e6, (0.0, 0.0), rotation=math.pi, principal_point=CENTRE),
    "mirrored": Calibration.from_view(3e6, (10e-6, -20e-6), rotation=-0.7, mirror=True, principal_point=CENTRE),
    "mirrored-square": Calibration.from_view(2e6, (0.0, 0.0), rotation=math.pi / 2, mirror=True,
                                             principal_point=CENTRE),
    "sheared": SHEARED,
    "sheared-mirrored": Calibration(SHEARED.matrix * [[1], [-1]], CENTRE),
}


def _logged_camera(path, calibration: Calibration, distance: float, t: float = 1.5):
    with Recorder(path, time_offset=OFFSET) as rec:
        rec.camera(t, pinhole_view(calibration, distance), W, H)
    with open(path, "rb") as f:
        decoded = {channel.topic: (message, proto) for _, channel, message, proto
                   in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()}
    return decoded["/camera/calibration"], decoded["/tf"]


def _stage_points(calibration: Calibration) -> np.ndarray:
    """Stage (x, y) m whose images span the frame and beyond: inverted from the corners' pixels."""
    pixels = rng.uniform([-0.5 * W, -0.5 * H], [1.5 * W, 1.5 * H], (200, 2))
    image_plane = np.stack([pixels[:, 0] - calibration.principal_point[0],
                            calibration.principal_point[1] - pixels[:, 1]], axis=1)
    return (image_plane - calibration.matrix[:, 2]) @ np.linalg.inv(calibration.linear).T


def _project(camera, transform, stage_xy: np.ndarray, *, skew: bool = True) -> np.ndarray:
    """Stage points on z = 0 through the /tf pose and the written K; skew=False reads K as
    Foxglove's camera model does (fx, fy, cx, cy only)."""
    k = np.reshape(camera.K, (3, 3)).copy()
    if not skew:
        k[0, 1] = 0.0
    q = transform.rotation
    camera_in_stage = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()  # child (camera) axes in the parent
    origin = np.array([transform.translation.x, transform.translation.y, transform.translation.z])
    stage = np.column_stack([stage_xy, np.zeros(len(stage_xy))])
    in_camera = (stage - origin) @ camera_in_stage  # R^T (p - t), row by row
    assert np.all(in_camera[:, 2] > 0)  # in front of the camera
    homogeneous = in_camera @ k.T
    return homogeneous[:, :2] / homogeneous[:, 2:]


@pytest.mark.parametrize("name", CALIBRATIONS)
@pytest.mark.parametrize("distance", [WORKING_DISTANCE, 0.5])
def test_the_logged_camera_images_the_sample_plane_as_the_calibration_does(tmp_path, name, distance):
    calibration = CALIBRATIONS[name]
    (c_message, camera), (t_message, transforms) = _logged_camera(tmp_path / "cam.mcap", calibration, distance)
    [transform] = transforms.transforms
    stage_xy = _stage_points(calibration)
    # rig's own mapping, by its documented convention: image plane y up, pixel (col, row) = (cx + x, cy - y)
    a, b = calibration.matrix[:, :2], calibration.matrix[:, 2]
    image_plane = stage_xy @ a.T + b
    want = np.stack([calibration.principal_point[0] + image_plane[:, 0],
                     calibration.principal_point[1] - image_plane[:, 1]], axis=1) + 0.5
    error = np.abs(_project(camera, transform, stage_xy) - want).max()
    assert error < 1e-6, f"{name}: {error:.2e} px"
    if "sheared" not in name:  # no shear, no skew: Foxglove's skew-less reading of K is exact as well
        assert abs(camera.K[1]) < 1e-9 * camera.K[0]
        assert np.abs(_project(camera, transform, stage_xy, skew=False) - want).max() < 1e-6
    # the camera looks straight at the plane from the working distance, on the stage's z axis
    assert abs(abs(transform.translation.z) - distance) < 1e-15 and camera.K[0] > 0 and camera.K[4] > 0
    axis = Rotation.from_quat([transform.rotation.x, transform.rotation.y, transform.rotation.z,
                               transform.rotation.w]).as_matrix()[:, 2]
    assert np.allclose(axis, [0, 0, -np.sign(transform.translation.z)], atol=1e-12)
    # the rest of the contract: one frame for images and camera, plumb_bob without distortion
    assert (camera.frame_id, camera.width, camera.height) == ("camera", W, H)
    assert (transform.parent_frame_id, transform.child_frame_id) == ("stage", camera.frame_id)
    assert camera.distortion_model == "plumb_bob" and list(camera.D) == [0.0] * 5
    assert list(camera.R) == list(np.eye(3).ravel())
    assert list(camera.P) == list(np.hstack([np.reshape(camera.K, (3, 3)), np.zeros((3, 1))]).ravel())
    log_ns = round(1.5e9) + round(OFFSET * 1e9)
    for message, stamp in ((c_message, camera.timestamp), (t_message, transform.timestamp)):
        assert message.log_time == message.publish_time == stamp.ToNanoseconds() == log_ns


def test_rig_image_y_up_is_foxglove_rows_down(tmp_path):
    """The plain case by hand: no rotation, a stage step +y moves the mark up the screen (fewer rows)."""
    calibration = CALIBRATIONS["straight"]
    (_, camera), (_, transforms) = _logged_camera(tmp_path / "cam.mcap", calibration, WORKING_DISTANCE)
    [transform] = transforms.transforms
    look = np.array([[50e-6, 50e-6], [60e-6, 50e-6], [50e-6, 60e-6]])
    (u0, v0), (u1, v1), (u2, v2) = _project(camera, transform, look)
    assert (u0, v0) == pytest.approx((CENTRE[0] + 0.5, CENTRE[1] + 0.5), abs=1e-9)  # centre of the frame
    assert (u1 - u0, v1 - v0) == pytest.approx((20.0, 0.0), abs=1e-9)  # +x: right
    assert (u2 - u0, v2 - v0) == pytest.approx((0.0, -20.0), abs=1e-9)  # +y: up
    # camera above the stage (z up) looking down: its image rows run along stage -y
    assert transform.translation.z == pytest.approx(WORKING_DISTANCE)


def test_a_singular_calibration_or_a_bad_distance_is_refused():
    flat = Calibration(np.array([[1e6, 2e6, 0.0], [2e6, 4e6, 0.0]]), CENTRE)
    with pytest.raises(ValueError, match="singular"):
        pinhole_view(flat)
    for distance in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="working distance"):
            pinhole_view(CALIBRATIONS["straight"], distance)


def _played_camera(path) -> list[tuple[str, int, bytes]]:
    from rig.live.play import streams
    from rig.log.reader import LogReader

    with LogReader(path) as reader:
        return [(topic, log_ns, data) for _, log_ns, topic, data, _ in streams(reader, None)
                if topic in ("/camera/calibration", "/tf")]


def test_a_replay_sends_the_logged_camera_and_derives_one_for_older_logs(tmp_path, make_frame):
    from rig.log.writer import camera_messages

    calibration = CALIBRATIONS["turned"]
    old, new = tmp_path / "old.mcap", tmp_path / "new.mcap"
    for path in (old, new):
        with Recorder(path, time_offset=OFFSET) as rec:
            rec.metadata("calibration", calibration.as_dict())
            rec.metadata("capture", {"width": W, "height": H, "working_distance_m": 0.05})
            if path == new:
                rec.camera(0.25, pinhole_view(calibration, 0.05), W, H)
            for seq in range(3):
                rec.image(make_frame(seq, t=0.5 + seq / 30, width=W, height=H))
    first_ns = round(0.5e9) + round(OFFSET * 1e9)
    derived = camera_messages(pinhole_view(calibration, 0.05), W, H, first_ns)
    assert _played_camera(old) == [("/camera/calibration", first_ns, derived[0]), ("/tf", first_ns, derived[1])]
    logged_ns = round(0.25e9) + round(OFFSET * 1e9)
    logged = camera_messages(pinhole_view(calibration, 0.05), W, H, logged_ns)
    assert _played_camera(new) == [("/camera/calibration", logged_ns, logged[0]), ("/tf", logged_ns, logged[1])]
