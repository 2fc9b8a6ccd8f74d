"""A memory budget for what the live server's clients have not read yet, across all of them.

foxglove-sdk queues up to `backlog` messages per client, each client's own copy, and drops a slow
client's oldest only when its queue is full; it does not say how full a queue is. So the budget
counts the worst case: every client stalled, its queue holding the last `backlog` messages of the
topics it subscribed to. Clients with the same subscriptions share one window of message sizes.
A message is sent only when the worst case after it stays within its share of the budget: images
get a smaller share than the small messages, so as clients pile up images are thinned first and
the data keeps flowing. The bound holds whether or not a client reads; a client that reads holds
less than counted.

Called from the sender thread (allow, subscribe changes from the server's thread under a lock).
"""
from __future__ import annotations

import threading
from collections import deque

BUDGET_BYTES = 64 << 20  # worst-case bytes queued for all live clients together
IMAGE_SHARE = 0.75  # of the budget images may fill; the rest is kept for the small messages


class _Window:
    """The sizes of the last `backlog` messages sent to a set of subscriptions, and how many clients have it."""

    def __init__(self, backlog: int) -> None:
        self.clients = 0
        self.sizes: deque[int] = deque(maxlen=backlog)
        self.total = 0

    def growth(self, size: int) -> int:
        """How much this window's total grows by when a message of size goes in."""
        return size - (self.sizes[0] if len(self.sizes) == self.sizes.maxlen else 0)

    def add(self, size: int) -> None:
        self.total += self.growth(size)
        self.sizes.append(size)


class QueueBudget:
    """Worst-case bytes queued for the live clients, and whether the next message fits."""

    def __init__(self, backlog: int, budget_bytes: int = BUDGET_BYTES) -> None:
        self.backlog = backlog
        self.budget = budget_bytes
        self._lock = threading.Lock()
        self._subscribed: dict[int, frozenset[str]] = {}  # client id -> its topics
        self._windows: dict[frozenset[str], _Window] = {}
        self.peak = 0  # the largest worst case reached (bytes)

    def subscriptions(self, client: int, topics: frozenset[str]) -> None:
        """A client's topics now (empty: it left, and the SDK freed its queue). A client whose topics
        change joins the window of its new set, which takes over the sizes of the one it left where
        those weigh more: its queue still holds those messages until new ones push them out."""
        with self._lock:
            old = self._subscribed.pop(client, None)
            left = None
            if old is not None:
                left = self._windows[old]
                left.clients -= 1
            if topics:
                self._subscribed[client] = topics
                window = self._windows.setdefault(topics, _Window(self.backlog))
                if left is not None and left.total > window.total:
                    window.sizes, window.total = deque(left.sizes, maxlen=self.backlog), left.total
                window.clients += 1
            self._windows = {k: w for k, w in self._windows.items() if w.clients}

    def queued(self) -> int:
        """Worst-case bytes queued now."""
        with self._lock:
            return self._queued()

    def _queued(self) -> int:
        return sum(w.clients * w.total for w in self._windows.values())

    def allow(self, topic: str, size: int, share: float = 1.0) -> bool:
        """Count a message of size bytes on topic as sent and return True, if the worst case after
        it stays within share x the budget; else False (not sent, nothing counted)."""
        with self._lock:
            windows = [w for topics, w in self._windows.items() if topic in topics]
            after = self._queued() + sum(w.clients * w.growth(size) for w in windows)
            if after > share * self.budget:
                return False
            for w in windows:
                w.add(size)
            self.peak = max(self.peak, after)
            return True
