"""An in-process bus with the MQTT topic semantics: for tests, the demo and single-process runs.

Delivery is deferred: ``publish`` queues, ``pump`` delivers. A test therefore steps the whole system
(manager, simulated vehicles) deterministically, and a handler that publishes never re-enters another
handler on the same stack.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

from mtrr_kg.transport.base import Handler, Subscription, Transport, encode, topic_matches


class InProcessBus(Transport):
    """Queue-and-pump bus. Thread-safe for publishers; ``pump`` runs handlers on the caller's thread."""

    def __init__(self) -> None:
        self._subs: list[Subscription] = []
        self._queue: deque[tuple[str, bytes]] = deque()
        self._lock = threading.Lock()
        #: Every message ever published, in order (topic, payload): handy for tests and the demo log.
        self.log: list[tuple[str, bytes]] = []
        self.keep_log = True

    def publish(
        self,
        topic: str,
        payload: Mapping[str, Any] | bytes,
        qos: int = 1,
        on_sent: Callable[[], None] | None = None,
    ) -> None:
        data = encode(payload)
        with self._lock:
            self._queue.append((topic, data))
            if self.keep_log:
                self.log.append((topic, data))
        if on_sent is not None:
            on_sent()  # queued is delivered, in one process

    def subscribe(self, pattern: str, handler: Handler, qos: int = 1) -> Subscription:
        sub = Subscription(pattern, handler, qos)
        with self._lock:
            self._subs.append(sub)
        return sub

    def unsubscribe(self, subscription: Subscription, *, keep_session: bool = False) -> None:
        with self._lock:
            self._subs = [s for s in self._subs if s.id != subscription.id]

    @property
    def pending(self) -> int:
        return len(self._queue)

    def pump(self, limit: int | None = None) -> int:
        """Deliver queued messages (including those published while delivering) until the queue is
        empty or ``limit`` messages were delivered; returns how many were delivered."""
        delivered = 0
        while limit is None or delivered < limit:
            with self._lock:
                if not self._queue:
                    break
                topic, data = self._queue.popleft()
                subs = [s for s in self._subs if topic_matches(s.pattern, topic)]
            for sub in subs:
                sub.handler(topic, data)
            delivered += 1
        return delivered

    def messages(self, pattern: str) -> list[tuple[str, bytes]]:
        """Logged messages whose topic matches ``pattern``."""
        return [(t, d) for t, d in self.log if topic_matches(pattern, t)]
