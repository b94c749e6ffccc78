"""The transport interface. Topic names and payloads are those of docs/protocol.md on every transport.

Handlers receive the raw payload bytes: decoding and schema checks belong to ``mtrr_kg.protocol``, so
that a malformed message is refused with the same explanation whatever carried it.
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from itertools import count
from typing import Any, Protocol

Handler = Callable[[str, bytes], None]


class AckToken(Protocol):
    """The deferred acknowledgement of one delivered message (see :meth:`Transport.defer_ack`).

    Exactly one of the two is called, once; later calls are ignored."""

    def ack(self) -> None:
        """The message is durable: acknowledge it (the transport keeps MQTT's arrival order)."""

    def abandon(self) -> None:
        """Leave the message unacknowledged: the broker delivers it again after a reconnection."""


_ids = count(1)


def topic_matches(pattern: str, topic: str) -> bool:
    """MQTT topic filter matching (``+`` one level, ``#`` the rest), as a broker does it."""
    pat = pattern.split("/")
    top = topic.split("/")
    for i, p in enumerate(pat):
        if p == "#":
            return True
        if i >= len(top) or (p != "+" and p != top[i]):
            return False
    return len(pat) == len(top)


def encode(payload: Mapping[str, Any] | bytes) -> bytes:
    """JSON-encode a payload (UTF-8, no NaN): the wire form on every transport."""
    if isinstance(payload, bytes):
        return payload
    return json.dumps(payload, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode()


@dataclass(frozen=True)
class Subscription:
    pattern: str
    handler: Handler = field(compare=False)
    qos: int = 1
    id: int = field(default_factory=lambda: next(_ids))


class Transport(ABC):
    """Publish/subscribe on MQTT-style topics.

    ``publish`` returns once the transport has taken the message (for MQTT QoS 1: queued in the client
    session). Handlers must not block: they run on the transport's delivery path.
    """

    @abstractmethod
    def publish(
        self,
        topic: str,
        payload: Mapping[str, Any] | bytes,
        qos: int = 1,
        on_sent: Callable[[], None] | None = None,
    ) -> None:
        """Send ``payload`` (a JSON object, or bytes already encoded) on ``topic``.

        ``on_sent`` is called once the message is out of this process's hands: for MQTT QoS 1 when
        the broker acknowledged it (PUBACK), for QoS 0 when it was written to the socket, in process
        when it was queued. It may run on the transport's thread; it must not block.
        """

    @abstractmethod
    def subscribe(self, pattern: str, handler: Handler, qos: int = 1) -> Subscription:
        """Call ``handler(topic, payload)`` for each message on topics matching ``pattern``."""

    @abstractmethod
    def unsubscribe(self, subscription: Subscription, *, keep_session: bool = False) -> None:
        """Stop one subscription; unknown subscriptions are ignored.

        With ``keep_session``, only the handler stops: a transport with a persistent broker session
        keeps the subscription there, so the broker goes on queueing QoS 1 messages for the next run
        (a clean shutdown of ``mtrr serve`` must lose no more than a crash)."""

    def defer_ack(self) -> AckToken | None:
        """Called from a handler: take over the acknowledgement of the message being delivered.

        Returns a token the caller acks once it made the message durable (a group commit), or None
        when there is nothing to acknowledge (QoS 0, a transport without acknowledgements, no delivery
        in progress on this thread): then the message is taken as it is today, on the handler's return.
        """
        return None

    def ack_all(self, tokens: Iterable[AckToken]) -> None:
        """Acknowledge ``tokens`` (from :meth:`defer_ack`, in arrival order) together: the same as
        calling ``ack()`` on each in turn, which is what this default does; a transport may send them
        in one write."""
        for token in tokens:
            token.ack()

    def more_waiting(self) -> bool:
        """Called from a handler: whether more incoming data is already waiting behind the message
        being delivered. A group commit with deferred acknowledgements commits when this is False (the
        end of a burst): waiting for a timer instead would stall the broker once its in-flight window
        of unacknowledged messages is full. False where the transport cannot tell."""
        return False

    def close(self) -> None:  # noqa: B027 - optional hook
        """Disconnect; pending QoS 1 messages stay in the broker session where the transport has one."""
