"""The bridge's reports to the manager: task status reports, events and state vectors, queued for
the broker, with stable ids and the set kept until the broker acknowledges them.

Ids are stable where a repeat must be recognised: the same report of the same task always has the
same id (:meth:`Reports.report_id`), so a copy sent again after a restart is one report to the manager.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from mtrr_kg import protocol
from mtrr_kg.bridge.health import Severity
from mtrr_kg.bridge.state import BridgeState, TaskRecord
from mtrr_kg.model import EventReport, StateVector, TaskStatus, TaskStatusReport


@dataclass(frozen=True)
class Outgoing:
    """A protocol message for the broker; ``msg_id`` set for those kept until acknowledged."""

    topic: str
    payload: dict[str, Any]
    qos: int
    msg_id: str | None = None


class Reports:
    """What one bridge queues for the broker. ``state.unacked`` holds every report not yet
    acknowledged (saved with the bridge's state file); ``wall`` gives the reports' time."""

    def __init__(self, codename: str, run_id: str, state: BridgeState, wall: Callable[[], datetime]) -> None:
        self.codename = codename
        self.run_id = run_id
        self.state = state
        self.wall = wall
        #: Messages to publish, in order.
        self.queue: list[Outgoing] = []
        self._n = 0

    def take(self) -> list[Outgoing]:
        """The messages to publish, in order (and forget them)."""
        out, self.queue = self.queue, []
        return out

    def report_id(self, rec: TaskRecord, what: str, progress: float) -> str:
        """The same report of the same task always has the same id (a repeat after a restart is one)."""
        digest = hashlib.sha1(rec.key.encode()).hexdigest()[:12]
        return f"{self.codename}-{digest}-{what}-{progress:g}"

    def next_id(self) -> str:
        """A fresh id of this run, for a message no repeat has to match."""
        self._n += 1
        return f"{self.codename}-{self.run_id}-{self._n}"

    def status(self, rec: TaskRecord, status: TaskStatus, progress: float, reason: str | None) -> None:
        """A task status report (``reason``, cut to the protocol's length, in its extra field)."""
        msg_id = self.report_id(rec, status.value, progress)
        report = TaskStatusReport(self.codename, rec.mission, rec.task, status, self.wall(), msg_id, progress)
        payload = protocol.status_message(report)
        if reason is not None:
            payload["reason"] = reason[: protocol.MAX_TEXT_LENGTH]
        self.publish(protocol.status_topic(self.codename), payload, msg_id)

    def event(self, kind: str, severity: Severity, text: str, msg_id: str | None) -> None:
        """An event report (a fresh id when ``msg_id`` is None)."""
        msg_id = msg_id or self.next_id()
        report = EventReport(
            self.codename, self.wall(), kind, severity, text[: protocol.MAX_TEXT_LENGTH], msg_id
        )
        self.publish(protocol.events_topic(self.codename), protocol.event_message(report), msg_id)

    def publish(self, topic: str, payload: dict[str, Any], msg_id: str) -> None:
        """Queue a report kept until the broker acknowledges it."""
        self.state.unacked[msg_id] = (topic, payload)
        self.queue.append(Outgoing(topic, payload, 1, msg_id))

    def state_vector(self, vector: StateVector) -> None:
        """Queue a state vector (not kept: the next one supersedes it)."""
        self.queue.append(
            Outgoing(
                protocol.state_topic(self.codename), protocol.state_message(vector), protocol.QOS["state"]
            )
        )
