"""End to end on the simulated rig: the thesis experiments meet their accuracy bars, analyze
reproduces the online estimates, bad input exits 2 without moving anything, Ctrl-C exits 130
with a readable log."""
import json
import math
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from rig.cli.main import main
from rig.log.reader import LogReader

ROOT = Path(__file__).resolve().parents[2]
PROTOCOLS = ROOT / "protocols"
PX_PER_UM = 2.0  # the NanoCube protocols' camera scale
V_PX = 6.0 * PX_PER_UM  # 6 um/s on screen


@pytest.fixture(scope="module")
def translation_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "translation.mcap"
    assert main(["run", str(PROTOCOLS / "nanocube_translation_x.py"), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def circle_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "circle.mcap"
    assert main(["run", str(PROTOCOLS / "nanocube_circle.py"), "--out", str(out)]) == 0
    return out


def _series(log: Path, topic: str, field: str = "params"):
    with LogReader(log) as r:
        msgs = list(r.messages(topic))
        start = r.metadata()["run"]["profile_start_s"]
    t = np.array([t for t, _ in msgs]) - start
    return t, [m for _, m in msgs]


def _estimates(log: Path):
    t, est = _series(log, "/estimate")
    _, exp = _series(log, "/expected")
    names = list(est[0]["params"])
    e = np.array([[m["params"][n] if m["params"][n] is not None else np.nan for n in names] for m in est])
    x = np.array([[m["params"][n] for n in names] for m in exp])
    return t, names, e, x


def test_translation_x_meets_the_accuracy_bars(translation_log):
    t, names, est, exp = _estimates(translation_log)
    assert names == ["b1", "b2"]
    b1, b2 = est[:, 0], est[:, 1]
    # constant-velocity segments, ignoring 0.5 s after each change: forward 1.006..5.006, back 7.012..11.012
    forward = (t > 1.506) & (t < 5.006)
    back = (t > 7.512) & (t < 11.012)
    cruise = forward | back
    assert np.allclose(exp[forward, 0], V_PX) and np.allclose(exp[back, 0], -V_PX)
    rmse = np.sqrt(np.mean((b1[cruise] - exp[cruise, 0]) ** 2))
    assert rmse < 0.05 * V_PX, f"b1 RMSE {rmse:.3f} px/s"
    bias_y = abs(np.mean(b2[cruise]))
    assert bias_y < 0.02 * V_PX, f"b2 bias {bias_y:.3f} px/s"
    dwell = (t > 5.5) & (t < 6.9)
    assert np.max(np.abs(b1[dwell])) < 0.05 * V_PX


def test_circle_meets_the_accuracy_bar(circle_log):
    t, names, est, exp = _estimates(circle_log)
    assert names == ["omega"]
    # full rate from 0.5 s (spin-up) to 8.5 s; "after the first second"
    full = (t > 1.0) & (t < 8.5)
    assert np.allclose(exp[full, 0], math.pi, atol=1e-6)
    rmse = np.sqrt(np.mean((est[full, 0] - math.pi) ** 2))
    assert rmse < 0.05 * math.pi, f"omega RMSE {rmse:.4f} rad/s"
    assert np.mean(est[full, 0]) > 0  # counter-clockwise on screen


def test_log_holds_the_whole_contract(translation_log):
    with LogReader(translation_log) as r:
        topics = {t["topic"]: t["count"] for t in r.summary()["topics"]}
        meta = r.metadata()
        attachments = r.attachments()
    for topic in ["/camera/image", "/camera/annotations", "/stage/command", "/stage/actual", "/features",
                  "/estimate", "/expected", "/events"]:
        assert topics.get(topic, 0) > 0, topic
    assert topics["/estimate"] == topics["/expected"] == topics["/features"]
    assert topics["/camera/image"] == topics["/estimate"] + 1  # the frame that ended the run: logged, not estimated
    for name in ["rig", "protocol", "calibration", "estimator", "hardware", "clock", "run"]:
        assert name in meta, name
    assert meta["estimator"]["settings"]["M"] > V_PX  # gain derived from the profile
    assert attachments and attachments[0][0] == "nanocube_translation_x.py"
    _check_camera(translation_log)


def _check_camera(log) -> None:
    """One /camera/calibration and one /tf, decoded from the file's own schemas by the mcap library,
    before the first frame and in the images' frame (the projection itself: tests/log/test_log_camera.py)."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(log, "rb") as f:
        found: dict[str, list] = {}
        for schema, channel, message, proto in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/camera/calibration", "/tf", "/camera/image"]):
            found.setdefault(channel.topic, []).append((schema.name, message, proto))
    [(calibration_schema, c_message, camera)] = found["/camera/calibration"]
    [(tf_schema, t_message, transforms)] = found["/tf"]
    _, first_image, image = found["/camera/image"][0]
    assert (calibration_schema, tf_schema) == ("foxglove.CameraCalibration", "foxglove.FrameTransforms")
    assert (camera.frame_id, camera.width, camera.height) == (image.frame_id, image.width, image.height)
    assert camera.K[0] == camera.K[4] == PX_PER_UM * 1e6 * 0.02  # scale x the default working distance
    [transform] = transforms.transforms
    assert (transform.parent_frame_id, transform.child_frame_id) == ("stage", image.frame_id)
    assert c_message.log_time == c_message.publish_time == camera.timestamp.ToNanoseconds() == t_message.log_time
    assert c_message.log_time <= first_image.log_time


def test_analyze_with_default_settings_reproduces_the_run_exactly(translation_log, capsys):
    capsys.readouterr()
    assert main(["analyze", str(translation_log), "--csv", "-"]) == 0
    lines = capsys.readouterr().out.splitlines()
    header = lines[0].split(",")[:4]  # t_s, seq, <param>_<unit> first; expected, error and flags follow
    assert header == ["t_s", "seq", "b1_px_s", "b2_px_s"]
    assert lines[0].split(",")[4:] == ["b1_expected_px_s", "b2_expected_px_s", "b1_error_px_s", "b2_error_px_s",
                                       "flags"]
    rows = [line.split(",") for line in lines[1:]]
    _, est = _series(translation_log, "/estimate")
    assert len(rows) == len(est)
    for row, m in zip(rows, est):
        assert int(row[1]) == m["seq"]
        for name, value in zip(("b1", "b2"), row[2:4]):
            logged = m["params"][name]
            assert (value == "" and logged is None) or float(value) == logged


def test_analyze_override_and_json(translation_log, capsys):
    capsys.readouterr()
    assert main(["analyze", str(translation_log), "--set", "tau_p=0.05", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"] == "translation" and out["estimator"] == "smo" and out["params"] == ["b1", "b2"]
    assert set(out["metrics"]["b1"]) >= {"rmse", "bias", "lag_s", "converged_s"}
    assert out["frames"] > 300


def _one_line_error(capsys, code, argv, needle):
    capsys.readouterr()
    assert main(argv) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    return err[0]


def test_bad_input_exits_2_and_moves_nothing(tmp_path, capsys, opened_stages):
    made = opened_stages
    out = tmp_path / "x.mcap"
    _one_line_error(capsys, 2, ["run", str(tmp_path / "missing.py"), "--out", str(out)], "no such protocol file")
    broken = tmp_path / "broken.py"
    broken.write_text("PROTOCOL = (\n")
    _one_line_error(capsys, 2, ["run", str(broken), "--out", str(out)], "syntax error")
    source = (PROTOCOLS / "nanocube_translation_x.py").read_text()
    far = tmp_path / "far.py"
    far.write_text(source.replace("start=um(20, 50, 50)", "start=um(80, 50, 50)"))
    _one_line_error(capsys, 2, ["run", str(far), "--out", str(out)], "outside the stage travel")
    fast = tmp_path / "fast.py"
    fast.write_text(source.replace("um_s(6, 0, 0)", "um_s(1500, 0, 0)").replace("constant(V, 4.0", "constant(V, 0.01")
                    .replace("constant(-V, 4.0", "constant(-V, 0.01").replace("ACCEL = 1e-3", "ACCEL = 0.3"))
    _one_line_error(capsys, 2, ["run", str(fast), "--out", str(out)], "exceeds the stage limit")
    model = tmp_path / "model.py"
    model.write_text(source.replace('model="translation"', 'model="spiral"'))
    _one_line_error(capsys, 2, ["run", str(model), "--out", str(out)], "unknown model 'spiral'")
    marks = tmp_path / "marks.py"
    marks.write_text(source.replace('model="translation"', 'model="affine"'))
    _one_line_error(capsys, 2, ["run", str(marks), "--out", str(out)], "needs at least 3 marks, the capture has 1")
    setting = tmp_path / "setting.py"
    setting.write_text(source.replace('{"tau_p": 0.1}', '{"tau_x": 0.1}'))
    _one_line_error(capsys, 2, ["run", str(setting), "--out", str(out)], "unknown setting 'tau_x'")
    _one_line_error(capsys, 2, ["run", str(PROTOCOLS / "nanocube_circle.py"), "--stage", "warp:9", "--out", str(out)],
                    "unknown driver 'warp'")
    assert not out.exists()
    assert made and all(stage.commands == [] for stage in made)


def test_analyze_bad_input(tmp_path, capsys, translation_log):
    _one_line_error(capsys, 2, ["analyze", str(tmp_path / "nope.mcap")], "nope.mcap")
    _one_line_error(capsys, 2, ["analyze", str(translation_log), "--set", "tau_x=1"], "unknown setting 'tau_x'")
    _one_line_error(capsys, 2, ["analyze", str(translation_log), "--model", "spiral"], "unknown model 'spiral'")
    from rig.log.writer import Recorder

    empty = tmp_path / "no_images.mcap"
    with Recorder(empty) as rec:
        rec.event(0.0, "info", "nothing here")
    _one_line_error(capsys, 2, ["analyze", str(empty)], "no image topic")


def test_ctrl_c_stops_the_stage_and_closes_the_log(tmp_path, rig_process):
    out = tmp_path / "interrupted.mcap"
    run = rig_process("run", str(PROTOCOLS / "nanocube_circle.py"), "--realtime", "--out", str(out))
    run.wait_for_log(out, 400_000)
    run.proc.send_signal(signal.SIGINT)
    code, stderr = run.finish()
    assert code == 130, stderr
    assert "interrupted" in stderr
    with LogReader(out) as r:
        summary = r.summary()
        frames = sum(1 for _ in r.frames())
    assert summary.get("complete", True)
    counts = {t["topic"]: t["count"] for t in summary["topics"]}
    assert frames == counts["/camera/image"] > 5


def test_ctrl_c_stops_a_run_started_with_sigint_ignored_and_blocked(tmp_path):
    """A script's background job (`rig run ... &`) or a CI runner starts rig with SIGINT ignored or
    blocked; a Ctrl-C or `kill -INT` must still take the stop path, not be lost while the stage moves."""
    import subprocess
    import sys

    def ignore_and_block():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})

    out = tmp_path / "interrupted.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "run", str(PROTOCOLS / "nanocube_circle.py"),
                             "--realtime", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=ignore_and_block)
    try:
        deadline = time.monotonic() + 60
        while not (out.exists() and out.stat().st_size > 400_000) and proc.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert "interrupted (SIGINT): stage stopped" in stderr


def test_info_and_compare(translation_log, capsys, tmp_path):
    capsys.readouterr()
    assert main(["info", str(translation_log)]) == 0
    out = capsys.readouterr().out
    assert "/camera/image" in out and "foxglove.RawImage" in out and "[protocol]" in out
    assert main(["compare", str(translation_log), "--estimators", "smo,fdls", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["estimators"]
    assert set(rows) == {"smo", "fdls"}
    # the filtered SMO beats raw finite differences on noise; both track the 12 px/s steps
    assert rows["smo"]["b1"]["rmse"] < rows["fdls"]["b1"]["rmse"] < 0.2 * V_PX
    png = tmp_path / "tradeoff.png"
    assert main(["compare", str(translation_log), "--plot", str(png)]) == 0
    lines = capsys.readouterr().out.splitlines()
    listed = {line.split()[0] for line in lines[3:] if line.strip()}
    assert {"smo", "smo:D=100", "stsmo", "kalman", "fdls"} <= listed and png.stat().st_size > 10_000


def test_analyze_writes_csv_plot_and_new_log(translation_log, tmp_path, capsys):
    csv_path, png, new = tmp_path / "a.csv", tmp_path / "a.png", tmp_path / "a.mcap"
    assert main(["analyze", str(translation_log), "--estimator", "kalman", "--csv", str(csv_path),
                 "--plot", str(png), "--out", str(new)]) == 0
    assert csv_path.read_text().splitlines()[0].startswith("t_s,seq,b1_px_s,b2_px_s,b1_expected_px_s,")
    assert png.stat().st_size > 10_000
    with LogReader(new) as r:
        counts = {t["topic"]: t["count"] for t in r.summary()["topics"]}
        assert r.metadata()["estimator"]["name"] == "kalman"
        [(_, camera)] = r.messages("/camera/calibration")
    assert counts["/camera/image"] == counts["/estimate"] > 300
    with LogReader(translation_log) as r:
        [(_, logged)] = r.messages("/camera/calibration")
    camera.pop("timestamp"), logged.pop("timestamp")
    assert camera == logged  # the re-analysis carries the run's camera (stamped at its first frame)
    _check_camera(new)
