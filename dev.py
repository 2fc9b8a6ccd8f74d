#!/usr/bin/env python3
"""Set up the project's virtual environment (once) and run the demo or the tests.

    python3 dev.py demo     # simulated NanoCube experiments, logs and plots in logs/
    python3 dev.py test     # the whole test suite (--quick: without the slow ones, under a minute)
    python3 dev.py bench    # every benchmark

Only needs python3 (3.11+): creates .venv in the repo and installs the project into it, again only
when pyproject.toml changes.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
PY = VENV / "bin" / "python"
STAMP = VENV / ".rig-installed"
PIP_LOG = VENV / "pip-install.log"


def ensure_env() -> None:
    if sys.version_info < (3, 11):
        sys.exit(f"rig needs Python >= 3.11, this is {sys.version.split()[0]}")
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if PY.exists() and STAMP.exists() and STAMP.read_text() == want:
        return
    if not PY.exists():
        print("creating .venv ...", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    print(f"installing rig and its dependencies into .venv (pip's output: {PIP_LOG.relative_to(ROOT)}) ...",
          flush=True)
    # --no-compile: Python compiles each module the first time it is imported, so only what rig uses
    # is compiled, not every file of every dependency (a third of the install's time)
    pip = [str(PY), "-m", "pip", "install", "--disable-pip-version-check", "--no-compile"]
    with open(PIP_LOG, "w") as log:
        for args in (["--upgrade", "pip"], ["-e", f"{ROOT}[test]"]):
            log.write(f"$ pip install {' '.join(args)}\n")
            log.flush()
            code = subprocess.call(pip + args, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
            if code != 0:  # pip's own words, which say what was missing or failed
                tail = PIP_LOG.read_text(errors="replace").splitlines()[-40:]
                sys.exit("\n".join(tail) + f"\npip install failed (exit {code}); all of it: {PIP_LOG}")
    STAMP.write_text(want)


def run(*cmd: str) -> int:
    print("$", " ".join(cmd), flush=True)
    return subprocess.call(list(cmd), cwd=ROOT)


def demo() -> int:
    rig = str(VENV / "bin" / "rig")
    for name in ("nanocube_translation_x", "nanocube_circle"):
        rc = run(rig, "run", f"protocols/{name}.py", "--out", f"logs/demo_{name}.mcap", "--overwrite")
        if rc:
            return rc
    print("\nlogs and plots: logs/demo_*.mcap, logs/demo_*.png\n"
          "try: .venv/bin/rig analyze logs/    .venv/bin/rig compare logs/demo_nanocube_circle.mcap --plot tradeoff.png\n"
          "     .venv/bin/rig report logs/demo_nanocube_circle.mcap    .venv/bin/rig info logs/demo_nanocube_circle.mcap")
    return 0


OTHER_WORK = 0.3  # cores the machine's other programs may keep busy for the lanes to run side by side
SHARED_NICE = 10  # the shared lane's niceness beside the serial one: the CPU its real-time tests leave, mostly


def other_work(seconds: float = 1.0) -> float:
    """Cores kept busy by other programs (all CPU time but idle and iowait in /proc/stat, steal
    included), sampled over `seconds` before the suite starts anything."""
    def busy_and_total() -> tuple[int, int]:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:9]]  # user .. steal (guest is in user)
        return sum(fields) - fields[3] - fields[4], sum(fields)
    try:
        busy0, total0 = busy_and_total()
        time.sleep(seconds)
        busy1, total1 = busy_and_total()
    except (OSError, ValueError, IndexError):  # no /proc: say busy, so the lanes run one after the other
        return float("inf")
    return (os.cpu_count() or 1) * (busy1 - busy0) / max(1, total1 - total0)


def test() -> int:
    """The suite in two lanes: what may share the machine on every core (pytest-xdist), and the
    tests whose timing assumes an idle machine (marked serial in tests/conftest.py), run one after
    the other. RIG_TEST_LANES=together runs them side by side, the shared lane yielding (nice 10,
    SCHED_BATCH, no real-time priority): faster, but not yet reliable enough for the default.
    Given test paths, -k or -m, or on one core, one plain pytest run."""
    args = sys.argv[2:]
    quick = "--quick" in args
    args = [a for a in args if a != "--quick"]
    pytest = [str(PY), "-m", "pytest"]
    cores = len(os.sched_getaffinity(0))
    if cores < 2 or any(a in ("-k", "-m") or (ROOT / a.split("::")[0]).exists() for a in args):
        return run(*pytest, *args, *(["-m", "not slow"] if quick else []))
    only = "not slow and " if quick else ""
    shared_cmd = [*pytest, "-n", str(cores), "--dist", "loadfile", "-m", f"{only}not serial", *args]
    serial_cmd = [*pytest, "-m", f"{only}serial", *args]
    load = os.getloadavg()[0]
    busy = other_work()
    lanes = os.environ.get("RIG_TEST_LANES") or "apart"  # together: opt-in (a PI HIL run still stalled beside it once)
    if lanes not in ("together", "apart"):
        print(f"dev.py: RIG_TEST_LANES must be 'together' or 'apart', not {lanes!r}", file=sys.stderr)
        return 2
    print(f"dev.py test: other programs keep {busy:.2f} cores busy: the lanes run {lanes}", flush=True)
    began = time.monotonic()
    if lanes == "apart":
        shared = run(*shared_cmd)
        split = time.monotonic()
        alone = run(*serial_cmd)
        ends = (split, time.monotonic())
    else:
        shared, alone, ends = _side_by_side(shared_cmd, serial_cmd, began)
    # the suite's own timing, measured, with the machine's load beside it (the README quotes no figure)
    print(f"dev.py test{' --quick' if quick else ''}: shared lane ({cores} workers) {ends[0] - began:.0f} s, "
          f"serial lane {ends[1] - (began if lanes == 'together' else ends[0]):.0f} s ({lanes}), "
          f"total {max(ends) - began:.0f} s; load average {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end",
          flush=True)
    no_tests = 5  # pytest's exit code when a lane selects nothing
    codes = [c for c in (shared, alone) if c not in (0, no_tests)]
    return codes[0] if codes else 0


def _yielding() -> None:
    """The shared lane's place beside the serial one: nice 10, SCHED_BATCH (its waking tasks never
    preempt a running real-time test), and no real-time priority for anything it starts. rig's
    loops and the UR simulator's cycle ask for SCHED_FIFO (drivers.realtime), which root gets: a
    shared-lane run would then preempt the serial lane's real-time tests outright. RLIMIT_RTPRIO
    and RLIMIT_NICE at 0 refuse it to a user; for root, CAP_SYS_NICE leaves the bounding set, so
    the exec'd pytest and its children do not hold it (all of these may be lowered without help)."""
    import resource

    os.nice(SHARED_NICE)
    with contextlib.suppress(AttributeError, OSError):  # not Linux: the niceness alone
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    for limit in ("RLIMIT_RTPRIO", "RLIMIT_NICE"):
        with contextlib.suppress(AttributeError, ValueError, OSError):
            resource.setrlimit(getattr(resource, limit), (0, 0))
    with contextlib.suppress(OSError, AttributeError):
        import ctypes
        ctypes.CDLL(None).prctl(PR_CAPBSET_DROP, CAP_SYS_NICE, 0, 0, 0)  # fails harmlessly without CAP_SETPCAP


PR_CAPBSET_DROP, CAP_SYS_NICE = 24, 23  # linux/prctl.h, linux/capability.h


def _side_by_side(shared_cmd: list[str], serial_cmd: list[str], began: float) -> tuple[int, int, tuple[float, float]]:
    """The serial lane in the background (its output kept and printed after the shared lane's) and
    the shared lane niced in the foreground: (shared code, serial code, (shared end, serial end))."""
    import tempfile
    import threading

    with tempfile.TemporaryFile("w+") as kept:
        print("$", " ".join(serial_cmd), "(beside the shared lane; its output follows it)", flush=True)
        serial = subprocess.Popen(serial_cmd, cwd=ROOT, stdout=kept, stderr=subprocess.STDOUT)
        serial_ends: list[float] = []
        waiter = threading.Thread(target=lambda: (serial.wait(), serial_ends.append(time.monotonic())), daemon=True)
        waiter.start()
        try:
            print("$", " ".join(shared_cmd), f"(nice {SHARED_NICE})", flush=True)
            shared = subprocess.call(shared_cmd, cwd=ROOT, preexec_fn=_yielding)
            shared_end = time.monotonic()
            waiter.join()
        finally:
            if serial.poll() is None:
                serial.kill()
                serial.wait()
        alone = serial.returncode
        serial_end = serial_ends[0] if serial_ends else time.monotonic()
        kept.seek(0)
        print(kept.read(), end="", flush=True)
    return shared, alone, (shared_end, serial_end)


def bench() -> int:
    rc = 0
    for script in sorted((ROOT / "benchmarks").glob("bench_*.py")):
        rc |= run(str(PY), "-m", f"benchmarks.{script.stem}")
    return rc


def main() -> int:
    commands = {"demo": demo, "test": test, "bench": bench}
    if len(sys.argv) < 2 or sys.argv[1] not in commands:
        print(__doc__)
        return 2
    ensure_env()
    os.environ.setdefault("MPLBACKEND", "Agg")
    # with PYTHONDONTWRITEBYTECODE set (as some shells and containers do) and the install's
    # --no-compile, no .pyc is ever written, so every one of the suite's processes (each `rig` child,
    # pool and Dask worker, simulator) compiles the ~1000 modules it imports from source again,
    # seconds of CPU each. Let the children write their bytecode (into .venv and the repo's gitignored
    # __pycache__), so each module compiles once
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
    return commands[sys.argv[1]]()


if __name__ == "__main__":
    sys.exit(main())
