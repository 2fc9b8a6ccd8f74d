"""The live server's SDK log lines, which quote what clients send, reach stderr escaped and
rate-limited: 100,000 bad messages with ESC / OSC 52 / CR in them cost a few plain lines."""
from __future__ import annotations

import io
import logging
import subprocess
import sys

import pytest

from rig.live.sdk_log import INTERVAL, EscapedRateLimited
from tests.helpers import child_env

HOSTILE = "\x1b]52;c;ZXZpbA==\x07\x1b[2J\rfake"

SERVE_AND_ABUSE = f"""
import logging, sys, time
from tests.helpers.foxglove_ws_client import FoxgloveClient
# the abuser's own client library (websockets) logs, with a traceback, the server dropping it:
# those lines are the test harness's, not rig's, and only rig's are counted. They come from child
# loggers (websockets.client), which `disabled` on the parent does not silence: a level does
logging.getLogger("websockets").setLevel(logging.CRITICAL + 1)
from rig.live.server import LiveServer
server = LiveServer("127.0.0.1", 0)
client = FoxgloveClient(server.url)
start = time.monotonic()
sent = 0
while sent < int(sys.argv[1]):
    try:
        client.ws.send('{{"op": "{HOSTILE.encode("unicode_escape").decode()}" ' + str(sent))
        sent += 1
    except Exception as exc:  # the server dropped the abuser (websockets' ConnectionClosed): it comes back
        if not ("ConnectionClosed" in type(exc).__name__ or isinstance(exc, OSError)):
            raise
        client = FoxgloveClient(server.url)
time.sleep(1.0)
server.close()  # the SDK logs until here: on a busy machine it works through the backlog after the sends
print(time.monotonic() - start, flush=True)
"""


def test_the_handler_escapes_and_holds_back_lines():
    out = io.StringIO()
    handler = EscapedRateLimited(out, every=3600.0)
    record = logging.LogRecord("foxglove.websocket", logging.ERROR, "", 0, f"bad message: {HOSTILE}", None, None)
    for _ in range(1000):
        handler.emit(record)
    assert out.getvalue().count("\n") == 1 and "\x1b" not in out.getvalue() and "\r" not in out.getvalue()
    assert handler.held == 999


@pytest.mark.slow
def test_a_hundred_thousand_bad_messages_cost_a_few_escaped_lines():
    done = subprocess.run([sys.executable, "-c", SERVE_AND_ABUSE, "100000"], capture_output=True, text=True,
                          timeout=300, env=child_env())
    assert done.returncode == 0, done.stderr[-2000:]
    seconds = float(done.stdout.strip())
    lines = done.stderr.splitlines()
    assert 1 <= len(lines) <= 2 + seconds / INTERVAL, lines[:10]  # one per INTERVAL, however many were sent
    assert "\x1b" not in done.stderr and "\r" not in done.stderr and "\x07" not in done.stderr
    assert "Traceback" not in done.stderr
