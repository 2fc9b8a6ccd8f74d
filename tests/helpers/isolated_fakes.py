"""A stage for tests of drivers.isolated: built in the child process, it writes every call it gets
to a journal file (the test reads it from the parent) and can crash its process on demand."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from drivers.interfaces import LimitError, StageError, StageSample


class JournalStage:
    def __init__(self, journal: str, clock, crash_in: str = "", hang_in: str = "") -> None:
        self.name = "journal"
        self.clock = clock
        self._journal = Path(journal)
        self._crash_in, self._hang_in = crash_in, hang_in

    def _note(self, call: str) -> None:
        with open(self._journal, "a") as f:
            f.write(f"{call} pid={os.getpid()}\n")
        verb = call.split()[0]
        if verb == self._crash_in:
            os.kill(os.getpid(), signal.SIGSEGV)
        if verb == self._hang_in:
            time.sleep(3600)

    def connect(self) -> None:
        self._note("connect")

    def limits(self):
        self._note("limits")
        return "limits"

    def check(self, trajectory) -> None:
        self._note("check")
        if trajectory == "too fast":
            raise LimitError("journal: 2 m/s exceeds the 1 m/s limit")

    def move_to(self, pose, timeout: float = 30.0) -> None:
        self._note(f"move_to {pose} {timeout:g}")

    def start(self, trajectory, t0: float) -> float:
        self._note("start")
        if trajectory == "fault":
            raise StageError("journal: the controller refused the trajectory")
        if trajectory == "bug":
            raise KeyError("no such axis")
        return t0

    def poll(self):
        self._note("poll")
        return [StageSample(t=self.clock.now(), pose=(1.0, 2.0, 3.0, 0.5))]

    def actual(self):
        self._note("actual")
        return StageSample(t=self.clock.now(), pose=(1.0, 2.0, 3.0, 0.5))

    def stop(self) -> None:
        self._note("stop")

    def close(self) -> None:
        self._note("close")

    def describe(self) -> dict:
        return {"driver": "journal", "pid": os.getpid()}
