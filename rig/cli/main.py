"""`rig`: the command line's entry point. Builds the parser from each command group and maps what
ends a command to its exit code: 0 ok, 1 runtime failure, 2 bad input, 130 interrupted. Errors
are one line on stderr naming what is wrong; --debug adds the traceback."""
from __future__ import annotations

import argparse
import os
import signal
import sys
import traceback

from rig.core.version import VERSION
from rig.cli import catalogue, devices, live, offline, run
from rig.cli.common import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, Parser, error_code, is_ours
from rig.cli.library_noise import filter_native_stderr, quiet_warnings
from rig.log.text import printable


def build_parser() -> Parser:
    parser = Parser(prog="rig", description="Run and analyse motion-estimation experiments on a stage + camera rig.")
    parser.add_argument("--version", action="version", version=f"rig {VERSION}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    run.add_commands(sub)  # run, calibrate, sim
    offline.add_commands(sub)  # analyze, sweep, compare, info, report
    live.add_play_command(sub)  # play
    catalogue.add_commands(sub)  # runs, export
    devices.add_commands(sub)  # devices
    for command in sub.choices.values():  # --debug also after the command's name
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors")
    return parser


# what a user or the system sends to end a process: each takes Ctrl-C's path (stage stopped, log
# closed, exit 130). SIGHUP is a closed terminal or SSH session, SIGQUIT Ctrl-\ (no core dump here)
TERMINATING = (signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


def _terminate(signum, frame) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)  # the run's outcome names the signal


def main(argv: list[str] | None = None) -> int:
    try:
        try:
            code = _main(argv)
        except KeyboardInterrupt:  # one that escaped _main's own handler after its work was stopped (a busy
            # host's CI: exit -2 after 'rig: interrupted'): the status is still the interrupted one
            code = EXIT_INTERRUPTED
        finally:
            _decided(argv)
    except KeyboardInterrupt:  # one more, in the handler above before SIGINT was ignored (seen under load)
        _decided(argv)
        code = EXIT_INTERRUPTED
    return code


def _decided(argv: list[str] | None) -> None:
    """The command line's own process has its status: a Ctrl-C arriving from now on (the
    interpreter finalizing, its atexit hooks) must not turn it into death by SIGINT or a
    KeyboardInterrupt traceback; its work is done or stopped already."""
    if argv is None:
        for signum in (signal.SIGINT, *TERMINATING):  # a second SIGTERM would raise one through _terminate
            signal.signal(signum, signal.SIG_IGN)


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:  # bare `rig`: say what there is to do
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    for signum in TERMINATING:
        signal.signal(signum, _terminate)
    if argv is None:  # the command line's own process: Ctrl-C always stops the stage, also where the
        # shell started rig with SIGINT ignored or blocked (a background job of a script, a CI runner)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, *TERMINATING})
    if not args.debug:
        quiet_warnings()
        if argv is None:  # the command line's own process: C libraries' notices filtered too
            filter_native_stderr()
    try:
        offline.attach_recording_options(args)  # --fps etc. as the paths' ?fps= options
        return args.func(args)
    except BrokenPipeError:  # `rig ... | head`: the reader left; not an error of ours
        sys.stdout = open(os.devnull, "w")
        return EXIT_OK
    except KeyboardInterrupt:  # outside a run's motion (loading, checking, analysing): nothing to stop
        _decided(argv)
        print("rig: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        from rig.run.runner import Interrupted

        if isinstance(exc, Interrupted):
            print(f"rig: interrupted ({exc.signal}): stage stopped, log closed", file=sys.stderr)
            return EXIT_INTERRUPTED
        if args.debug:
            traceback.print_exc()
        if is_ours(exc) or args.debug:
            print(f"rig: error: {printable(exc)}", file=sys.stderr)
        else:  # not an error rig raised on purpose: a bug, and the traceback is where it is
            print(f"rig: internal error: {type(exc).__name__}: {printable(exc)} (run again with --debug for the "
                  "traceback)", file=sys.stderr)
        return error_code(exc)


if __name__ == "__main__":
    sys.exit(main())
