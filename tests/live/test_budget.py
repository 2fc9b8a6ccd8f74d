"""The live clients' queues within a memory budget: the worst case counted per set of subscriptions,
images held back before the small messages, freed when a client leaves; against foxglove-sdk's
server with real WebSocket clients that never read, the process's memory stays within the budget;
past the client cap images stop and every client is told."""
from __future__ import annotations

import json
import time

import numpy as np
import psutil
import pytest

from tests.helpers.foxglove_ws_client import FoxgloveClient
from rig.live.budget import QueueBudget
from rig.live.server import LiveServer
from rig.log import topics
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

IMAGE, SMALL = topics.IMAGE.name, topics.ESTIMATE.name


def test_stalled_clients_are_counted_at_their_worst_and_images_go_first():
    budget = QueueBudget(backlog=8, budget_bytes=800)
    for client in range(4):
        budget.subscriptions(client, frozenset({IMAGE, SMALL}))
    sent = {IMAGE: 0, SMALL: 0}
    for _ in range(100):  # a frame: an image of 100 bytes, three small messages of 10
        sent[IMAGE] += budget.allow(IMAGE, 100, share=0.75)
        for _ in range(3):
            sent[SMALL] += budget.allow(SMALL, 10)
        assert budget.queued() <= 800
    assert sent[SMALL] == 300  # the data always went out
    assert 0 < sent[IMAGE] < 100  # thinned: every frame's image would make 4 x (2 x 100 + 6 x 10) = 1040 bytes
    assert budget.peak <= 800


def test_a_client_of_images_alone_counts_its_last_backlog_images():
    budget = QueueBudget(backlog=4, budget_bytes=10_000)
    budget.subscriptions(1, frozenset({IMAGE}))
    budget.subscriptions(2, frozenset({SMALL}))
    for _ in range(10):
        budget.allow(IMAGE, 1000)
        budget.allow(SMALL, 10)
    assert budget.queued() == 4 * 1000 + 4 * 10
    budget.subscriptions(1, frozenset())  # it left: the SDK freed its queue
    assert budget.queued() == 40
    budget.subscriptions(2, frozenset({SMALL, IMAGE}))  # it took images too: its queued messages still count
    assert budget.queued() == 40
    budget.allow(IMAGE, 1000)
    assert budget.queued() == 3 * 10 + 1000


@pytest.fixture
def server():
    started = LiveServer("127.0.0.1", 0, name="budget test", budget_bytes=16 << 20, max_clients=64)
    yield started
    started.close()


def _stalled_clients(url: str, n: int) -> list[FoxgloveClient]:
    clients = []
    for _ in range(n):
        client = FoxgloveClient(url, max_queue=1)
        client.advertised({IMAGE, SMALL})
        client.subscribe({IMAGE, SMALL})
        clients.append(client)  # ... and never read again
    return clients


def _wait_for(condition, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.02)


def _frame(k: int) -> bytes:
    """A 640x480 mono8 foxglove.RawImage, as a run logs it."""
    pixels = np.full((480, 640), k % 255, np.uint8)
    return RawImage(width=640, height=480, encoding="mono8", step=640, data=pixels.tobytes()).SerializeToString()


@pytest.mark.slow
def test_stalled_clients_cost_no_more_memory_than_the_budget(server):
    process = psutil.Process()
    clients = _stalled_clients(server.url, 20)
    try:
        _wait_for(lambda: server.clients == 20)
        assert server.clients == 20
        before = process.memory_info().rss
        sent = 0
        for k in range(400):  # 400 images of 300 KB: 20 clients' queues of 256 would hold 1.5 GB
            sent += server.publish(IMAGE, _frame(k), k * 33_333_333)
            for _ in range(6):
                assert server.publish(SMALL, b'{"seq": %d}' % k, k * 33_333_333)
        time.sleep(0.5)  # the server's threads have queued what they were given
        grown = process.memory_info().rss - before
    finally:
        server.close()  # first: a stalled client's close handshake waits behind what it never read
        for client in clients:
            client.ws.close_timeout = 0.1
            client.close()
    assert 0 < sent < 400
    assert server.budget.peak <= 16 << 20
    assert grown < (16 << 20) + (48 << 20), f"RSS grew {grown / 1e6:.0f} MB"


def test_past_the_client_cap_images_stop_and_every_client_is_told():
    server = LiveServer("127.0.0.1", 0, name="cap test", max_clients=2)
    clients = []
    try:
        for _ in range(3):
            client = FoxgloveClient(server.url)
            client.advertised({IMAGE})
            client.subscribe({IMAGE})
            clients.append(client)
        _wait_for(lambda: server.clients == 3)
        assert server.over_cap and not server.publish(IMAGE, _frame(1), 1)
        server.tell()
        status = None
        deadline = time.monotonic() + 10.0
        while status is None and time.monotonic() < deadline:
            message = clients[-1].ws.recv(timeout=10.0)
            if isinstance(message, str) and json.loads(message).get("op") == "status":
                status = json.loads(message)
        assert status is not None and "at most 2 live clients; 3 are connected" in status["message"]
        clients.pop().close()
        _wait_for(lambda: server.clients == 2)
        assert not server.over_cap and server.publish(IMAGE, _frame(2), 2)
    finally:
        for client in clients:
            client.close()
        server.close()
