"""A minimal Foxglove WebSocket protocol client on the `websockets` library, written for the tests
(independent of rig and of foxglove-sdk): read the advertised channels, subscribe, and take the
binary Message Data frames apart (opcode 1, subscription id u32, log time u64, payload).

The protocol's subprotocol is `foxglove.websocket.v1`; foxglove-sdk servers of late select
`foxglove.sdk.v1`, the same messages under a new name, so both are offered.
"""
from __future__ import annotations

import json
import struct
import time
from typing import Iterator

from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 1
_HEAD = struct.Struct("<BIQ")


class FoxgloveClient:
    def __init__(self, url: str, *, max_queue: int = 256, timeout: float = 10.0) -> None:
        self._connection = connect(url, subprotocols=SUBPROTOCOLS, max_size=None, max_queue=max_queue,
                                   compression=None, proxy=None, open_timeout=timeout)
        self.ws = self._connection.__enter__()
        self.server_info: dict | None = None
        self.channels: dict[int, dict] = {}  # channel id -> advertised channel
        self._subscriptions: dict[int, dict] = {}  # subscription id -> channel

    def advertised(self, topics: set[str], timeout: float = 10.0) -> dict[str, dict]:
        """Read text messages until every one of topics is advertised; topic -> channel."""
        deadline = time.monotonic() + timeout
        while not topics <= {c["topic"] for c in self.channels.values()}:
            message = self.ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            if isinstance(message, str):
                self._control(json.loads(message))
        return {c["topic"]: c for c in self.channels.values()}

    def subscribe(self, topics: set[str] | None = None) -> None:
        """Subscribe to the advertised channels of topics (all of them by default)."""
        wanted = [c for c in self.channels.values() if topics is None or c["topic"] in topics]
        subscriptions = [{"id": 100 + c["id"], "channelId": c["id"]} for c in wanted]
        for s, c in zip(subscriptions, wanted):
            self._subscriptions[s["id"]] = c
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def messages(self, timeout: float = 10.0) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time ns, payload) of each message received, until timeout s pass without one."""
        while True:
            try:
                message = self.ws.recv(timeout=timeout)
            except TimeoutError:
                return
            except Exception:  # the server went away: the run or replay is over
                return
            if isinstance(message, str):
                self._control(json.loads(message))
                continue
            opcode, subscription, log_ns = _HEAD.unpack_from(message)
            if opcode == MESSAGE_DATA and subscription in self._subscriptions:
                yield self._subscriptions[subscription]["topic"], log_ns, message[_HEAD.size:]

    def close(self) -> None:
        self._connection.__exit__(None, None, None)

    def _control(self, message: dict) -> None:
        if message.get("op") == "serverInfo":
            self.server_info = message
        elif message.get("op") == "advertise":
            for channel in message["channels"]:
                self.channels[channel["id"]] = channel
        elif message.get("op") == "unadvertise":
            for channel_id in message["channelIds"]:
                self.channels.pop(channel_id, None)


def main(argv: list[str]) -> int:
    """`python foxglove_ws_client.py URL [--stall] [--clients N]`: subscribe to everything, then read
    it all (or, with --stall, never read again) until the server goes away; N such clients (with
    --stall only); for benchmarks, in its own process."""
    import sys

    url, stall = argv[0], "--stall" in argv[1:]
    n = int(argv[argv.index("--clients") + 1]) if "--clients" in argv else 1
    clients = []
    deadline = time.monotonic() + 30.0
    while len(clients) < n:
        try:
            client = FoxgloveClient(url, max_queue=1 if stall else 256)
        except OSError:
            if time.monotonic() > deadline:
                return 1
            time.sleep(0.05)
            continue
        client.advertised({"/camera/image", "/estimate"})
        client.subscribe()
        clients.append(client)
    print("subscribed", flush=True)
    if stall:
        time.sleep(3600)  # killed by the benchmark
    count = sum(1 for _ in clients[0].messages(timeout=60.0))
    print(f"received {count}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
