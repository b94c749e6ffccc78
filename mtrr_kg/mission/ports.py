"""Every side effect the mission rooms may cause, injected as one bundle: :class:`Ports`.

The rooms never build a store, a writer or a transport, never read the system's time and never
decide where a notification goes: the station (:mod:`mtrr_kg.station`) or a test hands them in.
Notifications, committed state vectors and changed task states go to the observers registered on
:class:`Observers` — the history and the operator topic are two notification sinks among others
(:func:`history_sink`, :func:`transport_sink`), the web console a third — so adding a face never
touches the core.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from typing import Any

from mtrr_kg import protocol
from mtrr_kg.clock import Clock, FutureStamps, Monotonic, utcnow
from mtrr_kg.gate import ReportGate
from mtrr_kg.inference import InferenceEngine
from mtrr_kg.limits import Limits
from mtrr_kg.mission.state import Adaptation, Mode
from mtrr_kg.model import Notification, StateVector
from mtrr_kg.registry import AvailabilityPolicy
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter
from mtrr_kg.timing import TimingLedger
from mtrr_kg.transport.base import Transport

#: Receives every notification, in the order they are made; must be quick (called under the lock).
NotificationSink = Callable[[Notification], None]


def history_sink(history: History) -> NotificationSink:
    """The sink that records each notification in ``history`` (the journal of record)."""
    return history.append_notification


def transport_sink(transport: Transport) -> NotificationSink:
    """The sink that publishes each notification on the operator topic (QoS 1)."""

    def publish(n: Notification) -> None:
        transport.publish(protocol.NOTIFICATIONS, protocol.notification_message(n), qos=1)

    return publish


@dataclass
class Observers:
    """Who is told what the core did: notifications (history, operator topic, console, logs),
    committed state vectors and changed task states (the console's live view). Each is called under
    the manager's lock, on the thread that caused it: quick, and raising only what the caller should
    see (a history sink that fails fails the activity, as a failed commit does)."""

    notifications: list[NotificationSink] = field(default_factory=list)
    #: Each group of state vectors once committed to history.
    vectors: list[Callable[[list[StateVector]], None]] = field(default_factory=list)
    #: ``mission_id`` after task states of that mission changed in memory.
    tasks: list[Callable[[str], None]] = field(default_factory=list)

    def vectors_committed(self, vectors: list[StateVector]) -> None:
        for observer in self.vectors:
            observer(vectors)

    def tasks_changed(self, mission_id: str) -> None:
        for observer in self.tasks:
            observer(mission_id)


@dataclass
class Notifier:
    """Makes a notification, stamped on the manager's clock, and hands it to every sink in order."""

    clock: Clock
    observers: Observers

    def __call__(
        self, kind: str, mission: str | None, vehicle: str | None, detail: Mapping[str, Any]
    ) -> Notification:
        n = Notification(self.clock(), mission, vehicle, kind, dict(detail))
        for sink in self.observers.notifications:
            sink(n)
        return n


@dataclass
class Settings:
    """The manager's policies (set by the station; some may change while it runs)."""

    mode: Mode = "task"
    adaptation: Adaptation = "notify"
    #: The start's availability check (None: no check).
    availability: AvailabilityPolicy | None = None
    #: State vectors group-committed together (1 = each committed as it arrives).
    intake_batch: int = 1
    #: Reports of codenames not in the registry: refused (default) or announced (mtrr_kg/gate.py).
    accept_unregistered: bool = False
    #: When True, a store failure inside a transport handler propagates to the transport, so an
    #: MQTT message is left unacknowledged and redelivered (``mtrr serve``); otherwise it is logged.
    propagate_store_errors: bool = False


@dataclass
class Ports:
    """The bundle of side effects and settings the rooms work through.

    ``locked`` is the manager's lock (a context manager factory; none by default, for a test of a
    room without threads): what another thread runs later (a transport's ``on_sent``) takes it
    through :meth:`guarded`.
    """

    graph: GraphStore
    history: History
    transport: Transport
    writer: GraphWriter
    limits: Limits
    gate: ReportGate
    inference: InferenceEngine
    clock: Clock = utcnow
    monotonic: Monotonic = time.monotonic
    observers: Observers = field(default_factory=Observers)
    settings: Settings = field(default_factory=Settings)
    ledger: TimingLedger = field(default_factory=TimingLedger)
    #: Reports stamped too far ahead of :attr:`clock` (mtrr_kg/clock.py): flagged and counted.
    future_stamps: FutureStamps = field(default_factory=FutureStamps)
    locked: Callable[[], AbstractContextManager[object]] = nullcontext
    notify: Notifier = field(init=False)

    def __post_init__(self) -> None:
        self.notify = Notifier(lambda: self.clock(), self.observers)  # the clock as set now

    def guarded(self, fn: Callable[[], None]) -> Callable[[], None]:
        """``fn`` made to run under :attr:`locked` (for callbacks run on another thread)."""

        def run() -> None:
            with self.locked():
                fn()

        return run
