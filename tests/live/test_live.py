"""The live view seen from outside: a real WebSocket client speaking the Foxglove protocol
subscribes to every channel of `rig run --live` and `rig play --live` and decodes what comes while
they run; a client that never reads costs the log nothing; bad --live input exits 2 at once."""
from __future__ import annotations

import json
import socket

import numpy as np
import pytest
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from tests.helpers.foxglove_ws_client import FoxgloveClient
from tests.helpers.live_rig import Rig, write_protocol
from rig.cli.main import main
from rig.log.reader import LogReader

TOPICS = {"/camera/image", "/camera/calibration", "/tf", "/camera/annotations", "/features", "/estimate", "/expected",
          "/stage/command", "/stage/actual", "/events", "/rig/quality"}


@pytest.fixture
def rigs():
    started: list[Rig] = []

    def start(*args: str) -> Rig:
        started.append(Rig(*args))
        return started[-1]

    yield start
    for rig in started:
        rig.kill()


def _watch(rig: Rig, width: int, height: int) -> dict[str, list]:
    """Subscribe to everything and decode until enough of each kind came in while rig was running."""
    client = FoxgloveClient(rig.url())
    try:
        channels = client.advertised(TOPICS)
        assert channels["/camera/image"]["schemaName"] == "foxglove.RawImage"
        assert channels["/estimate"]["schemaName"] == "rig.Estimate"
        client.subscribe()
        seen: dict[str, list] = {topic: [] for topic in TOPICS}
        for topic, log_ns, data in client.messages(timeout=20.0):
            if not rig.running():
                break  # only what arrived while the run or replay was going counts
            if topic == "/camera/image":
                image = RawImage.FromString(data)
                assert (image.width, image.height, image.encoding) == (width, height, "mono8")
                pixels = np.frombuffer(image.data, np.uint8).reshape(image.height, image.step)
                assert pixels.max() > pixels.min()  # the marks are there
                assert image.frame_id == "camera"
                seen[topic].append(image.timestamp.ToNanoseconds())
            elif topic == "/camera/calibration":
                seen[topic].append(CameraCalibration.FromString(data))
            elif topic == "/tf":
                seen[topic].append(FrameTransforms.FromString(data))
            elif topic == "/camera/annotations":
                seen[topic].append(ImageAnnotations.FromString(data))
            elif topic != "/events":
                seen[topic].append(json.loads(data))
            if len(seen["/camera/image"]) >= 5 and len(seen["/estimate"]) >= 20 and seen["/rig/quality"] \
                    and seen["/camera/annotations"] and seen["/stage/command"] and seen["/camera/calibration"] \
                    and seen["/tf"]:
                break
    finally:
        client.close()
    return seen


def _check_seen(seen: dict[str, list]) -> None:
    assert len(seen["/camera/image"]) >= 5, {k: len(v) for k, v in seen.items()}
    assert len(seen["/estimate"]) >= 20
    estimate = seen["/estimate"][-1]
    assert set(estimate["params"]) == {"b1", "b2"} and estimate["model"] == "translation"
    assert seen["/stage/command"] and len(seen["/stage/command"][-1]["position"]) == 4
    quality = seen["/rig/quality"][-1]
    assert quality["frames"] > 0 and set(quality["rmse"]) == {"b1", "b2"} and quality["tracking"] == "ok"
    overlay = seen["/camera/annotations"][-1]
    assert len(overlay.circles) >= 2  # the tracked mark and where the command says it is
    stamp = overlay.circles[0].timestamp.ToNanoseconds()
    assert stamp in seen["/camera/image"] or stamp > seen["/camera/image"][0]  # paired with a frame by time
    # the camera, sent at the start, reaches a client that subscribed later (the server keeps it)
    calibration, [transform] = seen["/camera/calibration"][-1], seen["/tf"][-1].transforms
    assert (calibration.frame_id, calibration.width, calibration.height) == ("camera", 320, 240)
    assert calibration.distortion_model == "plumb_bob" and list(calibration.D) == [0.0] * 5
    assert calibration.K[0] == calibration.K[4] == 2.0e6 * 0.02  # the live protocol's scale x working distance
    assert (transform.parent_frame_id, transform.child_frame_id) == ("stage", "camera")
    assert calibration.timestamp.ToNanoseconds() <= min(seen["/camera/image"])


def test_a_client_watches_a_run_as_it_goes(tmp_path, rigs):
    protocol = write_protocol(tmp_path, cruise=3.0)
    out = tmp_path / "run.mcap"
    rig = rigs("run", str(protocol), "--realtime", "--live", "127.0.0.1:0", "--out", str(out))
    seen = _watch(rig, 320, 240)
    assert rig.finished_in_time(), "".join(rig.err)
    _check_seen(seen)
    with LogReader(out) as reader:
        assert reader.complete


def test_a_client_watches_a_replay(tmp_path, rigs):
    log = tmp_path / "played.mcap"
    assert main(["run", str(write_protocol(tmp_path, cruise=3.0)), "--out", str(log)]) == 0
    rig = rigs("play", str(log), "--speed", "1", "--live", "127.0.0.1:0")
    seen = _watch(rig, 320, 240)
    assert rig.finish() == 0, "".join(rig.err)
    _check_seen(seen)
    with LogReader(log) as reader:
        first = next(reader.frames())
    # the replay keeps the log's times: the frames carry their logged stamps
    assert min(seen["/camera/image"]) >= round(first.t * 1e9)


def _frames(log) -> tuple[int, list[int], int]:
    with LogReader(log) as reader:
        counts = {t["topic"]: t["count"] for t in reader.summary()["topics"]}
        seqs = [seq for _, payload in reader.messages("/estimate") for seq in [payload["seq"]]]
        after_end = reader.metadata().get("capture_path", {}).get("after_end", 1)  # virtual clock: the last frame
    return counts["/camera/image"] - after_end, seqs, counts["/estimate"]  # images the run estimated


def test_a_client_that_never_reads_costs_the_log_nothing(tmp_path, rigs):
    protocol = write_protocol(tmp_path, width=640, height=480, cruise=2.0)
    baseline = tmp_path / "baseline.mcap"
    assert main(["run", str(protocol), "--out", str(baseline)]) == 0  # virtual clock, no live view
    out = tmp_path / "stalled.mcap"
    rig = rigs("run", str(protocol), "--realtime", "--live", "127.0.0.1:0", "--live-fps", "0", "--out", str(out))
    client = FoxgloveClient(rig.url(), max_queue=1)
    try:
        client.advertised(TOPICS)
        client.subscribe()  # ... and never reads again: ~9 MB/s of images pile up against it
        assert rig.finished_in_time(), "".join(rig.err)
        with LogReader(out) as reader:
            summary = reader.summary()
        # nor does the stalled client hold rig at the end (the SDK's stop() waited for it ~45 s): from
        # the log's last message to rig's "log:" line, which comes once the live view has closed
        assert rig.said_at("log:") - (summary["end"] + summary["time_offset"]) < 15.0
    finally:
        client.ws.close_timeout = 0.1
        client.close()
    images, seqs, estimates = _frames(out)
    want, _, _ = _frames(baseline)
    assert images == estimates == len(seqs)
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # no frame lost
    assert abs(images - want) <= 1  # as many as the run without a live view (to the frame at the end)
    assert "(0 dropped)" in "".join(rig.out)


def _one_line_error(capsys, argv, needle):
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_bad_live_addresses_exit_2_before_anything_moves(tmp_path, capsys, opened_stages):
    made = opened_stages
    protocol = str(write_protocol(tmp_path))
    out = tmp_path / "x.mcap"
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    try:
        port = taken.getsockname()[1]
        _one_line_error(capsys, ["run", protocol, "--out", str(out), "--live", str(port)], "in use")
    finally:
        taken.close()
    _one_line_error(capsys, ["run", protocol, "--out", str(out), "--live", "192.0.2.1:8765"], "cannot serve there")
    _one_line_error(capsys, ["run", protocol, "--out", str(out), "--live", "host:port"], "expected [HOST:]PORT")
    _one_line_error(capsys, ["run", protocol, "--out", str(out), "--live", "70000"], "0..65535")
    _one_line_error(capsys, ["run", protocol, "--out", str(out), "--live", "--live-fps", "-1"], "--live-fps")
    assert not out.exists()
    assert all(stage.commands == [] for stage in made)  # --live is checked before the stage is even opened
    _one_line_error(capsys, ["play", str(tmp_path / "nope.mcap"), "--live", "0"], "nope.mcap")
    _one_line_error(capsys, ["play", str(out), "--speed", "0"], "--speed")


def test_parse_address():
    from rig.live.address import parse_address

    assert parse_address(None) == parse_address("") == ("127.0.0.1", 8765)
    assert parse_address("9000") == ("127.0.0.1", 9000)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    with pytest.raises(ValueError):
        parse_address(":9000")


def test_a_foreign_log_plays_as_raw_images(tmp_path, rigs):
    import cv2
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from google.protobuf.timestamp_pb2 import Timestamp
    from mcap_protobuf.writer import Writer

    log = tmp_path / "foreign.mcap"
    with open(log, "wb") as f:
        writer = Writer(f)
        for i in range(90):  # 3 s at 30 fps, PNG frames of a moving dot
            image = np.zeros((120, 160), np.uint8)
            cv2.circle(image, (40 + i, 60), 6, 255, -1)
            ns = 1_700_000_000_000_000_000 + i * 33_333_333
            message = CompressedImage(timestamp=Timestamp(seconds=ns // 10**9, nanos=ns % 10**9), format="png",
                                      data=cv2.imencode(".png", image)[1].tobytes())
            writer.write_message("/cam/compressed", message, log_time=ns, publish_time=ns)
        writer.finish()
    rig = rigs("play", str(log), "--live", "127.0.0.1:0")
    client = FoxgloveClient(rig.url())
    images = []
    try:
        client.advertised({"/camera/image"})
        client.subscribe({"/camera/image"})
        for topic, log_ns, data in client.messages(timeout=20.0):
            image = RawImage.FromString(data)
            assert (image.width, image.height, image.encoding) == (160, 120, "mono8")
            images.append(log_ns)
            if len(images) >= 10:
                break
    finally:
        client.close()
    assert rig.finish() == 0, "".join(rig.err)
    assert len(images) >= 10 and images == sorted(images) and images[0] >= 1_700_000_000_000_000_000


def test_a_client_watches_a_reanalysis_with_its_new_estimates(tmp_path, rigs):
    log = tmp_path / "to_analyse.mcap"
    assert main(["run", str(write_protocol(tmp_path, cruise=3.0)), "--out", str(log)]) == 0
    rig = rigs("analyze", str(log), "--set", "tau_p=0.05", "--live", "127.0.0.1:0", "--quiet")
    seen = _watch(rig, 320, 240)
    assert rig.finish() in (0, 3), "".join(rig.err)  # a short log may be judged untrustworthy: still shown
    assert seen["/camera/image"] and seen["/estimate"]
