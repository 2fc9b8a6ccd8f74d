"""The Foxglove WebSocket server of a live run or replay (foxglove-sdk), with rig's channels.

Every channel is advertised when the server starts, with the log's topic names and schemas (from
rig.topics) plus /rig/quality, so a client sees the whole set at once and subscribes to what it
wants. The camera (/camera/calibration, /tf), which a run sends once at its start, is kept and
sent again to each client that subscribes later (LATCHED). The server runs on its own context,
so several servers (tests, benchmarks) can share a process. The SDK queues messages per client
and drops a slow client's oldest only when BACKLOG are queued, each client its own copy: what they
may hold together is kept within a memory budget (rig.live.budget), images thinned first. Past
MAX_CLIENTS clients, images stop for all and every client is told why (a status message): the
SDK cannot refuse a connection, and the budget split that many ways would show nothing anyway.
"""
from __future__ import annotations

import threading

import foxglove
from foxglove import Channel, Context, Schema
from foxglove.websocket import StatusLevel

from ground.errors import BadInput
from rig.log import topics
from rig.live.budget import BUDGET_BYTES, IMAGE_SHARE, QueueBudget
from rig.live.quality import QUALITY
from rig.live.sdk_log import route_sdk_logs
from rig.log.topics import Topic

LIVE_TOPICS: tuple[Topic, ...] = (
    topics.IMAGE, topics.CAMERA_CALIBRATION, topics.TF, topics.ANNOTATIONS, topics.FEATURES, topics.ESTIMATE,
    topics.EXPECTED, topics.STAGE_COMMAND, topics.STAGE_ACTUAL, topics.EVENTS, QUALITY,
)
LATCHED = frozenset({topics.CAMERA_CALIBRATION.name, topics.TF.name})
"""Topics a run writes once, at its start: their last message is kept and sent again when a client
subscribes, so a viewer that joins mid-run has the camera too."""
BACKLOG = 256  # messages queued per client before its oldest are dropped
MAX_CLIENTS = 8  # clients with subscriptions that get images; past it, images stop and clients are told
STATUS_ID = "rig-clients"
STOP_WAIT = 1.0  # s a closing server waits for its clients to say goodbye


class _Clients:
    """Counts the connected clients and their topics from the server's subscribe callbacks (its
    own thread), and tells the queue budget."""

    def __init__(self, budget: QueueBudget) -> None:
        self._lock = threading.Lock()
        self._budget = budget
        self._subscriptions: dict[int, set[str]] = {}
        self.count = 0  # read without the lock: an int, for a quick "anyone there?"
        self.owed: set[str] = set()  # latched topics a client subscribed to since they were last sent

    def on_subscribe(self, client, channel) -> None:
        with self._lock:
            topics = self._subscriptions.setdefault(client.id, set())
            topics.add(channel.topic)
            self.count = len(self._subscriptions)
            self._budget.subscriptions(client.id, frozenset(topics))
            if channel.topic in LATCHED:
                self.owed.add(channel.topic)

    def owe(self, topic: str) -> None:
        with self._lock:
            self.owed.add(topic)

    def take_owed(self) -> set[str]:
        with self._lock:
            owed, self.owed = self.owed, set()
            return owed

    def on_unsubscribe(self, client, channel) -> None:
        with self._lock:
            topics = self._subscriptions.get(client.id, set())
            topics.discard(channel.topic)
            if not topics:
                self._subscriptions.pop(client.id, None)
            self.count = len(self._subscriptions)
            self._budget.subscriptions(client.id, frozenset(topics))


class LiveServer:
    """A started server; publish(topic, data, log_ns) sends to the clients subscribed to topic,
    within the queue budget of budget_bytes; past max_clients clients, no images."""

    def __init__(self, host: str, port: int, name: str = "rig", *, budget_bytes: int = BUDGET_BYTES,
                 max_clients: int = MAX_CLIENTS) -> None:
        route_sdk_logs()  # before the first server: its log lines escaped and rate-limited
        self.budget = QueueBudget(BACKLOG, budget_bytes)
        self.max_clients = max_clients
        self._told = False  # the over-the-cap status is out
        self._clients = _Clients(self.budget)
        self._context = Context()
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._context,
                                                 server_listener=self._clients, message_backlog_size=BACKLOG)
        except RuntimeError as error:  # bind failures: port in use, address not on this machine
            reason = str(error).split("Failed to bind port:", 1)[-1].strip()
            raise BadInput(f"--live {_join(host, port)}: cannot serve there: {reason}") from None
        self.host, self.port = host, self._server.port
        self._channels = {t.name: self._channel(t) for t in LIVE_TOPICS}
        self._latched: dict[str, tuple[bytes, int]] = {}  # LATCHED topic -> its last (data, log_ns)

    @property
    def url(self) -> str:
        return f"ws://{_join(self.host, self.port)}"

    @property
    def clients(self) -> int:
        """Clients with at least one subscription."""
        return self._clients.count

    def subscribed(self, topic: str) -> bool:
        channel = self._channels.get(topic)
        return channel is not None and channel.has_sinks()

    @property
    def over_cap(self) -> bool:
        """More clients than max_clients: images stop (checked, and the clients told, by tell())."""
        return self._clients.count > self.max_clients

    def tell(self) -> None:
        """Say to every client, once each time the cap is crossed, that images stop past it."""
        over = self.over_cap
        if over and not self._told:
            self._server.publish_status(f"rig serves images to at most {self.max_clients} live clients; "
                                        f"{self._clients.count} are connected: images paused until some leave",
                                        StatusLevel.Warning, STATUS_ID)
        elif self._told and not over:
            self._server.remove_status([STATUS_ID])
        self._told = over

    def publish(self, topic: str, data: bytes, log_ns: int) -> bool:
        """Send to the subscribers of topic if it fits the queue budget (images: their share of it,
        and none past the cap); False when held back. A LATCHED topic's message is also kept for
        later subscribers."""
        channel = self._channels.get(topic)
        if topic in LATCHED:
            self._latched[topic] = (data, log_ns)
        if channel is None or not channel.has_sinks():
            return True
        image = topic == topics.IMAGE.name
        if (image and self.over_cap) or not self.budget.allow(topic, len(data), IMAGE_SHARE if image else 1.0):
            return False
        channel.log(data, log_time=log_ns)
        return True

    def publish_latched(self) -> None:
        """Send the kept message of each LATCHED topic a client subscribed to since the last call
        (the subscribe callback runs on the server's thread; this on the caller's). Called often by
        the sender; a topic subscribed before anything was kept goes out when it is published."""
        for topic in self._clients.take_owed():
            kept = self._latched.get(topic)
            if kept is None:
                continue
            channel = self._channels[topic]
            if channel.has_sinks():
                if self.budget.allow(topic, len(kept[0])):
                    channel.log(kept[0], log_time=kept[1])
                else:  # the budget is full this moment: next time
                    self._clients.owe(topic)
            else:  # the callback may come before the subscription takes effect: try again next time
                self._clients.owe(topic)

    def close(self) -> None:
        """Stop serving. The SDK's stop() waits for each client's close handshake, which a stalled
        client never sends: it gets STOP_WAIT s on a thread of its own, then the command goes on."""
        for channel in self._channels.values():
            channel.close()
        stopping = threading.Thread(target=self._server.stop, name="live-stop", daemon=True)
        stopping.start()
        stopping.join(STOP_WAIT)

    def _channel(self, topic: Topic) -> Channel:
        schema = Schema(name=topic.schema_name, encoding=topic.schema_encoding, data=topic.schema_data)
        return Channel(topic.name, schema=schema, message_encoding=topic.message_encoding, context=self._context)


def _join(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
