"""Run a command in a child process and measure it: exit code, output, wall time and peak RSS
(of the child alone, through a small wrapper process), for the bounded-cost tests."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

_MEASURE = """
import json, resource, subprocess, sys, time
start = time.monotonic()
child = subprocess.run(sys.argv[1:], capture_output=True, text=True, timeout=120)
usage = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"rc": child.returncode, "out": child.stdout, "err": child.stderr,
                  "seconds": time.monotonic() - start, "mb": usage.ru_maxrss / 1024}))
"""


def measure(command: list[str], cwd: Path | None = None, env: dict[str, str] | None = None) -> dict:
    """{"rc", "out", "err", "seconds", "mb"} of `command` run to its end (at most 120 s)."""
    run = subprocess.run([sys.executable, "-c", _MEASURE, *command], capture_output=True, text=True, timeout=180,
                         cwd=cwd, env=env)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)
