"""The mission manager's front: one lock, today's public API, each activity delegated to its room.

:class:`MissionManager` holds the state (:class:`~.state.Book`) and the ports
(:class:`~.ports.Ports`) and nothing else of its own: every method takes the lock and calls one
room function — :mod:`.start`, :mod:`.dispatch`, :mod:`.reports`, :mod:`.control`,
:mod:`.proposals` and :mod:`.changes` (adaptation), :mod:`.restore`, :mod:`.fleet`,
:mod:`.events`. What runs after a mission ended (the final flush and the rules, by default
:func:`final_flush`) is a hook run once the lock is released.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path
from typing import Any, Generic, TypeVar

from rdflib import Graph

from mtrr_kg import protocol
from mtrr_kg.clock import Clock, FutureStamps, Monotonic, utcnow
from mtrr_kg.errors import ConfigError, StoreError
from mtrr_kg.gate import ReportGate
from mtrr_kg.inference import EventChange, InferenceConfig, InferenceEngine
from mtrr_kg.limits import LimitExceeded, Limits
from mtrr_kg.mission import changes, control, events, fleet, handover, proposals, reports, restore, start
from mtrr_kg.mission.ports import NotificationSink, Observers, Ports, Settings, history_sink, transport_sink
from mtrr_kg.mission.start import StartResult
from mtrr_kg.mission.state import ADAPTATION_POLICIES, Adaptation, Book, MissionRuntime, Mode
from mtrr_kg.model import EventReport, Notification, StateVector, TaskStatusReport, Vehicle
from mtrr_kg.registry import AvailabilityPolicy, AvailabilityTracker, Transition
from mtrr_kg.start_check import precheck, read_start_input
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter
from mtrr_kg.timing import TimingLedger
from mtrr_kg.transport.base import AckToken, Subscription, Transport

log = logging.getLogger("mtrr_kg.manager")

T = TypeVar("T")
#: What runs once a mission ended, outside the lock: ``hook(manager, mission_id)``.
MissionEndHook = Callable[["MissionManager", str], None]


def final_flush(manager: MissionManager, mission_id: str) -> None:
    """The end hook ``mtrr serve`` and the default manager install: commit held vectors and persist
    timings, flush the graph writer and run the event rules (a graph that refuses the rules is
    logged; the next :meth:`MissionManager.infer` retries)."""
    with manager._locked():
        reports.flush_intake(manager.book, manager.ports)
        control.persist_timings(manager.ports)
    manager.writer.flush()
    try:
        manager.infer(flush=False)
    except StoreError as exc:
        log.error("event rules failed after mission %r ended: %s", mission_id, exc)


class _Alias(Generic[T]):
    """An attribute of the front that is a name for one field of its book, ports or settings
    (``manager.intake_batch`` is ``ports.settings.intake_batch``): kept so callers and tests that
    read or set the manager's attributes go on working."""

    def __init__(self, path: str) -> None:
        self.path = path.split(".")

    def _owner(self, obj: MissionManager) -> Any:
        owner: Any = obj
        for name in self.path[:-1]:
            owner = getattr(owner, name)
        return owner

    def __get__(self, obj: MissionManager | None, objtype: type | None = None) -> T:
        if obj is None:
            return self  # type: ignore[return-value]
        value: T = getattr(self._owner(obj), self.path[-1])
        return value

    def __set__(self, obj: MissionManager, value: T) -> None:
        setattr(self._owner(obj), self.path[-1], value)


class MissionManager:
    """The mission manager. Thread-safe: every activity holds one lock, so transport threads and
    operator calls may interleave; each activity is short (no blocking I/O but the stores).

    Args:
        graph: the graph store (plans, fleet, observations).
        history: the relational history (journal of record).
        transport: the bus to vehicles and operator.
        writer: the batched graph writer fed from history; when None, the manager builds one that a
            caller drives with ``writer.pump()``/``flush()`` (tests) or ``start()`` (serve).
        mode: default assignment mode, ``task`` (one task at a time, the trial's mode) or ``full``.
        clock: the wall clock (tests pass a fake one); ``monotonic``: the interval clock.
        availability: when given, a start first checks that every assigned vehicle is available
            (docs/fleet.md) with this policy; None (default) starts without the check. Availability
            is tracked either way (``fleet_status``, ``vehicle_*`` notifications), with the default
            policy's windows when None.
        inference: thresholds of the event rules (:class:`~mtrr_kg.inference.InferenceConfig`);
            the rules run on :meth:`infer` and after a mission's end (:func:`final_flush`).
        adaptation: the policy for the remaining work of a vehicle that fails, loses contact
            (an inferred mtrr:LostContact) or is aborted: ``notify`` (default) proposes a capable
            free vehicle, which the operator accepts with :meth:`reassign`; ``auto`` reassigns at
            once and notifies; ``off`` leaves it undone (docs/adaptation.md).
        accept_unregistered: accept reports of vehicles the registry does not know, each announced
            once (``vehicle_announced``); by default they are refused (mtrr_kg/gate.py).
        limits: message size, plan size and per-vehicle report rate (mtrr_kg/limits.py); by default
            no rate limit (in-process runs step faster than real time; ``mtrr serve`` sets its own).
        future_stamps: how far ahead of :attr:`clock` a report may be stamped (mtrr_kg/clock.py).
        sinks: where notifications go, in order; None (default) means the history, then the
            operator topic of ``transport`` (:func:`~.ports.history_sink`, :func:`~.ports.transport_sink`).
        mission_end: what runs once a mission ended, outside the lock; None (default) means
            :func:`final_flush` (commit held vectors, persist timings, flush the graph, run the rules).
        vehicle_iris: the codename → vehicle IRI map a given ``writer`` resolves vehicles with; the
            manager keeps it up to date as its registry (a new one when None).
    """

    missions: _Alias[dict[str, MissionRuntime]] = _Alias("book.missions")
    fleet: _Alias[dict[str, Vehicle]] = _Alias("book.fleet")
    codename_iris: _Alias[dict[str, str]] = _Alias("book.codename_iris")
    registry: _Alias[AvailabilityTracker] = _Alias("book.registry")
    _fleet_graph: _Alias[Graph] = _Alias("book.fleet_graph")
    _vehicle_mission: _Alias[dict[str, str]] = _Alias("book.vehicle_mission")
    _waits: _Alias[list[Any]] = _Alias("book.waits")
    _intake: _Alias[list[tuple[StateVector, str | None, AckToken | None]]] = _Alias("book.intake")
    graph: _Alias[GraphStore] = _Alias("ports.graph")
    history: _Alias[History] = _Alias("ports.history")
    transport: _Alias[Transport] = _Alias("ports.transport")
    writer: _Alias[GraphWriter] = _Alias("ports.writer")
    clock: _Alias[Clock] = _Alias("ports.clock")
    limits: _Alias[Limits] = _Alias("ports.limits")
    gate: _Alias[ReportGate] = _Alias("ports.gate")
    inference: _Alias[InferenceEngine] = _Alias("ports.inference")
    ledger: _Alias[TimingLedger] = _Alias("ports.ledger")
    future_stamps: _Alias[FutureStamps] = _Alias("ports.future_stamps")
    mode: _Alias[Mode] = _Alias("ports.settings.mode")
    adaptation: _Alias[Adaptation] = _Alias("ports.settings.adaptation")
    availability: _Alias[AvailabilityPolicy | None] = _Alias("ports.settings.availability")
    intake_batch: _Alias[int] = _Alias("ports.settings.intake_batch")
    accept_unregistered: _Alias[bool] = _Alias("ports.settings.accept_unregistered")
    propagate_store_errors: _Alias[bool] = _Alias("ports.settings.propagate_store_errors")

    def __init__(
        self,
        graph: GraphStore,
        history: History,
        transport: Transport,
        *,
        writer: GraphWriter | None = None,
        mode: Mode = "task",
        clock: Clock = utcnow,
        monotonic: Monotonic = time.monotonic,
        availability: AvailabilityPolicy | None = None,
        inference: InferenceConfig | None = None,
        adaptation: Adaptation = "notify",
        accept_unregistered: bool = False,
        limits: Limits | None = None,
        future_stamps: FutureStamps | None = None,
        sinks: Sequence[NotificationSink] | None = None,
        mission_end: MissionEndHook | None = None,
        vehicle_iris: dict[str, str] | None = None,
    ) -> None:
        if adaptation not in ADAPTATION_POLICIES:
            raise ConfigError(
                f"adaptation policy {adaptation!r}: expected one of {', '.join(ADAPTATION_POLICIES)}"
            )
        self.book = Book(
            codename_iris=vehicle_iris if vehicle_iris is not None else {},
            registry=AvailabilityTracker(availability),
        )
        # No replay yet: restore() replays once the registry is loaded, so that entries journaled
        # without a vehicle IRI (older ones) name registered vehicles by their fleet IRI.
        if writer is None:
            writer = GraphWriter(history, graph, vehicle_iris=self.book.codename_iris, replay=False)
        # No rate limit by default: in-process runs (demo, tests) step faster than real time;
        # ``mtrr serve``, where real vehicles connect, sets its own (500 reports/s by default).
        limits = limits if limits is not None else Limits(max_report_rate=0)
        settings = Settings(mode, adaptation, availability, accept_unregistered=accept_unregistered)
        self.ports = Ports(
            graph,
            history,
            transport,
            writer,
            limits,
            self._gate(limits, accept_unregistered, monotonic),
            InferenceEngine(graph, inference),
            clock=clock,
            monotonic=monotonic,
            observers=Observers(
                list(sinks) if sinks is not None else [history_sink(history), transport_sink(transport)]
            ),
            settings=settings,
            future_stamps=future_stamps if future_stamps is not None else FutureStamps(),
            locked=self._locked,
        )
        self._subs: list[Subscription] = []
        self._lock = threading.RLock()
        self._depth = 0  # nesting of _locked() on the thread holding the lock
        self._mission_end: MissionEndHook = mission_end if mission_end is not None else final_flush

    def _gate(self, limits: Limits, accept_unregistered: bool, monotonic: Monotonic) -> ReportGate:
        return ReportGate(limits, self._knows, accept_unregistered=accept_unregistered, clock=monotonic)

    def _knows(self, codename: str) -> bool:
        return self.book.knows(codename)

    @contextmanager
    def _locked(self) -> Iterator[None]:
        """The manager's lock; when the outermost holder leaves, the end hook of each mission that
        ended meanwhile runs (after the lock is released, on this thread)."""
        with self._lock:
            self._depth += 1
            try:
                yield
            finally:
                self._depth -= 1
            ended: list[str] = []
            if self._depth == 0 and self.book.ended:
                ended, self.book.ended = self.book.ended, []
        for mission_id in ended:
            self._mission_end(self, mission_id)

    # ------------------------------------------------------------------ wiring
    def attach(self) -> None:
        """Subscribe to every vehicle's reports. Reports from vehicles in no active mission still
        arrive (state vectors are stored; task reports are refused with a reason)."""
        if self._subs:
            return
        self._subs = [
            self.transport.subscribe(protocol.ALL_TASK_STATUS, self.on_task_status, qos=1),
            self.transport.subscribe(protocol.ALL_STATE, self.on_state, qos=protocol.QOS["state"]),
            self.transport.subscribe(protocol.ALL_EVENTS, self.on_event, qos=1),
        ]

    def detach(self, *, keep_session: bool = False) -> None:
        """Stop taking reports; ``keep_session`` leaves the broker subscriptions in place (shutdown)."""
        for sub in self._subs:
            self.transport.unsubscribe(sub, keep_session=keep_session)
        self._subs = []

    def observe(self, callback: Callable[[Notification], None]) -> None:
        """Call ``callback`` with every notification sent to the operator (displays, tests): one
        more sink, after those given at construction."""
        self.ports.observers.notifications.append(callback)

    def observe_vectors(self, callback: Callable[[list[StateVector]], None]) -> None:
        """Call ``callback`` with each group of state vectors once committed to history (under the
        manager's lock, on the intake's thread: it must be quick and must not raise)."""
        self.ports.observers.vectors.append(callback)

    def observe_tasks(self, callback: Callable[[str], None]) -> None:
        """Call ``callback(mission_id)`` after task states of that mission changed in memory (a task
        report taken, a task dispatched, a reassignment applied), under the manager's lock; read the
        mission through :meth:`inspect`. Other changes (start, abort, pause) come as notifications."""
        self.ports.observers.tasks.append(callback)

    def inspect(self, fn: Callable[[MissionManager], Any]) -> Any:
        """Run ``fn(self)`` under the manager's lock: a consistent read of the missions in memory."""
        with self._locked():
            return fn(self)

    def close(self) -> None:
        """Persist timings and flush the graph writer (shutdown)."""
        with self._locked():
            self._settle()
            reports.flush_intake(self.book, self.ports)
            control.persist_timings(self.ports)
            self.writer.flush()

    # ------------------------------------------------------------------ fleet
    def load_fleet(self, fleet_graph: Graph) -> dict[str, Vehicle]:
        """Register vehicle descriptions (validated by the fleet shapes) and store them in the fleet
        graph. Returns the vehicles read. Raises :class:`MissionRefused` when the fleet is invalid."""
        with self._locked():
            return fleet.load_fleet(self.book, self.ports, fleet_graph)

    def load_registry(self) -> dict[str, Vehicle]:
        """Reload the registry from the fleet graph (on start-up, by :meth:`restore`): every vehicle
        described there is known again, so plans may name it without a fleet. Returns the vehicles."""
        with self._locked():
            return fleet.load_registry(self.book, self.ports)

    def registered(self, codename: str) -> Vehicle:
        """The registry's vehicle ``codename``; MissionError naming the known ones when unknown."""
        with self._locked():
            return fleet.registered(self.book, codename)

    def remove_vehicle(self, codename: str) -> Vehicle:
        """Remove a vehicle from the registry (fleet graph and memory); returns its record.

        Raises :class:`MissionError` when it is unknown, or in an active mission or a pending start
        (abort its plan first)."""
        with self._locked():
            return fleet.remove_vehicle(self.book, self.ports, codename)

    def fleet_list(self) -> list[dict[str, Any]]:
        """Every registered vehicle: codename, type, capabilities, planning level, last seen,
        availability (evaluated now) and active mission."""
        with self._locked():
            return fleet.fleet_list(self.book, self.ports)

    def fleet_show(self, codename: str) -> dict[str, Any]:
        """One vehicle's registry entry, with its outstanding request and its description (Turtle)."""
        with self._locked():
            return fleet.fleet_show(self.book, self.ports, codename)

    def fleet_status(
        self, *, refresh: bool = False, on_done: Callable[[list[dict[str, Any]]], None] | None = None
    ) -> list[dict[str, Any]] | None:
        """Availability of every registered vehicle now (the rows of :meth:`fleet_list`).

        With ``refresh``, every vehicle that is not available is asked for a fresh state
        (``REPORT_STATE``); if any was asked and ``on_done`` is given, returns None and calls
        ``on_done`` with the rows once all of them answered or the request timeout passed (on
        :meth:`tick`). Never blocks."""
        with self._locked():
            return fleet.fleet_status(self.book, self.ports, refresh=refresh, on_done=on_done)

    def request_state(self, codenames: Iterable[str], mission_id: str | None = None) -> None:
        """Ask each vehicle for a state vector now: ``REPORT_STATE`` on its control topic, with
        ``mission_id`` (default: its active mission, else ``"-"``); its request timeout starts."""
        with self._locked():
            fleet.request_state(self.book, self.ports, codenames, mission_id)

    def tick(self, now: datetime | None = None) -> list[Transition]:
        """Let time pass (``mtrr serve`` calls it every 50 ms; tests with their clock's time): notify
        every availability change (available → stale, asked → unreachable) and resolve the waits
        whose vehicles all answered or whose deadline passed — a pending start completes or is
        refused here. Returns the transitions. Reports held for their hand-over a second or more (a
        late PUBACK, a failed commit) are committed here (:func:`~.handover.settle_due`)."""
        with self._locked():
            handover.settle_due(self.book, self.ports)
            now = now if now is not None else self.clock()
            return fleet.tick(self.book, self.ports, now)

    # ------------------------------------------------------------------ activity 1: start
    def start_mission(
        self,
        plan: Graph | str | Path,
        fleet: Graph | str | Path | None = None,
        *,
        mode: Mode | None = None,
        on_done: Callable[[StartResult], None] | None = None,
    ) -> StartResult:
        """Start a mission, in the seed's order: validate (shapes + preconditions), store coordinates,
        plan and vehicles in the graph (one commit) and in history, build a virtual vehicle per
        vehicle, route its reports, publish its first task (``task`` mode) or whole plan (``full``).

        ``plan`` and ``fleet`` are rdflib graphs, Turtle files (Path) or Turtle text (str). Without a
        fleet, the vehicles must be known from an earlier ``load_fleet`` or start. A refusal is
        returned (``accepted`` False, with reasons), never raised; unreadable input raises
        :class:`~mtrr_kg.errors.InputError`.

        With an :attr:`availability` policy, the start first checks every assigned vehicle
        (docs/fleet.md). When some is not available, the start does not wait: it asks those
        vehicles for a fresh state and returns a *pending* result (``pending`` names them). The
        start is then decided, without blocking anyone, when their answers arrive (on the transport's
        thread) or when :meth:`tick` finds the request timeout passed: it starts (perhaps without the
        unavailable vehicles, under the ``drop`` policy) or is refused, and ``on_done`` is called with
        the final result. ``on_done`` is called only for a pending start.

        Reading the input within :attr:`limits` (bytes, triples, actions, list lengths; over one, the
        start is refused with a ``limit_exceeded`` notification) and validating it run before the
        manager's lock is taken (mtrr_kg/start_check.py): reports are served meanwhile.
        """
        try:
            plan_graph, fleet_graph = read_start_input(plan, fleet, self.limits)
        except LimitExceeded as exc:
            with self._locked():
                self.notify("limit_exceeded", None, None, {"limit": exc.limit, "reason": exc.message})
                return start.refused(self.ports, None, [exc.message], None)
        with self._locked():
            known, state = start.start_context(self.book, self.ports, fleet_graph)
        checked = precheck(plan_graph, known, state)
        with self._locked():
            return start.start(
                self.book, self.ports, plan_graph, fleet_graph, mode or self.mode, on_done, prechecked=checked
            )

    # ------------------------------------------------------------------ activities 2-4: reports
    def on_task_status(self, topic: str, payload: bytes) -> None:
        """Transport handler for ``mtrr/vehicles/{v}/task_status``; never raises."""
        reports.on_report(
            self.book, self.ports, topic, payload, protocol.parse_task_status, self.handle_task_status
        )

    def on_state(self, topic: str, payload: bytes) -> None:
        """Transport handler for ``mtrr/vehicles/{v}/state``; never raises."""
        reports.on_report(
            self.book, self.ports, topic, payload, protocol.parse_state_vector, self.handle_state_vector
        )

    def on_event(self, topic: str, payload: bytes) -> None:
        """Transport handler for ``mtrr/vehicles/{v}/events``; never raises."""
        reports.on_report(self.book, self.ports, topic, payload, protocol.parse_event, self.handle_event)

    def handle_task_status(self, report: TaskStatusReport) -> str:
        """Store a task status report and react: notify the operator of what matters, publish the
        vehicle's next task on COMPLETED, complete the mission when every vehicle plan is over.

        Returns what happened: ``accepted``, ``duplicate``, ``stale`` or ``refused``.
        """
        with self._locked():
            return reports.task_status(self.book, self.ports, report)

    def handle_state_vector(self, vector: StateVector) -> None:
        """Take a state vector: it is committed to history (acknowledged) and handed to the graph
        writer, which moves the vehicle's current state with its next flush.

        With ``intake_batch`` > 1, vectors are group-committed: held until that many arrived or
        :meth:`flush_intake` is called (the serve loop does every ``intake_delay`` seconds). A held
        vector is not yet durable, so when it arrived as a QoS 1 message its acknowledgement is taken
        from the transport (:meth:`~mtrr_kg.transport.base.Transport.defer_ack`) and sent only once the
        group commit that holds it returned; such vectors are also committed as soon as no further
        message waits behind them (the batch is then what arrived during the previous commit).
        A repeated ``msg_id`` is stored once.
        """
        with self._locked():
            reports.handle_state_vector(self.book, self.ports, vector)

    def flush_intake(self) -> int:
        """Commit the held state vectors, then acknowledge those that wait for it; returns how many
        were new."""
        with self._locked():
            return reports.flush_intake(self.book, self.ports)

    def handle_event(self, event: EventReport) -> bool:
        """Store a vehicle's event report and notify the operator. Returns False for a duplicate."""
        with self._locked():
            return reports.handle_event(self.book, self.ports, event)

    # ------------------------------------------------------------------ activity 5: abort, pause
    def abort(
        self, mission_id: str, vehicle: str | None = None, *, reason: str = "operator"
    ) -> dict[str, Any]:
        """Abort one vehicle's plan (``vehicle`` = codename; the others go on) or the whole mission:
        ABORT on each vehicle's control topic, states recorded; later reports for the aborted tasks
        dispatch nothing. Raises :class:`UnknownMission` / :class:`MissionError`."""
        with self._locked():
            handover.settle(self.book, self.ports)
            return control.abort(self.book, self.ports, mission_id, vehicle, reason)

    def pause(self, mission_id: str) -> dict[str, Any]:
        """Stop dispatching: reports are still stored; completed tasks wait for ``resume``."""
        with self._locked():
            handover.settle(self.book, self.ports)
            return control.pause(self.book, self.ports, mission_id)

    def resume(self, mission_id: str) -> dict[str, Any]:
        """Continue where the mission stopped: publish each vehicle's next task that waited."""
        with self._locked():
            handover.settle(self.book, self.ports)
            return control.resume(self.book, self.ports, mission_id)

    def status(self, mission_id: str | None = None) -> list[dict[str, Any]]:
        """Summaries of one mission or of every mission this manager runs or ran since it started,
        each with its open proposals, waiting tasks and open events (mtrr_kg/mission_status.py); one
        that ended before this manager started is summarized from the history (mtrr_kg/recorded.py)."""
        with self._locked():
            return control.status(self.book, self.ports, mission_id)

    # ------------------------------------------------------------------ adaptation (docs/adaptation.md)
    def reassign(
        self, mission_id: str, vehicle: str, *, to: str | None = None, decline: bool = False
    ) -> dict[str, Any]:
        """Accept (or ``decline``) the proposal to reassign the remaining work of ``vehicle``
        (codename) in ``mission_id``: to ``to`` (codename; any capable vehicle of the mission, busy or
        not: the work goes after its own), else to the proposed free vehicle.

        Returns ``{"mission", "changes": [...], "pending": [...]}``. Raises :class:`UnknownMission`,
        or :class:`MissionError` naming what is wrong (nothing proposed for it, ``to`` not capable,
        no capable vehicle free now), changing nothing.
        """
        from mtrr_kg.errors import MissionError

        with self._locked():
            handover.settle(self.book, self.ports)
            rt = control.runtime(self.book, self.ports, mission_id)
            if not rt.state.is_active:
                raise MissionError(f"mission {mission_id!r} is {rt.state.value}: nothing to reassign")
            return proposals.reassign(self.book, self.ports, rt, vehicle, to, decline)

    def edit_plan(
        self,
        mission_id: str,
        vehicle: str,
        kind: str,
        *,
        action: str | None = None,
        after: str | None = None,
        actions: Graph | str | Path | None = None,
    ) -> dict[str, Any]:
        """Edit the plan of ``vehicle`` (codename) in a running mission: ``insert`` the high-level
        ``actions`` (Turtle, with their low-level steps as in a plan) after ``after`` (default: after
        its last action), ``replace`` high-level ``action`` by them, or ``skip`` it.

        The plan after the edit is validated by the plan shapes before anything is written; an edit
        may not touch what the vehicle has started or finished. Returns the change's detail (with its
        ``number``). Raises :class:`MissionError` (with the shapes' explanation) or
        :class:`~mtrr_kg.errors.InputError` for unreadable Turtle, changing nothing.
        """
        from mtrr_kg.errors import MissionError

        with self._locked():
            handover.settle(self.book, self.ports)
            rt = control.runtime(self.book, self.ports, mission_id)
            if not rt.state.is_active:
                raise MissionError(
                    f"mission {mission_id!r} is {rt.state.value}: its plan can no longer change"
                )
            return changes.edit_plan(
                self.book, self.ports, rt, vehicle, kind, action=action, after=after, actions=actions
            )

    # ------------------------------------------------------------------ restart
    def restore(self) -> list[str]:
        """Reload the fleet registry from the fleet graph and every active (or paused) mission from
        history and the graph, and continue: a current task without a dispatch record is sent now.
        A mission that cannot be restored is skipped with a ``mission_restore_failed`` notification
        (mtrr_kg/recovery.py). Returns the restored mission ids."""
        with self._locked():
            restored = restore.restore(self.book, self.ports)
            reports.note_restored(self.book, restored)  # a lost hand-over's evidence (docs/protocol.md)
            return restored

    # ------------------------------------------------------------------ inferred events
    def infer(self, *, flush: bool = True) -> list[EventChange]:
        """Run the event rules over the graph now (the serve loop calls this on a timer; the manager
        also runs them after a mission's end). With ``flush``, held state vectors are committed and
        the graph writer flushed first, so the rules see every acknowledged report.

        Each event raised or cleared is notified to the operator (``event_inferred`` /
        ``event_cleared``, the class in ``detail``) and so recorded in history; returns them.
        Raises StoreError when the graph refuses (nothing is notified for what was not written).
        """
        with self._locked():
            if flush:
                reports.flush_intake(self.book, self.ports)
                self.writer.flush()
            scopes, now = events.scopes(self.book), self.clock()
        # The rules run outside the manager's lock (about a second for 1,000 vehicles on a busy
        # machine: benchmarks/results/inference.md), so intake and task reports go on meanwhile; the
        # engine has its own lock and never re-opens a mission it saw end.
        found = self.inference.evaluate(scopes, now)
        with self._locked():
            events.notify_events(self.book, self.ports, found)
        return found

    # ------------------------------------------------------------------ helpers
    def _settle(self) -> None:
        """Commit the reports held for their hand-over (mtrr_kg/mission/handover.py); a history that
        fails is logged, and they stay held (their acknowledgements abandoned) for the next try."""
        try:
            handover.settle(self.book, self.ports)
        except StoreError as exc:
            log.error("held task reports not committed (tried again on the next tick): %s", exc)

    def notify(self, kind: str, mission: str | None, vehicle: str | None, detail: Any) -> Notification:
        """Make a notification and hand it to every sink (by default: recorded, sent to the operator)."""
        return self.ports.notify(kind, mission, vehicle, detail)

    def persist_timings(self) -> None:
        """Write the accumulated per-report timings to history (aggregated rows)."""
        with self._locked():
            control.persist_timings(self.ports)

    def set_limits(self, limits: Limits) -> None:
        """Use ``limits`` from now on (the report-rate buckets start full); see mtrr_kg/gate.py.
        A station passes its limits to the constructor instead, so they hold from the first report."""
        self.ports.limits = limits
        self.ports.gate = self._gate(limits, self.accept_unregistered, self.ports.monotonic)
