"""Ctrl-C early in `rig analyze` of a folder (the whole process group signalled, as a terminal
does, while the pool's fork server and workers start): `rig: interrupted`, exit 130, no traceback.
(A Ctrl-C while Python is still importing rig, before its handler exists, is Python's own.)"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.helpers.api_logs import ROOT


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.0, 0.5, 1.5])
def test_ctrl_c_early_in_a_pooled_analyze_is_one_line(speed_run, tmp_path, delay):
    folder = tmp_path / "logs"
    folder.mkdir()
    for i in range(12):  # still analysing 1.5 s after the pool starts (bytecode cached, start-up is quick)
        (folder / f"r{i}.mcap").write_bytes(speed_run[0].read_bytes())
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "analyze", str(folder), "--jobs", "2", "--quiet"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            process_group=0,  # SIGINT as a terminal gives it, whatever the suite inherited
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    deadline = time.monotonic() + 60
    while not children.read_text().split() and time.monotonic() < deadline:  # rig is running: its fork server starts
        time.sleep(0.01)
    time.sleep(delay)
    assert proc.poll() is None  # twelve analyses take longer than that
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "rig: interrupted", err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err


START_AND_INTERRUPT = """
import os, signal, sys, time
from pathlib import Path
from rig.offline.executors import LocalPool, start_fork_server
signal.signal(signal.SIGINT, lambda *_: None)  # this process plays the parent that handles its Ctrl-C
# (a handler, not SIG_IGN, which the server would inherit through exec)
start_fork_server()
os.killpg(0, signal.SIGINT)  # a terminal's Ctrl-C while the fork server's interpreter starts
time.sleep(1.0)
children = Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").read_text().split()
print(sum(b"forkserver" in Path(f"/proc/{c}/cmdline").read_bytes() for c in children), flush=True)
pool = LocalPool(2)
print(pool.submit(abs, -3).result(timeout=60), flush=True)
pool.close()
"""


@pytest.mark.slow
def test_a_ctrl_c_as_the_fork_server_starts_leaves_it_serving():
    """The server starts with SIGINT blocked, so a Ctrl-C in its first instants (before its preload
    ignores SIGINT) neither kills it nor prints a traceback: the pool then works from it."""
    done = subprocess.run([sys.executable, "-c", START_AND_INTERRUPT], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, process_group=0)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", "3"], done.stdout + done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr, done.stderr
