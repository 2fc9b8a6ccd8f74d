"""What a SIGKILLed rig leaves moving on a UR arm: nothing, by two different paths.

`rig run --stage ur:HOST` drives the arm from a child process (drivers.isolated). SIGKILL of the
rig alone: the child sees its pipe end and stops and closes the driver. SIGKILL of the whole
process group (rig and driver child, as an OOM kill or `kill -9 -PGID` would): nobody is left on
the host, and the controller's RTDE watchdog (armed at connect) ends the control script, which
stops the arm. Both are watched from outside, by a second RTDE client reading the TCP speed.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import pytest
import rtde_receive

from tests.helpers.ur_helpers import ROOT, wait_for

MOVING = 0.005  # m/s: the square runs at 0.01 m/s
STILL = 1e-4  # m/s


def tcp_speed(receive) -> float:
    v = receive.getActualTCPSpeed()
    return math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)


@pytest.mark.busy_ok
@pytest.mark.parametrize("whole_group", [False, True], ids=["rig only", "rig and driver child"])
@pytest.mark.parametrize("following", [True, False], ids=["following", "moving to the start"])
def test_sigkill_during_a_ur_run_stops_the_arm(start_sim, tmp_path, whole_group, following):
    sim = start_sim()
    receive = rtde_receive.RTDEReceiveInterface(sim.host, 500.0, ["timestamp", "actual_TCP_speed"])
    rig = subprocess.Popen([sys.executable, "-m", "rig.cli.main", "run", "protocols/ur_rigid_square.py",
                            "--stage", f"ur:{sim.host}", "--realtime", "--out", str(tmp_path / "killed.mcap")],
                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        assert wait_for(lambda: tcp_speed(receive) > MOVING or rig.poll() is not None, 30.0)  # moveL
        if following:  # at the start, then on the square
            assert wait_for(lambda: tcp_speed(receive) < STILL or rig.poll() is not None, 10.0)
            assert wait_for(lambda: tcp_speed(receive) > MOVING or rig.poll() is not None, 10.0)
            time.sleep(0.5)
        assert rig.poll() is None, rig.stderr.read().decode()
        if whole_group:
            os.killpg(rig.pid, signal.SIGKILL)
        else:
            rig.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        rig.wait(5)
        still = wait_for(lambda: tcp_speed(receive) < STILL and time.monotonic(), 3.0)
        assert still, f"the arm still moves at {tcp_speed(receive):.4f} m/s 3 s after the SIGKILL"
        print(f"SIGKILL of the {'group' if whole_group else 'rig'} while "
              f"{'following' if following else 'moving to the start'}: arm still after {still - killed:.3f} s")
        assert still - killed < 1.5  # the watchdog's 0.5 s + deceleration, with room for a busy host
        time.sleep(1.0)
        assert tcp_speed(receive) < STILL  # and it stays still
    finally:
        if rig.poll() is None:
            os.killpg(rig.pid, signal.SIGKILL)
        receive.disconnect()
