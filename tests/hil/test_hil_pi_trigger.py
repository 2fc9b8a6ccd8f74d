"""Frames triggered by the stage over `rig sim pi` (real pyserial, the real driver): the simulated
controller's trigger output fires the simulated camera, the log's exposure times are the trigger's
edges, and the estimate meets the same bar as with host-stamped frames."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rig.log.reader import LogReader
from simulators.pty_link import SimulatorProcess

ROOT = Path(__file__).resolve().parents[2]
V_PX = 12.0  # 6 um/s at 2 px/um
MATCH = 10e-6  # s
STARVED = "other programs were using the CPU"  # how a verdict names a starved host


def _rig(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rig.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("mode", ["stream", "wave"])
def test_triggered_exposures_are_the_controllers_edges(tmp_path, mode):
    edges_file, out = tmp_path / "edges.txt", tmp_path / f"trig_{mode}.mcap"
    with SimulatorProcess("simulators.pi_gcs_sim", ["--trigger-log", str(edges_file)]) as sim:
        done = _rig("run", "protocols/nanocube_translation_x.py", "--stage", f"pi:{sim.pty}?mode={mode}",
                    "--camera", "sim?trigger=stage", "--realtime", "--out", str(out))
    said = done.stdout + done.stderr
    if mode == "stream" and done.returncode == 3 and STARVED in said:  # the host paused the setpoint stream
        with LogReader(out) as r:  # ... and the verdict says so, with the driver's own count, as it must
            assert r.complete and STARVED in str(r.metadata()["verdict"])
        pytest.skip(f"the stage's motion not judged: {[l for l in said.splitlines() if STARVED in l][0]}")
    assert done.returncode == 0, said
    edges = np.loadtxt(edges_file, ndmin=2)
    assert set(edges[:, 0]) == {1.0}
    controller_t = edges[:, 1]
    with LogReader(out) as r:
        run = r.metadata()["run"]
        start, lead = run["profile_start_s"], run["lead_s"]
        device_of = {m["seq"]: m.get("device_t") for _, m in r.messages("/features")}  # the edge's own time
        frames = [(f.t, device_of[f.seq], f.seq) for f in r.frames() if f.seq in device_of]  # not those after the end
        est = [(t - start, m["params"]) for t, m in r.messages("/estimate")]
        exp = [(t - start, m["params"]) for t, m in r.messages("/expected")]
    t, device_t, seq = (np.array(c) for c in zip(*frames))
    assert np.array_equal(seq, np.arange(len(seq)))  # one frame per edge, none lost
    assert len(controller_t) >= len(t) > 300
    fired = controller_t[: len(t)] - controller_t[0]
    assert np.max(np.abs(device_t - fired)) < MATCH
    assert np.max(np.abs((t - t[0]) - fired)) < MATCH
    # the lead-in: the trigger starts lead_s (6 frames) before the trajectory, as untriggered frames do
    assert lead == pytest.approx(0.2) and abs(t[0] - (start - lead)) < 0.01
    assert np.sum(t < start - 0.01) == 6 and abs(t[6] - start) < 0.01  # the motion starts on edge 6
    # the estimate over the cruise segments, scored against the expectation at the exposure times
    te = np.array([x[0] for x in est])
    b1 = np.array([x[1]["b1"] for x in est])
    b1_expected = np.array([x[1]["b1"] for x in exp])
    cruise = ((te > 1.506) & (te < 5.006)) | ((te > 7.512) & (te < 11.012))
    rmse = float(np.sqrt(np.mean((b1[cruise] - b1_expected[cruise]) ** 2)))
    assert rmse < 0.05 * V_PX, f"b1 RMSE {rmse:.3f} px/s with stage-triggered frames ({mode})"
