"""Hardware in the loop, PI: `rig run` drives the simulated E-727 over a pty with real pyserial,
the simulated camera images where the controller says the stage is, and the run meets the same
accuracy bar as the simulated stage. A controller that dies mid-run ends the run with exit 1 and a
readable log."""
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from simulators.pty_link import SimulatorProcess
from rig.log.reader import LogReader

ROOT = Path(__file__).resolve().parents[2]
V_PX = 12.0  # 6 um/s at 2 px/um


def _rig(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rig.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture
def pi_sim():
    with SimulatorProcess("simulators.pi_gcs_sim") as sim:
        yield sim


def test_translation_over_the_pi_controller_meets_the_bar(pi_sim, tmp_path):
    out = tmp_path / "hil.mcap"
    done = _rig("run", "protocols/nanocube_translation_x.py", "--stage", f"pi:{pi_sim.pty}", "--realtime",
                "--out", str(out))
    assert done.returncode == 0, done.stderr
    with LogReader(out) as r:
        start = r.metadata()["run"]["profile_start_s"]
        hardware = r.metadata()["hardware"]
        est = [(t - start, m["params"]) for t, m in r.messages("/estimate")]
        actual = [m for _, m in r.messages("/stage/actual")]
    assert hardware["stage"]["driver"].startswith("pi")
    t = np.array([x[0] for x in est])
    b1 = np.array([x[1]["b1"] for x in est])
    b2 = np.array([x[1]["b2"] for x in est])
    cruise = ((t > 1.506) & (t < 5.006)) | ((t > 7.512) & (t < 11.012))
    expected = np.where(t[cruise] < 6, V_PX, -V_PX)
    rmse = float(np.sqrt(np.mean((b1[cruise] - expected) ** 2)))
    assert rmse < 0.05 * V_PX, f"b1 RMSE {rmse:.3f} px/s over the PI controller"
    assert abs(np.mean(b2[cruise])) < 0.02 * V_PX
    # actual positions came from the controller (POS?) on the host clock, covering the run
    xs = np.array([a["position"][0] for a in actual])
    assert len(actual) > 200 and xs.min() < 21e-6 and xs.max() > 43e-6


@pytest.mark.busy_ok
def test_controller_killed_mid_run_exits_1_with_a_readable_log(pi_sim, tmp_path, rig_process):
    out = tmp_path / "fault.mcap"
    run = rig_process("run", "protocols/nanocube_translation_x.py", "--stage", f"pi:{pi_sim.pty}", "--realtime",
                      "--out", str(out))
    run.wait_for_log(out, 2_000_000)
    pi_sim.kill()
    code, stderr = run.finish()
    assert code == 1, stderr
    lines = [line for line in stderr.splitlines() if line.startswith("rig: error")]
    assert len(lines) == 1
    with LogReader(out) as r:
        frames = sum(1 for _ in r.frames())
        events = [m.get("message", "") for _, m in r.messages("/events")]
    assert frames > 20
    assert any("aborted" in e for e in events)


@pytest.mark.busy_ok
@pytest.mark.parametrize("signame, mode", [("SIGINT", "wave"), ("SIGTERM", "stream"), ("SIGHUP", "wave"),
                                           ("SIGQUIT", "stream")])  # each signal once, each mode twice
def test_every_terminating_signal_stops_the_pi_controller(pi_sim, tmp_path, rig_process, signame, mode):
    """A signal mid-run (Ctrl-C, kill, a closed terminal, Ctrl-\\): exit 130, a log closed with its
    footer, and the controller itself reports no motion a second later, wave generator included."""
    import signal

    import serial

    from drivers.pi_gcs import GCSClient

    out = tmp_path / f"{signame}.mcap"
    run = rig_process("run", "protocols/nanocube_circle.py", "--stage", f"pi:{pi_sim.pty}?mode={mode}", "--realtime",
                      "--out", str(out))
    run.wait_for_log(out, 2_000_000)
    run.proc.send_signal(getattr(signal, signame))
    code, stderr = run.finish()
    assert code == 130, stderr
    with LogReader(out) as r:
        assert r.complete  # closed: footer and index written
        assert sum(1 for _ in r.frames()) > 20
    with serial.serial_for_url(pi_sim.pty, baudrate=115200, timeout=0) as port:
        time.sleep(0.1)
        port.reset_input_buffer()  # whatever the killed session left unread
        gcs = GCSClient(port, pi_sim.pty, timeout=1.0)
        moving = gcs.query_byte(5, "#5")
        first = gcs.query_floats("POS?", ["1", "2", "3"])
        time.sleep(1.0)
        again = gcs.query_floats("POS?", ["1", "2", "3"])
    assert int(moving, 16) == 0
    assert all(abs(again[a] - first[a]) < 1e-3 for a in first)  # um: standing still
