"""Acknowledgements of received QoS 1 messages, sent in the order the messages were delivered.

MQTT requires a client to send its PUBACKs in the order the PUBLISH packets arrived (MQTT 5.0, 4.6).
With acknowledgements deferred until a group commit, a message delivered later (a task status, acked
as soon as its handler returned) may be ready before an earlier state vector still held for its commit:
:class:`OrderedAcks` holds each acknowledgement until every earlier one was released, then sends them.

A slot released without acknowledgement (its handler failed, or its commit did) is passed over and the
ones behind it go out: that message stays unacknowledged and the broker delivers it again after the
next reconnection — a message that failed must not hold every later acknowledgement back (the broker's
in-flight window would fill and stop all delivery).

Steppable without sockets: ``send`` is any callable taking ``(mid, qos)``; ``send_many``, when given,
takes a list of them and sends them in one write (:meth:`OrderedAcks.release_many`, a group commit's
acknowledgements: one socket write per group instead of one per message).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Iterable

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

    def belongs_to(self, owner: OrderedAcks) -> bool:
        """Whether this slot is one of ``owner``'s."""
        return self._owner is owner


class OrderedAcks:
    """Slots in delivery order; :meth:`release` sends every acknowledgement at the head that is ready."""

    def __init__(
        self,
        send: Callable[[int, int], object],
        send_many: Callable[[list[tuple[int, int]]], object] | None = None,
    ) -> None:
        self._send = send
        self._send_many = send_many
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
            self._drain()

    def release_many(self, slots: Iterable[AckSlot]) -> None:
        """Acknowledge every slot of ``slots`` (those still pending), then send what the order now
        allows at once (through ``send_many`` when there is one and more than one is ready): the same
        acknowledgements, in the same order, as :meth:`release` on each in turn, in fewer writes."""
        with self._lock:
            for slot in slots:
                if slot.state == _PENDING:
                    slot.state = _ACK
            self._drain()

    def _drain(self) -> None:
        """Send (or pass over) the released slots at the head, in order, through ``send_many`` when
        more than one is ready; the caller holds the lock."""
        slots = self._slots
        ready: list[tuple[int, int]] = []
        while slots and slots[0].state != _PENDING:
            head = slots.popleft()
            if head.state == _ACK:
                ready.append((head.mid, head.qos))
            else:
                self.skipped += 1
        if self._send_many is not None and len(ready) > 1:
            self._send_many(ready)
        else:
            for mid, qos in ready:
                self._send(mid, qos)
        self.sent += len(ready)

    def forget(self) -> None:
        """Drop every slot (the connection was lost: the broker redelivers what was not acknowledged,
        and acknowledging an old packet id on the new connection would acknowledge another message)."""
        with self._lock:
            for slot in self._slots:
                slot.state = _SKIP
            self.skipped += len(self._slots)
            self._slots.clear()
