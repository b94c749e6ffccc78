"""The hand-over rig of tests/test_crash_handover.py and tests/test_handover_failures.py: an in-process
bus that acknowledges as MQTT does (:class:`BrokerLikeBus`), a manager on it with its stores
(:class:`Rig`), and the ways those tests hold or break the history's commit."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from mtrr_kg import protocol
from mtrr_kg.errors import StoreError
from mtrr_kg.manager import MissionManager
from mtrr_kg.model import TaskState
from mtrr_kg.plan import read_rdf
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History, HistoryBatch
from mtrr_kg.testing import FakeClock
from mtrr_kg.testing.fleet import ScriptedFleet
from mtrr_kg.transport.base import AckToken, Handler, Subscription
from mtrr_kg.transport.inprocess import InProcessBus
from tests.conftest import EXAMPLES

FLEET = EXAMPLES / "fleet.ttl"
RELAY = EXAMPLES / "plan-relay.ttl"


class Token:
    """The acknowledgement of one delivered report, logged as the broker would see it."""

    def __init__(self, bus: BrokerLikeBus, msg_id: str) -> None:
        self.bus, self.msg_id = bus, msg_id

    def ack(self) -> None:
        if self.bus.alive:  # a dead manager sends no PUBACK
            self.bus.events.append(f"ack {self.msg_id}")
            self.bus.acked.add(self.msg_id)

    def abandon(self) -> None:
        self.bus.events.append(f"abandon {self.msg_id}")


class BrokerLikeBus(InProcessBus):
    """The in-process bus with MQTT's acknowledgements: task messages' ``on_sent`` wait for
    :meth:`puback`; a task status report's handler may defer its acknowledgement; one not deferred
    is acknowledged when its handler returns. :attr:`status` keeps every report delivered, so that
    :meth:`redeliver` can hand the unacknowledged ones to a restarted manager."""

    def __init__(self) -> None:
        super().__init__()
        self.alive = True
        self.events: list[str] = []
        self.acked: set[str] = set()
        self.unsent: list[Callable[[], None]] = []
        self.status: dict[str, bytes] = {}
        self._current: str | None = None
        self._deferred = False

    def publish(
        self,
        topic: str,
        payload: Mapping[str, Any] | bytes,
        qos: int = 1,
        on_sent: Callable[[], None] | None = None,
    ) -> None:
        if topic.endswith("/tasks") and on_sent is not None:
            self.events.append(f"publish {json.loads(self._encoded(payload))['task'].rsplit('/', 1)[-1]}")
            self.unsent.append(on_sent)
            on_sent = None
        super().publish(topic, payload, qos, on_sent)

    @staticmethod
    def _encoded(payload: Mapping[str, Any] | bytes) -> bytes:
        return payload if isinstance(payload, bytes) else json.dumps(payload).encode()

    def subscribe(self, pattern: str, handler: Handler, qos: int = 1) -> Subscription:
        if pattern != protocol.ALL_TASK_STATUS:
            return super().subscribe(pattern, handler, qos)

        def delivering(topic: str, data: bytes) -> None:
            msg_id = str(json.loads(data)["msg_id"])
            self.status.setdefault(msg_id, data)
            self._current, self._deferred = msg_id, False
            try:
                handler(topic, data)
            finally:
                self._current = None
            if not self._deferred:
                Token(self, msg_id).ack()

        return super().subscribe(pattern, delivering, qos)

    def defer_ack(self) -> AckToken | None:
        if self._current is None:
            return None
        self._deferred = True
        return Token(self, self._current)

    def puback(self) -> None:
        """The broker acknowledges every task published so far."""
        callbacks, self.unsent = self.unsent, []
        for callback in callbacks:
            callback()

    def crash(self) -> None:
        """The manager dies: its pending callbacks and acknowledgements never happen."""
        self.alive = False
        self.unsent = []
        self._queue.clear()

    def redeliver(self) -> None:
        """After the restart, the broker delivers every report not acknowledged again, in order."""
        self.alive = True
        for msg_id, data in self.status.items():
            if msg_id not in self.acked:
                vehicle = json.loads(data)["vehicle"]
                self.publish(protocol.status_topic(vehicle), data)
        self.pump()


@dataclass
class Rig:
    folder: Path
    graph: GraphStore = field(init=False)
    history: History = field(init=False)
    bus: BrokerLikeBus = field(default_factory=BrokerLikeBus)
    manager: MissionManager = field(init=False)
    fleet: ScriptedFleet = field(init=False)
    #: The managers' monotonic clock (seconds): the tick commits a held report once it is due.
    mono: float = 0.0

    def __post_init__(self) -> None:
        self.graph = open_graph_store("memory:")
        self.history = History(f"sqlite:///{self.folder / 'history.sqlite'}")
        self.fleet = ScriptedFleet(self.bus)
        self.manager = self._manager()
        self.manager.load_fleet(read_rdf(FLEET))

    def _manager(self) -> MissionManager:
        manager = MissionManager(
            self.graph, self.history, self.bus, clock=FakeClock(), monotonic=lambda: self.mono
        )
        manager.attach()
        return manager

    def restart(self) -> None:
        """Kill -9, then a new manager on the same stores, restored; then the broker's redelivery."""
        self.bus.crash()
        self.manager.detach()
        self.manager = self._manager()
        self.manager.restore()
        self.bus.pump()
        self.bus.redeliver()

    def sent(self, codename: str) -> list[str]:
        return [t["task"].rsplit("/", 1)[-1] for t in self.fleet[codename].tasks]

    def reports(self) -> list[str]:
        return [r.report.msg_id for r in self.history.status_reports("relay")]

    def dispatched(self) -> list[str]:
        return [d.task.task.rsplit("/", 1)[-1] for d in self.history.dispatches("relay")]

    def state(self, task: str) -> TaskState:
        states = self.history.task_states("relay")
        return next(s for iri, s in states.items() if iri.endswith("/" + task))

    def close(self) -> None:
        self.history.close()
        self.graph.close()


def started_relay(folder: Path) -> Rig:
    """A rig whose relay mission started and whose first tasks went out (the broker acknowledged
    them); the bus's events are cleared. The caller closes it."""
    r = Rig(folder)
    r.manager.start_mission(RELAY)
    r.bus.puback()
    r.bus.pump()
    r.bus.events.clear()
    return r


def take_the_history_down(
    rig: Rig, monkeypatch: pytest.MonkeyPatch, error: type[StoreError] = StoreError
) -> Callable[[], AbstractContextManager[HistoryBatch]]:
    """Every commit of the rig's history fails with ``error`` from now on; returns the real
    ``batch``, for the test to put back."""
    batch = rig.history.batch

    def down() -> Any:
        raise error("history unreachable")

    monkeypatch.setattr(rig.history, "batch", down)
    return batch


@dataclass
class HeldCommit:
    """The PUBACK under way on a thread of its own, its commit held until :attr:`release` is set."""

    broker: threading.Thread
    entered: threading.Event
    release: threading.Event


def hold_the_puback_commit(rig: Rig, monkeypatch: pytest.MonkeyPatch, *, in_the_batch: bool) -> HeldCommit:
    """Starts the broker's PUBACK on a thread named "puback" whose commit stops (and sets
    :attr:`HeldCommit.entered`) until released: inside the history's transaction with
    ``in_the_batch`` (an fsync that takes its time), before it otherwise (claimed, not yet written).
    Commits on other threads go through."""
    batch = rig.history.batch
    entered, release = threading.Event(), threading.Event()

    def wait_if_puback() -> None:
        if threading.current_thread().name == "puback":
            entered.set()
            assert release.wait(10)

    @contextmanager
    def slow() -> Iterator[Any]:
        if not in_the_batch:
            wait_if_puback()
        with batch() as b:
            if in_the_batch:
                wait_if_puback()
            yield b

    monkeypatch.setattr(rig.history, "batch", slow)
    broker = threading.Thread(target=rig.bus.puback, name="puback")
    broker.start()
    return HeldCommit(broker, entered, release)
