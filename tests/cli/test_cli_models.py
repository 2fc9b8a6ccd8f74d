"""Several marks and richer models on the simulated rig, foreign logs, and driver faults at the CLI."""
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap_protobuf.writer import Writer

from rig.cli.main import main

ROOT = Path(__file__).resolve().parents[2]


def _variant(tmp_path: Path, model: str, markers: str) -> Path:
    text = (ROOT / "protocols" / "nanocube_circle.py").read_text()
    text = text.replace('model="rotation"', f'model="{model}"')
    text = text.replace("look_at=CENTRE[:2])", f"look_at=CENTRE[:2], markers={markers})")
    text = text.replace('scene="tip"', 'scene="marks"')  # several marks: the marks scene
    path = tmp_path / f"circle_{model}.py"
    path.write_text(text)
    return path


@pytest.mark.slow  # a whole simulated run (the quick loop skips it)
@pytest.mark.parametrize("model, markers", [
    ("rigid", "((-8e-6, 0.0), (8e-6, 0.0))"),
    ("affine", "((-8e-6, -5e-6), (8e-6, -5e-6), (0.0, 8e-6))"),
])
def test_multi_marker_models_on_the_sim_rig(tmp_path, capsys, model, markers):
    """The plate circles without turning: rotation/deformation terms ~0, b follows the circle
    (a sine at 0.5 Hz, so the SMO's ~0.15 s output lag dominates plain RMSE: judge it aligned).
    The causal estimate is that far off the motion at each instant, and the truth-free check says
    so: the frames are not explained by it (exit 3, `disagrees` among the reasons); the lag-aligned
    numbers are right."""
    out = tmp_path / f"{model}.mcap"
    assert main(["run", str(_variant(tmp_path, model, markers)), "--out", str(out)]) == 3
    capsys.readouterr()
    assert main(["analyze", str(out), "--json"]) == 3
    report = json.loads(capsys.readouterr().out)
    assert "disagrees" in [r["code"] for r in report["verdict"]["reasons"]]
    metrics = report["metrics"]
    peak_b = 10e-6 * math.pi * 2e6  # 62.8 px/s
    for b in ("b1", "b2"):
        assert metrics[b]["scale"] == pytest.approx(peak_b, rel=5e-3)  # peak as sampled at 30 fps
        assert metrics[b]["rmse_aligned"] < 0.05 * peak_b, (b, metrics[b])
        assert 0.0 < metrics[b]["lag_s"] < 0.2
    for p, m in metrics.items():
        if not p.startswith("b"):
            assert abs(m["bias"]) < 0.02 and m["rmse"] < 0.1, (p, m)


def _foreign_log(path: Path, v_px: float, fps: float = 25.0, frames: int = 100) -> None:
    """A log rig did not write: Foxglove PNG frames of a dark disc moving right at v_px px/s."""
    with open(path, "wb") as f, Writer(f) as w:
        for k in range(frames):
            t = k / fps
            img = np.full((120, 160), 210, np.uint8)
            cv2.circle(img, (int(round((40 + v_px * t) * 16)), 60 * 16), 5 * 16, 40, -1, cv2.LINE_AA, shift=4)
            img = cv2.GaussianBlur(img, (0, 0), 1.0)
            ok, png = cv2.imencode(".png", img)
            ns = int(1.7e18) + int(round(t * 1e9))
            msg = CompressedImage(data=png.tobytes(), format="png", frame_id="cam")
            msg.timestamp.FromNanoseconds(ns)
            w.write_message("/cam/compressed", msg, log_time=ns, publish_time=ns)


def test_analyze_a_foreign_log(tmp_path, capsys):
    log = tmp_path / "foreign.mcap"
    _foreign_log(log, v_px=20.0)
    capsys.readouterr()
    # raw finite differences scatter over 5 % of the speed frame to frame: the verdict says so (exit 3)
    assert main(["analyze", str(log), "--model", "translation", "--estimator", "fdls", "--scale", "1e6",
                 "--center", "80,60", "--json"]) == 3
    out = json.loads(capsys.readouterr().out)
    assert out["metrics"] == {} and out["frames"] == 100
    assert [r["code"] for r in out["verdict"]["reasons"]] == ["uncertain"]
    csv = tmp_path / "f.csv"
    assert main(["analyze", str(log), "--model", "translation", "--csv", str(csv)]) == 0
    lines = csv.read_text().splitlines()
    at = [lines[0].split(",").index(name) for name in ("t_s", "b1_px_s", "b2_px_s")]
    rows = np.array([[float(x) if x else np.nan for x in (line.split(",")[i] for i in at)] for line in lines[1:]])
    assert rows[0, 0] == 0.0 and rows[-1, 0] == pytest.approx(99 / 25.0)
    late = rows[rows[:, 0] > 1.5]
    assert np.nanmean(late[:, 1]) == pytest.approx(20.0, rel=0.03)
    assert abs(np.nanmean(late[:, 2])) < 0.3


@pytest.mark.slow  # a `rig` child process (the quick loop skips it)
def test_wrong_pi_port_is_a_clear_error_without_a_hang(tmp_path):
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "rig.cli", "run", "protocols/nanocube_translation_x.py",
                           "--stage", "pi:/dev/nonexistent-tty", "--out", str(tmp_path / "x.mcap")], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert time.monotonic() - start < 30
    assert done.returncode == 2  # a port that does not exist is bad input (issue 21): nothing moved
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "/dev/nonexistent-tty" in lines[0], done.stderr
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.slow  # a whole simulated run (the quick loop skips it)
def test_ur_rigid_square_on_the_simulated_carrier(tmp_path, capsys):
    """Translation plus yaw with two marks: true rigid planar motion for the rigid model."""
    out = tmp_path / "ur.mcap"
    assert main(["run", str(ROOT / "protocols" / "ur_rigid_square.py"), "--stage", "sim:ur", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["analyze", str(out), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)["metrics"]
    assert metrics["omega"]["scale"] == pytest.approx(0.2, rel=1e-6)
    assert metrics["omega"]["rmse"] < 0.05 * 0.2
    for b in ("b1", "b2"):
        assert metrics[b]["rmse"] < 0.05 * metrics[b]["scale"]


def test_nanocube_refuses_the_ur_protocol(capsys, tmp_path):
    capsys.readouterr()
    out = tmp_path / "x.mcap"
    assert main(["run", str(ROOT / "protocols" / "ur_rigid_square.py"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "outside the stage travel 0.000..100.000 um" in err[0]
    assert not out.exists()


def test_yaw_needs_a_yaw_axis(tmp_path, capsys):
    text = (ROOT / "protocols" / "nanocube_translation_x.py").read_text()
    text = text.replace('dwell(1.0, name="hold")', 'dwell(1.0, name="hold") + ramp((0, 0, 0, 0), (0, 0, 0, 0.1), '
                        'duration=0.5) + ramp((0, 0, 0, 0.1), (0, 0, 0, 0), duration=0.5)')
    path = tmp_path / "yaw.py"
    path.write_text(text)
    assert main(["run", str(path), "--out", str(tmp_path / "y.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no yaw axis" in err[0]


def test_a_camera_that_cannot_open_fails_before_anything_moves(tmp_path, capsys, monkeypatch):
    import drivers.registry

    made = []
    real = drivers.registry.open_stage
    monkeypatch.setattr(drivers.registry, "open_stage", lambda *a, **k: made.append(real(*a, **k)) or made[-1])
    out = tmp_path / "x.mcap"
    capsys.readouterr()
    assert main(["run", str(ROOT / "protocols" / "nanocube_circle.py"), "--camera", "opencv:/nonexistent.avi",
                 "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/nonexistent.avi" in err[0]
    assert not out.exists() and made[0].commands == []


@pytest.mark.slow  # a whole simulated run (the quick loop skips it)
def test_calibrate_recovers_the_simulated_view(tmp_path, capsys):
    """The simulated camera looks through a known view (rotated 0.3 rad here): calibration finds it,
    and a run with the measured calibration scores like one with the true view."""
    text = (ROOT / "protocols" / "nanocube_translation_x.py").read_text()
    text = text.replace("look_at=um(32, 50))", "look_at=um(32, 50), rotation=0.3)")
    text = text.replace('scene="tip"', 'scene="marks"')  # a view is measured on a mark (the tip's outline biases its apex)
    protocol = tmp_path / "rotated.py"
    protocol.write_text(text)
    cal = tmp_path / "cal.json"
    assert main(["calibrate", str(protocol), "--span", "30", "--grid", "4", "--out", str(cal)]) == 0
    summary = capsys.readouterr().out
    rotation = float(summary.split("rotation ")[1].split(" deg")[0])
    assert rotation == pytest.approx(math.degrees(0.3), abs=0.05)
    measured = np.array(json.loads(cal.read_text())["matrix"])
    from rig.run.protocol import load_protocol
    true = load_protocol(protocol).protocol.capture.calibration().matrix
    assert np.allclose(measured[:, :2], true[:, :2], rtol=0, atol=2e-3 * 2e6)  # 0.1 % of the scale
    assert np.allclose(measured[:, 2], true[:, 2], atol=0.05)  # px
    out = tmp_path / "run.mcap"
    assert main(["run", str(protocol), "--calibration", str(cal), "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["analyze", str(out), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)["metrics"]
    assert metrics["b1"]["rmse"] < 0.05 * 12.0 and metrics["b2"]["rmse"] < 0.05 * 12.0
    assert metrics["b1"]["scale"] == pytest.approx(12.0 * math.cos(0.3), rel=2e-3)


def test_calibrate_refuses_a_grid_outside_travel(tmp_path, capsys):
    capsys.readouterr()
    assert main(["calibrate", str(ROOT / "protocols" / "nanocube_translation_x.py"), "--centre", "95,50",
                 "--out", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "outside the stage travel" in err[0]
