"""Acknowledgements of received QoS 1 messages, sent in the order the messages were delivered.

MQTT requires a client to send its PUBACKs in the order the PUBLISH packets arrived (MQTT 5.0, 4.6).
With acknowledgements deferred until a group commit, a message delivered later (a task status, acked
as soon as its handler returned) may be ready before an earlier state vector still held for its commit:
:class:`OrderedAcks` holds each acknowledgement until every earlier one was released, then sends them.

A slot released without acknowledgement (its handler failed, or its commit did) is passed over and the
ones behind it go out: that message stays unacknowledged and the broker delivers it again after the
next reconnection — a message that failed must not hold every later acknowledgement back (the broker's
in-flight window would fill and stop all delivery).

Steppable without sockets: ``send`` is any callable taking ``(mid, qos)``.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

#: Slot states.
_PENDING, _ACK, _SKIP = 0, 1, 2


class AckSlot:
    """One delivered message's place in the acknowledgement order; an :class:`~.base.AckToken`."""

    __slots__ = ("_owner", "mid", "qos", "state")

    def __init__(self, owner: OrderedAcks, mid: int, qos: int) -> None:
        self._owner = owner
        self.mid = mid
        self.qos = qos
        self.state = _PENDING

    def ack(self) -> None:
        """Acknowledge once every earlier slot was released."""
        self._owner.release(self, acknowledge=True)

    def abandon(self) -> None:
        """Never acknowledge this message (it is delivered again after a reconnection)."""
        self._owner.release(self, acknowledge=False)


class OrderedAcks:
    """Slots in delivery order; :meth:`release` sends every acknowledgement at the head that is ready."""

    def __init__(self, send: Callable[[int, int], object]) -> None:
        self._send = send
        self._slots: deque[AckSlot] = deque()
        self._lock = threading.Lock()
        #: Acknowledgements sent, and messages passed over unacknowledged.
        self.sent = 0
        self.skipped = 0

    def enter(self, mid: int, qos: int) -> AckSlot:
        """A slot for a message being delivered now (call in delivery order)."""
        slot = AckSlot(self, mid, qos)
        with self._lock:
            self._slots.append(slot)
        return slot

    @property
    def waiting(self) -> int:
        """Slots not yet sent or passed over (held messages and those queued behind them)."""
        with self._lock:
            return len(self._slots)

    def release(self, slot: AckSlot, *, acknowledge: bool) -> None:
        """Mark ``slot`` ready (or passed over) and send what the order now allows. Idempotent."""
        with self._lock:  # held while sending: two threads must not interleave their PUBACKs
            if slot.state != _PENDING:
                return
            slot.state = _ACK if acknowledge else _SKIP
            slots = self._slots
            while slots and slots[0].state != _PENDING:
                head = slots.popleft()
                if head.state == _ACK:
                    self._send(head.mid, head.qos)
                    self.sent += 1
                else:
                    self.skipped += 1

    def forget(self) -> None:
        """Drop every slot (the connection was lost: the broker redelivers what was not acknowledged,
        and acknowledging an old packet id on the new connection would acknowledge another message)."""
        with self._lock:
            for slot in self._slots:
                slot.state = _SKIP
            self.skipped += len(self._slots)
            self._slots.clear()
