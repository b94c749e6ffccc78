"""The MAVLink mission upload handshake, ground-station side (mavlink.io, Mission Protocol).

    bridge                         vehicle
    MISSION_COUNT(n)        →
                            ←      MISSION_REQUEST_INT(0)
    MISSION_ITEM_INT(0)     →
                            ←      MISSION_REQUEST_INT(1) …
    MISSION_ITEM_INT(n-1)   →
                            ←      MISSION_ACK(MAV_MISSION_ACCEPTED, or an error)

:class:`MissionUpload` is a pure state machine: :meth:`~MissionUpload.start`,
:meth:`~MissionUpload.handle` and :meth:`~MissionUpload.tick` take the time (seconds, any monotonic
clock) and return the messages to send; nothing here touches a socket. Timeouts and retries follow
the protocol: when no answer comes within ``timeout`` the last message is sent again (the vehicle
answers a repeated MISSION_COUNT or item again), at most ``retries`` times in a row; a lost
MISSION_ITEM_INT is thus recovered either by the vehicle re-requesting it or by this side repeating
it. A MISSION_ACK with an error ends the upload as failed, with the MAV_MISSION_RESULT in the reason.
The deprecated MISSION_REQUEST is answered like MISSION_REQUEST_INT.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from pymavlink.dialects.v20 import common as mavlink2

from mtrr_kg.bridge.items import MissionItem

UploadState = Literal["idle", "counting", "items", "accepted", "failed"]


def mission_result_name(value: int) -> str:
    """``MAV_MISSION_…`` name of a MISSION_ACK type (the number when unknown)."""
    entry = mavlink2.enums["MAV_MISSION_RESULT"].get(value)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {value}"


@dataclass
class MissionUpload:
    """One upload of ``items`` to ``(target_system, target_component)``, encoded with ``mav``."""

    mav: mavlink2.MAVLink
    target_system: int
    target_component: int
    items: Sequence[MissionItem]
    timeout: float = 1.5
    retries: int = 5
    state: UploadState = "idle"
    reason: str | None = None
    #: Messages sent again after a timeout, over the whole upload.
    resent: int = 0
    #: Item requests answered (a re-requested item counts again).
    items_sent: int = 0
    started_at: float | None = None
    finished_at: float | None = None
    _last: Any = field(default=None, repr=False)
    _deadline: float = 0.0
    _attempts: int = 0
    _highest: int = -1

    @property
    def done(self) -> bool:
        return self.state in ("accepted", "failed")

    @property
    def elapsed(self) -> float | None:
        """Seconds from MISSION_COUNT to the final MISSION_ACK (or the failure)."""
        if self.started_at is None or self.finished_at is None:
            return None
        return self.finished_at - self.started_at

    def start(self, now: float) -> list[Any]:
        """Begin: the MISSION_COUNT to send."""
        if self.state != "idle":
            raise RuntimeError(f"upload already {self.state}")
        if not self.items:
            raise ValueError("a mission upload needs at least one item")
        self.state, self.started_at = "counting", now
        msg = self.mav.mission_count_encode(
            self.target_system, self.target_component, len(self.items), mavlink2.MAV_MISSION_TYPE_MISSION
        )
        return self._send(msg, now)

    def handle(self, msg: Any, now: float) -> list[Any]:
        """A message from the vehicle; returns what to send (other messages are ignored)."""
        if self.done or self.state == "idle":
            return []
        kind = msg.get_type()
        if getattr(msg, "mission_type", 0) != mavlink2.MAV_MISSION_TYPE_MISSION:
            return []
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if msg.target_system not in (0, self.mav.srcSystem):
                return []
            seq = int(msg.seq)
            if not 0 <= seq < len(self.items):
                return []  # a stray request (another transaction's): not ours to answer
            self.state = "items"
            self._highest = max(self._highest, seq)
            self._attempts = 0
            self.items_sent += 1
            item = self.items[seq].encode(self.mav, self.target_system, self.target_component, seq)
            return self._send(item, now)
        if kind == "MISSION_ACK":
            if msg.target_system not in (0, self.mav.srcSystem):
                return []
            if msg.type == mavlink2.MAV_MISSION_ACCEPTED:
                if self._highest < len(self.items) - 1:
                    self._fail(
                        now,
                        f"MISSION_ACK MAV_MISSION_ACCEPTED before item {self._highest + 1} of "
                        f"{len(self.items)} was requested",
                    )
                else:
                    self.state, self.finished_at = "accepted", now
            else:
                self._fail(now, f"MISSION_ACK {mission_result_name(int(msg.type))} ({int(msg.type)})")
        return []

    def tick(self, now: float) -> list[Any]:
        """Time passes: the repeat of the last message when its answer is late, or the failure."""
        if self.done or self.state == "idle" or now < self._deadline:
            return []
        if self._attempts >= self.retries:
            waited = (
                "MISSION_REQUEST_INT" if self.state == "counting" else "MISSION_REQUEST_INT or MISSION_ACK"
            )
            after = "MISSION_COUNT" if self.state == "counting" else f"MISSION_ITEM_INT {self._highest}"
            self._fail(
                now,
                f"no {waited} after {after}: {self.retries + 1} tries, {self.timeout:g} s each",
            )
            return []
        self._attempts += 1
        self.resent += 1
        return self._send(self._last, now)

    def _send(self, msg: Any, now: float) -> list[Any]:
        self._last = msg
        self._deadline = now + self.timeout
        return [msg]

    def _fail(self, now: float, reason: str) -> None:
        self.state, self.reason, self.finished_at = "failed", reason, now
