"""The shared lane's niceness holds for everything it starts. Linux puts each session in its own
scheduling autogroup, and groups share the CPU equally whatever their tasks' niceness: a test that
starts a process in a new session (a browser, a pooled analysis) takes a full share from the
serial lane's real-time runs beside it. A process group of its own (process_group=0) gives a test
the same killpg and terminal-like SIGINT, inside the lane's group."""
import ast
from pathlib import Path

from tests.conftest import SERIAL_FOLDERS, SERIAL_MODULES

TESTS = Path(__file__).resolve().parents[1]


def _new_sessions(source: str) -> list[int]:
    """Lines that start a new session: start_new_session=True, os.setsid(), os.setpgrp() is fine."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.keyword) and node.arg == "start_new_session":
            if not (isinstance(node.value, ast.Constant) and node.value.value is False):
                lines.append(node.value.lineno)
        if isinstance(node, ast.Attribute) and node.attr == "setsid":
            lines.append(node.lineno)
    return lines


def test_no_shared_lane_test_starts_a_new_session():
    found = []
    for path in sorted(TESTS.rglob("*.py")):
        if path.parent.name in SERIAL_FOLDERS or path.name in SERIAL_MODULES:
            continue
        found += [f"{path.relative_to(TESTS.parent)}:{line}" for line in _new_sessions(path.read_text())]
    assert not found, f"use process_group=0, not a new session, in the shared lane: {found}"


def test_the_check_sees_both_spellings():
    assert _new_sessions("subprocess.Popen(cmd, start_new_session=True)\nos.setsid()\n") == [1, 2]
    assert _new_sessions("subprocess.Popen(cmd, process_group=0, start_new_session=False)\n") == []
