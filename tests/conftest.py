"""Shared fixtures: `rig run` as a child process, to interrupt or fault it mid-run."""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def pytest_configure(config):
    """A suite started where SIGINT is ignored (a background job of a non-interactive shell) would
    hand that to every `rig run` child, which then could not be interrupted: the signal tests need
    children that get SIGINT as a terminal delivers it."""
    import signal

    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


class RigProcess:
    """`python -m rig.cli ARGS...` from the repo root, output captured."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "rig.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)

    def wait_for_log(self, path: Path, min_bytes: int, timeout: float = 60.0) -> None:
        """Block until the run has written min_bytes to its log (it is well under way by then)."""
        deadline = time.monotonic() + timeout
        while not (path.exists() and path.stat().st_size >= min_bytes):
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise AssertionError(f"rig never logged {min_bytes} bytes to {path}: {self.proc.stderr.read()}")
            time.sleep(0.1)

    def finish(self, timeout: float = 60.0) -> tuple[int, str]:
        """(exit code, stderr) once the process ends."""
        _, stderr = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, stderr


@pytest.fixture
def rig_process():
    started: list[RigProcess] = []

    def _start(*args: str) -> RigProcess:
        started.append(RigProcess(*args))
        return started[-1]

    yield _start
    for p in started:
        if p.proc.poll() is None:
            p.proc.kill()
            p.proc.wait(5)


@pytest.fixture(autouse=True)
def sigint_is_left_as_found():
    """A command run in this process must hand SIGINT back as it found it, also when it fails: an
    ignored SIGINT would be inherited by every `rig run` child started afterwards."""
    import signal

    before = signal.getsignal(signal.SIGINT)
    yield
    after = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, before)
    assert after == before, f"SIGINT left as {after!r}"


# what `python3 dev.py test --quick` leaves out: real-time runs against the wire-level simulators,
# process pools and Dask clusters, the browser, the long accuracy grids, and the modules made of whole
# simulated runs end to end (third-party recordings, campaigns, video export, the log's full contract,
# fuzzing, `rig run` from the command line); every package keeps quick tests of its own
SLOW_FOLDERS = {"hil", "ur", "pi", "live"}
SLOW_MODULES = {"test_pylon_camera.py", "test_trackers_accuracy.py", "test_offline_batch.py", "test_progress.py",
                "test_report.py", "test_log_hostile.py", "test_executors.py", "test_sigkill.py",
                "test_inputs_outputs.py", "test_foreign_real_scenes.py", "test_verdict.py",
                "test_recordings.py", "test_run_log_contract.py", "test_campaign_hostile.py", "test_video_export.py",
                "test_log_fuzz.py", "test_log_field_fuzz.py", "test_run_tracking.py", "test_estimator_thesis.py",
                "test_derived_q.py", "test_tip_any_side.py", "test_cli_run.py"}


# what `python3 dev.py test` runs alone, after the rest has run on every core: real time against the
# simulators, signals, process pools and cameras, whose timing bounds assume an otherwise idle machine.
# A test there marked busy_ok asserts nothing a busy machine changes (an exit code, a closed log, a
# stage that stands still) and runs with the rest
SERIAL_FOLDERS = {"hil", "ur", "pi", "live", "camera"}
SERIAL_MODULES = {"test_cli_run.py", "test_verdict.py", "test_capture_path.py", "test_progress.py",
                  "test_executors.py"}


# modules in those folders that compute only (no simulator process, no clock, no socket): quick, and
# run with the rest, so the quick loop covers the UR simulator's compiled kinematics too
PURE_MODULES = {"test_kinematics.py", "test_progress_line.py"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        path = item.path
        if path.name in PURE_MODULES:
            continue
        if path.parent.name in SLOW_FOLDERS or path.name in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
        in_serial_place = path.parent.name in SERIAL_FOLDERS or path.name in SERIAL_MODULES
        if in_serial_place and item.get_closest_marker("busy_ok") is None:
            item.add_marker(pytest.mark.serial)


@pytest.fixture
def opened_stages(monkeypatch) -> list:
    """Every stage drivers.registry.open_stage makes during the test, to check nothing moved them."""
    import drivers.registry

    made: list = []
    real = drivers.registry.open_stage

    def spy(*args, **kwargs):
        made.append(real(*args, **kwargs))
        return made[-1]

    monkeypatch.setattr(drivers.registry, "open_stage", spy)
    return made
