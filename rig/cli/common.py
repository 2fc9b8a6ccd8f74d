"""What every command shares: exit codes, the one-line parser errors, the error-to-exit-code rule,
the terminal progress bar, and commands that import their module only when they run."""
from __future__ import annotations

import argparse
import importlib
import shutil
import sys
import time
from typing import Callable

from ground.errors import BadInput, DeviceError, RigError
from rig.core.throttle import Throttle

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT, EXIT_UNTRUSTED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
__all__ = ["BadInput", "error_code", "is_ours"]  # BadInput: the usage errors the commands raise


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own exit code is 2 as well, but keep it to one line
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}{self._suggestion(message)}\n")

    def _suggestion(self, message: str) -> str:
        """'; did you mean --realtime?' for a mistyped option (argparse 3.14's suggest_on_error, by
        difflib), looked up among this parser's options and its subcommands'."""
        import difflib

        prefix = "unrecognized arguments: "
        if not message.startswith(prefix):
            return ""
        known = sorted(option_strings(self))
        hints = []
        for word in message[len(prefix):].split():
            if word.startswith("-"):
                typed = word.split("=")[0]
                match = difflib.get_close_matches(typed, known, n=1, cutoff=0.75)
                hints += [(typed, match[0])] if match else []
        if len(hints) == 1:
            return f"; did you mean {hints[0][1]}?"
        return ("; did you mean " + ", ".join(f"{fix} (for {typed})" for typed, fix in hints) + "?") if hints else ""


def add_speed_option(parser, what: str) -> None:
    """--speed X: x the log's pace (`rig play`, `rig export --format mp4|gif`); speed_of reads it."""
    parser.add_argument("--speed", type=float, default=None, metavar="X",
                        help=f"{what} speed, x the log's pace (default 1: as recorded)")


def speed_of(args) -> float:
    """--speed as given (1 when not), BadInput unless a finite number > 0."""
    import math

    speed = 1.0 if args.speed is None else args.speed
    if not (math.isfinite(speed) and speed > 0):
        raise BadInput(f"--speed must be a finite number > 0, got {args.speed}")
    return speed


def option_strings(parser: argparse.ArgumentParser) -> set[str]:
    """Every long option of a parser and of its subcommands' parsers."""
    found = {o for o in parser._option_string_actions if o.startswith("--")}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                found |= option_strings(sub)
    return found


def error_code(exc: BaseException) -> int:
    """The exit code of a failure, by its class: a device fault is 1 (even one that is also a
    BadInput, as a controller refusing a target it was sent); anything else the user gave wrongly
    (a BadInput, or a file named that does not exist) is 2; any other error of rig's and a bug is 1."""
    if isinstance(exc, DeviceError):
        return EXIT_FAILURE
    if isinstance(exc, (BadInput, FileNotFoundError)):
        return EXIT_BAD_INPUT
    return EXIT_FAILURE


def is_ours(exc: BaseException) -> bool:
    """An error rig raised on purpose (its message is the whole story); else a bug, worth a traceback."""
    return isinstance(exc, (RigError, OSError))


def verdict_code(verdicts, stream=None) -> int:
    """EXIT_UNTRUSTED when any verdict is not trustworthy, with the first reason on one stderr
    line (the log and the outputs stay); else EXIT_OK."""
    for verdict in verdicts:
        if verdict is not None and not verdict.trustworthy:
            print(f"rig: not trustworthy: {verdict.reasons[0].text}", file=stream or sys.stderr)
            return EXIT_UNTRUSTED
    return EXIT_OK


def deferred(module: str, name: str, before: Callable | None = None) -> Callable:
    """A command function that imports its module when it runs, not when the parser is built, so
    `rig --help` and light commands start at once. `before(args)` runs first (e.g. to start a pool)."""
    def run(args) -> int:
        if before is not None:
            before(args)
        return getattr(importlib.import_module(module), name)(args)

    run.__qualname__ = f"{module}.{name}"
    return run


class Progress:
    """A one-line progress bar with a live readout on a terminal; silent when stderr is not one."""

    def __init__(self, label: str, stream=None, enabled: bool | None = None, plain_every: float | None = None):
        self.label, self.stream = label, stream if stream is not None else sys.stderr
        tty = self.stream.isatty()
        self.enabled = tty if enabled is None else enabled
        # not a terminal (a log file, CI): a plain line every plain_every s instead of the bar
        self._plain = Throttle(plain_every) if plain_every is not None and enabled is None and not tty else None
        self._repaint = Throttle(0.1)
        self._start = time.monotonic()
        self._first: tuple[float, float] | None = None  # (time, fraction) of the first report: the rate's origin

    def __call__(self, fraction: float, t: float | None, live: str = "") -> None:
        if self._first is None:
            self._first = (time.monotonic(), fraction)
        if self._plain is not None:
            if self._plain():
                clock = "" if t is None else f"t={t:.2f} s  "
                self.stream.write(f"{self.label} {100 * fraction:5.1f}%  {clock}{live}\n")
                self.stream.flush()
            return
        if not self.enabled or not self._repaint(force=fraction >= 1.0):
            return
        now = time.monotonic()
        width = 24
        bar = "#" * int(round(fraction * width))
        clock = "" if t is None else f"t={t:6.2f} s  "
        line = f"{self.label} [{bar:<{width}}] {100 * fraction:5.1f}%  {self._eta(fraction, now)}{clock}{live}"
        columns = shutil.get_terminal_size((100, 20)).columns
        self.stream.write("\r" + line[: columns - 1].ljust(columns - 1))
        self.stream.flush()

    def _eta(self, fraction: float, now: float) -> str:
        """Remaining time at the average rate since the first report (the setup before it, such as
        connecting and moving to the start, is not progress); blank until there is a rate to go by."""
        if fraction >= 1.0:
            return f"{now - self._start:5.1f} s  "
        since, origin = self._first if self._first is not None else (self._start, 0.0)
        elapsed, done = now - since, fraction - origin
        if done < 0.02 or elapsed < 0.5:
            return ""
        left = elapsed * (1.0 - fraction) / done
        return f"ETA {left:4.0f} s  " if left < 600 else f"ETA {left / 60:4.0f} min  "

    def done(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
