"""Hardware in the loop, UR: `rig run` drives the simulated e-series controller through the real
ur_rtde client, the simulated camera images the two marks where RTDE says the TCP is, and the
rigid model sees the translation and the yaw. The rigid square's frames are triggered by the
controller's digital output, and their logged times are its edges. A controller killed mid-run
ends it with exit 1."""
from pathlib import Path

import numpy as np
import pytest

from simulators.ur_sim.process import URSimulatorProcess
from rig.log.reader import LogReader

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def ur_sim():
    with URSimulatorProcess() as sim:
        yield sim


CYCLE = 0.002  # s, the e-Series controller cycle


STARVED = "other programs were using the CPU"  # how a verdict or an abort names a starved host


def _run(rig_process, host: str, out: Path, *extra: str):
    return rig_process("run", "protocols/ur_rigid_square.py", "--stage", f"ur:{host}", "--realtime", "--out", str(out),
                       *extra)


@pytest.mark.timeout(150)
def test_rigid_square_over_the_ur_controller_with_frames_triggered_by_its_output(tmp_path, rig_process):
    out, edges_file = tmp_path / "ur.mcap", tmp_path / "edges.txt"
    with URSimulatorProcess("--trigger-log", str(edges_file)) as sim:
        code, stderr = _run(rig_process, sim.host, out, "--stage", f"ur:{sim.host}?trigger_out=2",
                            "--camera", "sim?trigger=stage").finish(timeout=120)
    if code == 3 and STARVED in stderr:  # the host could not keep up, and the verdict says so, as it must
        with LogReader(out) as r:
            assert r.complete and STARVED in str(r.metadata()["verdict"])
        pytest.skip(f"timing not judged: {stderr.strip().splitlines()[-1]}")
    assert code == 0, stderr
    with LogReader(out) as r:
        start = r.metadata()["run"]["profile_start_s"]
        origin = r.metadata()["clock"]["origin_s"]
        stage = r.metadata()["hardware"]["stage"]
        assert stage["driver"] == "ur" and stage["trigger"]["output"] == 2
        device_of = {m["seq"]: m.get("device_t") for _, m in r.messages("/features")}
        frames = [(f.t, device_of[f.seq], f.seq) for f in r.frames() if f.seq in device_of]  # not those after the end
        est = [(t - start, m["params"]) for t, m in r.messages("/estimate")]
        exp = [m["params"] for _, m in r.messages("/expected")]
        actual = [m for _, m in r.messages("/stage/actual")]
    t = np.array([e[0] for e in est])
    omega = np.array([e[1]["omega"] for e in est])
    omega_exp = np.array([e["omega"] for e in exp])
    cruise = np.zeros(t.size, bool)
    for a in (0.75, 6.0, 11.25, 16.5):  # the four sides at full speed and yaw rate (+0.5 s settling)
        cruise |= (t > a + 0.5) & (t < a + 4.75)
    assert np.allclose(np.abs(omega_exp[cruise]), 0.2)
    rmse = float(np.sqrt(np.mean((omega[cruise] - omega_exp[cruise]) ** 2)))
    assert rmse < 0.05 * 0.2, f"omega RMSE {rmse:.4f} rad/s over the UR controller"
    assert len(actual) > 5000 and all(a["device_t"] is not None for a in actual[:10])
    yaw = np.array([a["position"][3] for a in actual])
    assert yaw.max() == pytest.approx(1.0, abs=0.02)  # +0.2 rad/s for 5 s per side
    # one frame per rising edge of DO2, in order, at the edge's time: the controller cycle it went
    # high in (device_t: since the first edge, exact) and that cycle's time on the host clock
    edges = np.loadtxt(edges_file, ndmin=2)
    assert set(edges[:, 0]) == {2.0}
    t, device_t, seq = (np.array(c, dtype=float) for c in zip(*frames))
    seq = seq.astype(int)
    assert np.all(np.diff(seq) > 0) and seq[0] == 0
    # frame numbers missing from /features: none on a warm machine, 6 of 659 once on a fresh
    # clone's CI with the run still exit 0 (cause not found yet); at most the verdict's 1 % drop limit
    assert len(t) > 600 and seq[-1] + 1 - len(seq) <= 0.01 * len(seq), f"{seq[-1] + 1 - len(seq)} frames untracked"
    assert len(edges) > seq[-1]
    fired, due = edges[seq, 1] - edges[0, 1], edges[seq, 2] - origin  # each frame's own edge
    assert np.max(np.abs(device_t - fired)) < 1e-6
    assert np.all(np.round(np.diff(fired) / CYCLE) >= 2)  # whole cycles, a low one between edges
    assert np.median(np.diff(fired)) == pytest.approx(17 * CYCLE)  # 30 fps asked: 17 cycles
    assert np.max(np.abs(t - due)) < CYCLE, np.max(np.abs(t - due))
    lead = stage["trigger"]["lead_frames"]
    assert lead == 6 and np.sum(t < start) == lead  # the lead-in: 0.2 s of frames at rest before the motion
    # the first pulse is due lead x 17 cycles before the start; it goes out on the host's next packet
    # and the controller sets the output in the cycle after that
    assert -CYCLE < t[0] - (start - lead * 17 * CYCLE) < 3 * CYCLE


@pytest.mark.busy_ok
@pytest.mark.timeout(120)
def test_ur_controller_killed_mid_run_exits_1_with_a_readable_log(ur_sim, tmp_path, rig_process):
    out = tmp_path / "fault.mcap"
    run = _run(rig_process, ur_sim.host, out)
    run.wait_for_log(out, 1_000_000)
    ur_sim.kill()
    code, stderr = run.finish()
    assert code == 1, stderr
    assert len([line for line in stderr.splitlines() if line.startswith("rig: error")]) == 1
    with LogReader(out) as r:
        frames = sum(1 for _ in r.frames())
        events = [m.get("message", "") for _, m in r.messages("/events")]
    assert frames > 10 and any("aborted" in e for e in events)


@pytest.mark.busy_ok
@pytest.mark.timeout(120)
@pytest.mark.parametrize("signame", ["SIGHUP"])
def test_a_terminating_signal_during_a_ur_run_stops_the_arm(ur_sim, tmp_path, rig_process, signame):
    """A closed terminal (SIGHUP) mid-run: exit 130, the log closed with its footer, and the
    controller reports the arm still a second later. SIGINT, SIGTERM and SIGQUIT take the same path
    through rig.cli.main; tests/hil/test_hil_pi.py proves each against the PI controller."""
    import signal
    import time

    import rtde_receive

    out = tmp_path / f"{signame}.mcap"
    run = _run(rig_process, ur_sim.host, out)
    run.wait_for_log(out, 1_000_000)
    watch = rtde_receive.RTDEReceiveInterface(ur_sim.host, 500.0, ["actual_TCP_pose", "actual_TCP_speed"])
    try:
        run.proc.send_signal(getattr(signal, signame))
        code, stderr = run.finish()
        assert code == 130, stderr
        first = np.array(watch.getActualTCPPose())
        time.sleep(1.0)
        again = np.array(watch.getActualTCPPose())
        assert np.allclose(watch.getActualTCPSpeed(), 0.0, atol=1e-6)
        assert np.max(np.abs(again[:3] - first[:3])) < 1e-5  # m: standing still
    finally:
        watch.disconnect()
    with LogReader(out) as r:
        assert r.complete and sum(1 for _ in r.frames()) > 10
        assert r.metadata()["outcome"]["status"] == "interrupted"
