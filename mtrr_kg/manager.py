"""The MTRR activities on the knowledge graph: start, task report, environment report, event report,
abort — plus pause/resume, several missions at once, and resuming after a restart.

:class:`MissionManager` is a steppable core: every activity is a plain method call that returns when
it is done, so a test drives it with the in-process bus and an in-memory store, no threads or sockets.
Transports call the ``on_*`` handlers, which parse and check the wire message first
(:mod:`mtrr_kg.protocol`) and never raise: a bad message is refused with a notification.

Ordering and durability (see docs/operations.md):

- a report is committed to history (the journal of record) before anything reacts to it; the graph is
  fed from history by the batched writer, so a crash between the two loses nothing;
- the next task is published after the COMPLETED report that releases it is committed, and its
  dispatch is recorded right after publishing; on restart, a current task without a dispatch record
  is (re)sent, so no task is skipped (the window for a double send is between publish and record);
- duplicated reports (same ``msg_id``) change nothing; stale ones (for a task that is not current) are
  recorded, marked not accepted, and dispatch nothing.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path
from typing import Any, Literal

from rdflib import BNode, Graph, URIRef
from rdflib.term import Node

from mtrr_kg import protocol, recorded, recovery, vocab
from mtrr_kg.adaptation import PlanChange, apply_to_graph, from_ntriples, sequence_key
from mtrr_kg.clock import Clock, FutureStamps, utcnow
from mtrr_kg.errors import (
    ConfigError,
    HistoryRefused,
    InputError,
    MessageError,
    MissionError,
    MissionRefused,
    MtrrError,
    StoreError,
    UnknownMission,
    UnknownVehicle,
)
from mtrr_kg.fleet import PlanState, VirtualVehicle, build_virtual_vehicles
from mtrr_kg.gate import ReportGate
from mtrr_kg.inference import EventChange, InferenceConfig, InferenceEngine, MissionScope
from mtrr_kg.limits import LimitExceeded, Limits
from mtrr_kg.model import (
    EventReport,
    Mission,
    MissionState,
    Notification,
    StateVector,
    Task,
    TaskState,
    TaskStatus,
    TaskStatusReport,
    Vehicle,
)
from mtrr_kg.outcome import MissionOutcome, VehicleOutcome, vehicle_outcome
from mtrr_kg.plan import parse_fleet, parse_mission, read_rdf
from mtrr_kg.queries import load_query, run_select, run_update
from mtrr_kg.reasoning import vehicle_classes
from mtrr_kg.registry import (
    NO_MISSION,
    Availability,
    AvailabilityPolicy,
    AvailabilityTracker,
    Transition,
    read_fleet_graph,
    remove_description,
    vehicle_row,
)
from mtrr_kg.start_check import Precheck, input_size, precheck, read_plan_input, read_start_input
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter
from mtrr_kg.timing import Stopwatch, TimingLedger
from mtrr_kg.transport.base import AckToken, Subscription, Transport
from mtrr_kg.validation import PreconditionState, ValidationReport, validate_plan

log = logging.getLogger(__name__)

Mode = Literal["task", "full"]
#: What the manager does with the remaining work of a vehicle that failed, lost contact or was
#: aborted: propose a capable vehicle to the operator, reassign it at once, or nothing.
Adaptation = Literal["notify", "auto", "off"]
ADAPTATION_POLICIES: tuple[str, ...] = ("notify", "auto", "off")


@dataclass(frozen=True)
class StartResult:
    """What a start did: accepted or refused (with the reasons and the validation report)."""

    mission_id: str | None
    accepted: bool
    reasons: tuple[str, ...] = ()
    report: ValidationReport | None = None
    timings: Mapping[str, float] = field(default_factory=dict)
    first_tasks: Mapping[str, str | None] = field(default_factory=dict)  # codename → task id
    #: Codenames a pending start waits for (asked for a fresh state); empty once decided.
    pending: tuple[str, ...] = ()
    #: Codenames left out of a started mission because they were unavailable (``drop`` policy).
    dropped: tuple[str, ...] = ()
    #: codename → availability of each assigned vehicle when the start was decided (when checked).
    availability: Mapping[str, str] = field(default_factory=dict)

    def explain(self) -> str:
        """A human explanation: the validation problems, or what was dispatched, or what it waits for."""
        avail = ", ".join(f"{v} {a}" for v, a in sorted(self.availability.items()))
        if self.pending:
            return (
                f"mission {self.mission_id!r} waits for a fresh state from {', '.join(self.pending)} "
                f"(asked; availability: {avail})"
            )
        if self.accepted:
            sent = ", ".join(f"{v}: {t or 'nothing'}" for v, t in sorted(self.first_tasks.items()))
            text = f"mission {self.mission_id!r} started; first tasks: {sent}"
            if self.dropped:
                text += f"; started without {', '.join(self.dropped)} (unavailable)"
            return text + (f"; availability: {avail}" if avail else "")
        text = f"mission {self.mission_id!r} refused:" if self.mission_id else "mission refused:"
        return "\n".join([text, *(f"  - {r}" for r in self.reasons)])


@dataclass
class _Wait:
    """Something waiting for vehicles to answer a REPORT_STATE request: a pending start or a
    ``fleet status --refresh``. ``resolve`` runs once, under the lock, when every vehicle is available
    or the deadline has passed."""

    vehicles: frozenset[str]  # codenames
    deadline: datetime
    resolve: Callable[[], None]
    mission_id: str | None = None  # a pending start's mission
    vehicle_iris: frozenset[str] = frozenset()


@dataclass
class MissionRuntime:
    """A mission the manager is running: its plan, its virtual vehicles and its state."""

    mission: Mission
    mode: Mode
    state: MissionState
    vehicles: dict[str, VirtualVehicle]  # vehicle IRI → virtual vehicle
    #: The plan as it runs (skolemized, as stored in the mission graph): the plan as started plus
    #: every plan change applied since (mtrr_kg/adaptation.py).
    plan: Graph = field(default_factory=Graph)
    changes: int = 0  # plan changes applied so far
    #: Work of vehicles that failed, lost contact or were aborted, waiting for another vehicle
    #: (source vehicle IRI → proposal).
    proposals: dict[str, Proposal] = field(default_factory=dict)
    #: Tasks held back by mtrr:dependsOn: task IRI → (vehicle IRI, what it waits for), notified once.
    waiting: dict[str, tuple[str, tuple[str, ...]]] = field(default_factory=dict)
    #: What the mission did, once it is over (mtrr_kg/outcome.py).
    outcome: MissionOutcome | None = None

    @property
    def mission_id(self) -> str:
        return self.mission.mission_id

    def by_codename(self, codename: str) -> VirtualVehicle | None:
        for vv in self.vehicles.values():
            if vv.codename == codename:
                return vv
        return None

    def summary(self) -> dict[str, Any]:
        outcomes = self.outcome.detail()["vehicles"] if self.outcome is not None else {}
        return {
            "mission": self.mission_id,
            "state": self.state.value,
            "mode": self.mode,
            "vehicles": {
                vv.codename: {
                    "level": vv.level,
                    "plan": vv.plan_state,
                    "current": (cur.task if (cur := vv.current()) else None),
                    # What a reassigned copy is ("copy of a3": mtrr_kg/adaptation.py), else None.
                    "current_label": _label(self.plan, cur.task) if cur else None,
                    "done": sum(1 for s in vv.states.values() if s is TaskState.COMPLETED),
                    "tasks": len(vv.tasks),
                    **({"outcome": outcomes[vv.codename]["outcome"]} if vv.codename in outcomes else {}),
                }
                for vv in self.vehicles.values()
            },
            **({"outcome": self.outcome.summary()} if self.outcome is not None else {}),
        }


@dataclass
class Proposal:
    """Remaining work of one vehicle, proposed for reassignment (docs/adaptation.md).

    ``units`` are ``(high-level action, undone low-level steps)`` pairs; ``lost`` is True when the
    vehicle lost contact and its plan is still running (ending it is part of the reassignment).
    """

    source: str  # vehicle IRI
    units: list[tuple[str, tuple[str, ...]]]
    reason: str
    trigger: str | None = None
    lost: bool = False
    notified: tuple[str, ...] | None = None  # the candidates last notified (notify once per change)


@dataclass(frozen=True)
class _Decision:
    """What a task status report will do, computed before anything is written."""

    accepted: bool
    note: str | None = None
    task_state: TaskState | None = None
    plan_end: str | None = None  # PlanState when the vehicle plan ends
    notify: bool = False  # a refusal the operator is told about (not a mere late duplicate)


class _Rollback(Exception):
    """Raised inside a history batch to discard it (a duplicate report)."""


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
        clock: the time source (tests pass a fake one).
        availability: when given, a start first checks that every assigned vehicle is available
            (docs/fleet.md) with this policy; None (default) starts without the check. Availability
            is tracked either way (``fleet_status``, ``vehicle_*`` notifications), with the default
            policy's windows when None.
        inference: thresholds of the event rules (:class:`~mtrr_kg.inference.InferenceConfig`);
            the rules run on :meth:`infer` and after the manager's own flush at a mission's end.
        adaptation: the policy for the remaining work of a vehicle that fails, loses contact
            (an inferred mtrr:LostContact) or is aborted: ``notify`` (default) proposes a capable
            free vehicle, which the operator accepts with :meth:`reassign`; ``auto`` reassigns at
            once and notifies; ``off`` leaves it undone (docs/adaptation.md).
        accept_unregistered: accept reports of vehicles the registry does not know, each announced
            once (``vehicle_announced``); by default they are refused (mtrr_kg/gate.py).
    """

    def __init__(
        self,
        graph: GraphStore,
        history: History,
        transport: Transport,
        *,
        writer: GraphWriter | None = None,
        mode: Mode = "task",
        clock: Clock = utcnow,
        availability: AvailabilityPolicy | None = None,
        inference: InferenceConfig | None = None,
        adaptation: Adaptation = "notify",
        accept_unregistered: bool = False,
    ) -> None:
        if adaptation not in ADAPTATION_POLICIES:
            raise ConfigError(
                f"adaptation policy {adaptation!r}: expected one of {', '.join(ADAPTATION_POLICIES)}"
            )
        self.adaptation: Adaptation = adaptation
        self.graph = graph
        self.history = history
        self.transport = transport
        #: codename → vehicle IRI of every known vehicle (the writer names vectors' vehicles with it).
        self.codename_iris: dict[str, str] = {}
        # No replay yet: restore() replays once the registry is loaded, so that entries journaled
        # without a vehicle IRI (older ones) name registered vehicles by their fleet IRI.
        self.writer = (
            writer
            if writer is not None
            else GraphWriter(history, graph, vehicle_iris=self.codename_iris, replay=False)
        )
        self.mode: Mode = mode
        self.clock = clock
        self.missions: dict[str, MissionRuntime] = {}
        self.fleet: dict[str, Vehicle] = {}  # known vehicles, IRI → record
        self._fleet_graph = Graph()  # their descriptions, for validation of later plans
        self._vehicle_mission: dict[str, str] = {}  # codename → active mission id
        self._subs: list[Subscription] = []
        self._lock = threading.RLock()
        self.ledger = TimingLedger()
        self._observers: list[Callable[[Notification], None]] = []
        #: Faces fed without polling (the console): committed state vectors, changed task states.
        self._vector_observers: list[Callable[[list[StateVector]], None]] = []
        self._task_observers: list[Callable[[str], None]] = []
        #: When True, a store failure inside a transport handler propagates to the transport, so an
        #: MQTT message is left unacknowledged and redelivered (``mtrr serve``); otherwise it is logged.
        self.propagate_store_errors = False
        #: State vectors group-committed together (1 = each committed as it arrives).
        self.intake_batch = 1
        #: Held state vectors: (vector, its mission, the acknowledgement owed once committed).
        self._intake: list[tuple[StateVector, str | None, AckToken | None]] = []
        #: Reports of codenames not in the registry: refused (default) or announced (mtrr_kg/gate.py).
        self.accept_unregistered = accept_unregistered
        #: Message size, plan size and per-vehicle report rate (mtrr_kg/limits.py); see set_limits.
        #: No rate limit by default: in-process runs (demo, tests) step faster than real time;
        #: ``mtrr serve``, where real vehicles connect, sets its own (500 reports/s by default).
        self.set_limits(Limits(max_report_rate=0))
        #: The start's availability check (None: no check) and every vehicle's availability.
        self.availability = availability
        self.registry = AvailabilityTracker(availability)
        self._waits: list[_Wait] = []
        #: Plan changes recorded in history that the graph has not taken yet (mission graph, removed,
        #: added), written in order by :meth:`_write_graph_backlog`.
        self._graph_backlog: list[
            tuple[URIRef, tuple[tuple[Node, Node, Node], ...], tuple[tuple[Node, Node, Node], ...]]
        ] = []
        self._backlog_tried = 0.0
        #: The event rules over the graph (queries/rules/); driven by :meth:`infer`.
        self.inference = InferenceEngine(graph, inference)
        #: Reports stamped too far ahead of :attr:`clock` (mtrr_kg/clock.py): flagged and counted.
        self.future_stamps = FutureStamps()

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
        """Call ``callback`` with every notification sent to the operator (displays, tests)."""
        self._observers.append(callback)

    def observe_vectors(self, callback: Callable[[list[StateVector]], None]) -> None:
        """Call ``callback`` with each group of state vectors once committed to history (under the
        manager's lock, on the intake's thread: it must be quick and must not raise)."""
        self._vector_observers.append(callback)

    def observe_tasks(self, callback: Callable[[str], None]) -> None:
        """Call ``callback(mission_id)`` after task states of that mission changed in memory (a task
        report taken, a task dispatched, a reassignment applied), under the manager's lock; read the
        mission through :meth:`inspect`. Other changes (start, abort, pause) come as notifications."""
        self._task_observers.append(callback)

    def inspect(self, fn: Callable[[MissionManager], Any]) -> Any:
        """Run ``fn(self)`` under the manager's lock: a consistent read of the missions in memory."""
        with self._lock:
            return fn(self)

    def _tell_tasks(self, mission_id: str) -> None:
        for cb in self._task_observers:
            cb(mission_id)

    def close(self) -> None:
        """Persist timings and flush the graph writer (shutdown)."""
        with self._lock:
            self._flush_intake()
            self.persist_timings()
            self.writer.flush()

    # ------------------------------------------------------------------ fleet
    def load_fleet(self, fleet: Graph) -> dict[str, Vehicle]:
        """Register vehicle descriptions (validated by the fleet shapes) and store them in the fleet
        graph. Returns the vehicles read. Raises :class:`MissionRefused` when the fleet is invalid."""
        from mtrr_kg.validation import validate_fleet

        with self._lock:
            report = validate_fleet(fleet)
            if not report.conforms:
                raise MissionRefused("the fleet description does not conform:\n" + report.text())
            vehicles = parse_fleet(fleet)
            if not vehicles:
                raise MissionRefused("the fleet description describes no vehicle (mtrr:Vehicle, AUV, USV)")
            self._store_fleet(fleet, vehicles)
            self.graph.flush()  # the registry must survive a restart of the embedded store
            names = sorted(v.codename for v in vehicles.values())
            self.notify("fleet_loaded", None, None, {"vehicles": names})
            return vehicles

    def load_registry(self) -> dict[str, Vehicle]:
        """Reload the registry from the fleet graph (on start-up, by :meth:`restore`): every vehicle
        described there is known again, so plans may name it without a fleet. Returns the vehicles."""
        with self._lock:
            desc = read_fleet_graph(self.graph)
            try:
                vehicles = parse_fleet(desc)
            except InputError as exc:
                log.error("the fleet graph holds an unreadable vehicle description: %s", exc)
                return {}
            self._remember_fleet(desc, vehicles)
            return vehicles

    def registered(self, codename: str) -> Vehicle:
        """The registry's vehicle ``codename``; MissionError naming the known ones when unknown."""
        with self._lock:
            for v in self.fleet.values():
                if v.codename == codename:
                    return v
            known = ", ".join(sorted(v.codename for v in self.fleet.values())) or "none"
            raise UnknownVehicle(f"no vehicle {codename!r} in the fleet registry (known: {known})")

    def remove_vehicle(self, codename: str) -> Vehicle:
        """Remove a vehicle from the registry (fleet graph and memory); returns its record.

        Raises :class:`MissionError` when it is unknown, or in an active mission or a pending start
        (abort its plan first)."""
        with self._lock:
            vehicle = self.registered(codename)
            busy = self._vehicle_mission.get(codename) or next(
                (w.mission_id for w in self._waits if w.mission_id and vehicle.iri in w.vehicle_iris), None
            )
            if busy is not None:
                raise MissionError(
                    f"vehicle {codename} is in active mission {busy!r}: abort its plan before removing it"
                )
            remove_description(self.graph, vehicle.iri)
            self.graph.flush()
            self._fleet_graph.remove((URIRef(vehicle.iri), None, None))
            del self.fleet[vehicle.iri]
            self.codename_iris.pop(codename, None)
            self.notify("vehicle_removed", None, codename, {"iri": vehicle.iri})
            return vehicle

    def fleet_list(self) -> list[dict[str, Any]]:
        """Every registered vehicle: codename, type, capabilities, planning level, last seen,
        availability (evaluated now) and active mission."""
        with self._lock:
            now = self.clock()
            return [self._fleet_row(v, now) for v in sorted(self.fleet.values(), key=lambda v: v.codename)]

    def fleet_show(self, codename: str) -> dict[str, Any]:
        """One vehicle's registry entry, with its outstanding request and its description (Turtle)."""
        with self._lock:
            vehicle = self.registered(codename)
            row = self._fleet_row(vehicle, self.clock())
            deadline = self.registry.deadline(codename)
            row["request_deadline"] = None if deadline is None else protocol.format_time(deadline)
            desc = Graph()
            desc.bind("mtrr", vocab.MTRR_NS)
            for triple in self._fleet_graph.triples((URIRef(vehicle.iri), None, None)):
                desc.add(triple)
            row["description"] = desc.serialize(format="turtle")
            return row

    def fleet_status(
        self, *, refresh: bool = False, on_done: Callable[[list[dict[str, Any]]], None] | None = None
    ) -> list[dict[str, Any]] | None:
        """Availability of every registered vehicle now (the rows of :meth:`fleet_list`).

        With ``refresh``, every vehicle that is not available is asked for a fresh state
        (``REPORT_STATE``); if any was asked and ``on_done`` is given, returns None and calls
        ``on_done`` with the rows once all of them answered or the request timeout passed (on
        :meth:`tick`). Never blocks."""
        with self._lock:
            now = self.clock()
            ask = [
                v.codename
                for v in self.fleet.values()
                if self.registry.state(v.codename, now) is not Availability.AVAILABLE
            ]
            if refresh and ask:
                self.request_state(ask)
                if on_done is not None:
                    done = on_done
                    self._waits.append(
                        _Wait(
                            frozenset(ask),
                            now + self.registry.request_timeout,
                            lambda: done(self.fleet_list()),
                        )
                    )
                    return None
            return self.fleet_list()

    def request_state(self, codenames: Iterable[str], mission_id: str | None = None) -> None:
        """Ask each vehicle for a state vector now: ``REPORT_STATE`` on its control topic, with
        ``mission_id`` (default: its active mission, else ``"-"``); its request timeout starts."""
        with self._lock:
            now = self.clock()
            for codename in codenames:
                mid = mission_id or self._vehicle_mission.get(codename) or NO_MISSION
                self.transport.publish(
                    protocol.control_topic(codename), protocol.control_message(mid, "REPORT_STATE"), qos=1
                )
                self.registry.asked(codename, now)

    def tick(self, now: datetime | None = None) -> list[Transition]:
        """Let time pass (``mtrr serve`` calls it every 50 ms; tests with their clock's time): notify
        every availability change (available → stale, asked → unreachable) and resolve the waits
        whose vehicles all answered or whose deadline passed — a pending start completes or is
        refused here. Returns the transitions."""
        with self._lock:
            now = now if now is not None else self.clock()
            transitions = self.registry.tick(now)
            for t in transitions:
                self._notify_transition(t)
            self._check_waits(now)
            if self._graph_backlog and time.monotonic() - self._backlog_tried >= 1.0:
                self._write_graph_backlog()  # at most once a second while the graph refuses
            return transitions

    def _fleet_row(self, vehicle: Vehicle, now: datetime) -> dict[str, Any]:
        codename = vehicle.codename
        row = vehicle_row(
            vehicle,
            self.registry.state(codename, now),
            self.registry.contacts.get(codename),
            self._vehicle_mission.get(codename),
        )
        row["future_reports"] = self.future_stamps.counts.get(codename, 0)  # mtrr_kg/clock.py
        return row

    def _heard(self, codename: str) -> None:
        """A message from ``codename`` arrived: it is available; waits on it may resolve."""
        now = self.clock()
        t = self.registry.seen(codename, now)
        if t is not None:
            self._notify_transition(t)
            if self._waits:
                self._check_waits(now)

    def _notify_transition(self, t: Transition) -> None:
        self.notify(
            f"vehicle_{t.after.value}",
            self._vehicle_mission.get(t.codename),
            t.codename,
            {
                "before": t.before.value,
                "last_seen": None if t.last_seen is None else protocol.format_time(t.last_seen),
            },
        )

    def _check_waits(self, now: datetime) -> None:
        for w in list(self._waits):
            if w not in self._waits:  # resolved by a nested call
                continue
            answered = all(self.registry.state(c, now) is Availability.AVAILABLE for c in w.vehicles)
            if answered or now >= w.deadline:
                self._waits.remove(w)
                try:
                    w.resolve()
                except Exception:  # a wait must never break the transport thread or the tick
                    log.exception("resolving the wait for %s failed", ", ".join(sorted(w.vehicles)))

    def _store_fleet(self, fleet: Graph, vehicles: Mapping[str, Vehicle]) -> None:
        described = Graph()
        for iri in vehicles:
            for p, o in fleet.predicate_objects(URIRef(iri)):
                described.add((URIRef(iri), p, o))
        _add_vehicle_classes(described, fleet)
        # Replace each vehicle's description: a reloaded fleet may drop a capability.
        for iri in vehicles:
            run_update(self.graph, "store/delete-vehicle", fleetGraph=vocab.FLEET_GRAPH, vehicle=URIRef(iri))
            self._fleet_graph.remove((URIRef(iri), None, None))
        self.graph.add((s, p, o, vocab.FLEET_GRAPH) for s, p, o in described)
        for triple in described:
            self._fleet_graph.add(triple)
        self.fleet.update(vehicles)
        self.codename_iris.update({v.codename: iri for iri, v in vehicles.items()})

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
            with self._lock:
                self.notify("limit_exceeded", None, None, {"limit": exc.limit, "reason": exc.message})
                return self._refused(None, [exc.message], None)
        with self._lock:
            known, state = self._start_context(fleet_graph)
        checked = precheck(plan_graph, known, state)
        with self._lock:
            return self._start(plan_graph, fleet_graph, mode or self.mode, on_done, prechecked=checked)

    def _start(
        self,
        plan_in: Graph | str | Path,
        fleet_in: Graph | str | Path | None,
        mode: Mode,
        on_done: Callable[[StartResult], None] | None = None,
        waited_ms: float | None = None,
        prechecked: Precheck | None = None,
    ) -> StartResult:
        watch = Stopwatch()
        now = self.clock()
        plan = _as_graph(plan_in, "plan", self.limits)
        fleet = _as_graph(fleet_in, "fleet", self.limits) if fleet_in is not None else None
        # --- validate
        try:
            mission = parse_mission(plan)
        except InputError as exc:
            return self._refused(None, [str(exc)], None)
        known, state = self._start_context(fleet)
        if prechecked is not None and prechecked.holds(known, state):
            report = prechecked.report  # validated before the lock was taken, against this very state
        else:
            report = validate_plan(plan, known, state=state)
        if not report.conforms:
            # The same lines as `mtrr validate` prints: each names its action, type and vehicle.
            return self._refused(mission.mission_id, [p.text() for p in report.problems], report)
        vehicles_all = parse_fleet(known)
        missing = [v for v in mission.vehicles if v not in vehicles_all]
        if missing:
            return self._refused(
                mission.mission_id,
                [
                    f"vehicle {v} is not described in the fleet (give --fleet or load it first)"
                    for v in missing
                ],
                report,
            )
        vehicles = {iri: vehicles_all[iri] for iri in mission.vehicles}
        if mode == "full":
            owner = {a.iri: a.vehicle for a in mission.actions}
            crossing = [
                f"action {a.iri} depends on {d}, an action of another vehicle: full mode sends each "
                "vehicle's whole plan at once and cannot hold a task back (start it in task mode)"
                for a in mission.actions
                for d in a.depends_on
                if owner.get(d, a.vehicle) != a.vehicle
            ]
            if crossing:
                return self._refused(mission.mission_id, crossing, report)
        watch.lap("validate")

        # --- availability (SWARMs 4.2.1): each assigned vehicle heard from recently, else asked
        dropped: tuple[str, ...] = ()
        avail: dict[str, str] = {}
        if self.availability is not None:
            checked = self._check_availability(
                mission, vehicles, plan, fleet, mode, on_done, waited_ms, report
            )
            if isinstance(checked, StartResult):
                return checked
            dropped, avail = checked
        watch.lap("availability")
        if waited_ms is not None:
            watch.laps["availability"] += waited_ms

        # --- store: coordinates, plan, vehicles in the graph, one commit
        mgraph = vocab.mission_graph(mission.mission_id)
        skolem = _skolemizer(mission.mission_id)
        coords, rest = _split_coordinates(plan, URIRef(mission.iri))
        coord_quads = [(skolem(s), p, skolem(o), mgraph) for s, p, o in coords]
        watch.lap("store_coordinates")
        plan_quads = [(skolem(s), p, skolem(o), mgraph) for s, p, o in rest]
        watch.lap("store_plan")
        # The assigned vehicles, and every other vehicle of a fleet given with the plan (it joins the
        # registry, so later plans may name it without a fleet).
        stored = {**vehicles, **(parse_fleet(fleet) if fleet is not None else {})}
        vehicle_desc = Graph()
        for iri in stored:
            for p, o in known.predicate_objects(URIRef(iri)):
                vehicle_desc.add((URIRef(iri), p, o))
        _add_vehicle_classes(vehicle_desc, known)
        watch.lap("store_vehicles")
        try:
            self.graph.add(coord_quads + plan_quads)
        except StoreError as exc:
            return self._refused(mission.mission_id, [f"the graph store refused the plan: {exc}"], report)
        watch.lap("store_plan")
        for iri in stored:
            run_update(self.graph, "store/delete-vehicle", fleetGraph=vocab.FLEET_GRAPH, vehicle=URIRef(iri))
        self.graph.add((s, p, o, vocab.FLEET_GRAPH) for s, p, o in vehicle_desc)
        self._remember_fleet(vehicle_desc, stored)
        watch.lap("store_vehicles")

        # The history keeps the plan and the vehicles' descriptions as Turtle: on restart they are
        # re-stored if the (not fsync'd) embedded graph lost them.
        # The plan as stored (blank nodes already named): a restart then rebuilds the very same
        # node names, which the graph and later plan changes use.
        stored_plan = Graph()  # also the runtime's plan (MissionRuntime.plan)
        for q_s, q_p, q_o, _g in coord_quads + plan_quads:
            stored_plan.add((q_s, q_p, q_o))
        # N-Triples (a subset of Turtle, so it reads back as Turtle) serializes ~10x faster than
        # rdflib's pretty Turtle writer, which was a third of a 62-action start; two N-Triples
        # documents concatenated are one.
        plan_text = stored_plan.serialize(format="nt") + vehicle_desc.serialize(format="nt")
        try:
            self.history.record_mission(
                mission, vehicles, mode=mode, plan_text=plan_text, state=MissionState.ACTIVE, time=now
            )
        except StoreError as exc:
            self.graph.clear(mgraph)  # no partial write: the graph copy goes too
            return self._refused(mission.mission_id, [f"the history refused the mission: {exc}"], report)
        watch.lap("store_plan")

        # From here the history holds the mission ACTIVE: whatever fails now (a first task that
        # cannot be encoded, a bug) must not leave it so, or every restart would meet it again.
        try:
            # --- parse vehicles: one virtual vehicle each, by the dispatch query
            if dropped:
                self._drop_vehicles(mission, vehicles, dropped, avail)
            vvs = build_virtual_vehicles(
                self.graph,
                mission.mission_id,
                {iri: v for iri, v in vehicles.items() if v.codename not in dropped},
            )
            rt = MissionRuntime(mission, mode, MissionState.ACTIVE, vvs, stored_plan)
            watch.lap("parse_vehicles")

            # --- subscribe: route the vehicles' reports to this mission
            self.missions[mission.mission_id] = rt
            for vv in vvs.values():
                if not vv.finished:
                    self._vehicle_mission[vv.codename] = mission.mission_id
            watch.lap("subscribe")

            # --- publish the first actions
            first = self._dispatch(rt, list(vvs.values()))
        except Exception as exc:
            reason = recovery.fail_recorded_start(self, mission.mission_id, exc)
            return self._refused(mission.mission_id, [reason], report)
        # Started: what follows is bookkeeping, whose failure does not undo the start.
        watch.lap("publish_first")
        laps = watch.finish()
        self._persist_start_timings(mission.mission_id, laps)
        self.notify(
            "mission_started",
            mission.mission_id,
            None,
            {"mode": mode, "vehicles": sorted(vv.codename for vv in vvs.values())},
        )
        self.writer.notify()
        self._check_mission_end(rt)
        return StartResult(
            mission.mission_id, True, (), report, laps, first, dropped=dropped, availability=avail
        )

    def _start_context(self, fleet: Graph | None) -> tuple[Graph, PreconditionState]:
        """What a new plan is validated against: the known fleet (with ``fleet``) and the preconditions."""
        known = Graph()
        for triple in self._fleet_graph:
            known.add(triple)
        if fleet is not None:
            for triple in fleet:
                known.add(triple)
        state = PreconditionState(
            used_mission_ids=frozenset(
                {m.mission_id for m in self.history.missions()}
                | set(self.missions)
                | {w.mission_id for w in self._waits if w.mission_id}
            ),
            busy_vehicles={
                **{iri: w.mission_id for w in self._waits if w.mission_id for iri in w.vehicle_iris},
                **{
                    iri: mid
                    for mid, rt in self.missions.items()
                    if rt.state.is_active
                    for iri, vv in rt.vehicles.items()
                    if not vv.finished
                },
            },
        )
        return known, state

    def _check_availability(
        self,
        mission: Mission,
        vehicles: Mapping[str, Vehicle],
        plan: Graph,
        fleet: Graph | None,
        mode: Mode,
        on_done: Callable[[StartResult], None] | None,
        waited_ms: float | None,
        report: ValidationReport,
    ) -> StartResult | tuple[tuple[str, ...], dict[str, str]]:
        """The start's availability step: ``(dropped codenames, availability)`` to go on, or the
        pending or refused result to return. First pass (``waited_ms`` None): vehicles not available
        are asked and a wait is registered, whose resolution runs the start again with ``waited_ms``."""
        now = self.clock()
        states = {v.codename: self.registry.state(v.codename, now) for v in vehicles.values()}
        avail = {c: s.value for c, s in states.items()}
        missing = sorted(c for c, s in states.items() if s is not Availability.AVAILABLE)
        if not missing:
            return (), avail
        policy = self.registry.policy
        if waited_ms is None:
            self.request_state(missing, mission.mission_id)
            t0 = time.perf_counter()

            def resolve() -> None:
                result = self._start(plan, fleet, mode, None, (time.perf_counter() - t0) * 1000.0)
                if on_done is not None:
                    on_done(result)

            self._waits.append(
                _Wait(
                    frozenset(missing),
                    now + self.registry.request_timeout,
                    resolve,
                    mission.mission_id,
                    frozenset(vehicles),
                )
            )
            self.notify(
                "mission_waiting",
                mission.mission_id,
                None,
                {"vehicles": missing, "availability": avail, "timeout_s": policy.request_timeout},
            )
            return StartResult(
                mission.mission_id, False, (), report, pending=tuple(missing), availability=avail
            )
        reasons = []
        for c in missing:
            last = self.registry.contacts.get(c)
            seen = (
                f"last seen {protocol.format_time(last.last_seen)}"
                if last is not None and last.last_seen is not None
                else "never seen by this manager"
            )
            reasons.append(
                f"vehicle {c} is {avail[c]}: no state vector or status within {policy.request_timeout:g} s "
                f"of a REPORT_STATE request ({seen}; freshness window {policy.freshness:g} s)"
            )
        if policy.on_unavailable == "drop" and len(missing) < len(states):
            return tuple(missing), avail
        if policy.on_unavailable == "drop":
            reasons.append("no vehicle of the mission is available: nothing to start")
        return replace(self._refused(mission.mission_id, reasons, report), availability=avail)

    def _drop_vehicles(
        self,
        mission: Mission,
        vehicles: Mapping[str, Vehicle],
        dropped: tuple[str, ...],
        avail: Mapping[str, str],
    ) -> None:
        """Start without ``dropped`` (``drop`` policy): their actions are SKIPPED, the operator told."""
        iris = {iri for iri, v in vehicles.items() if v.codename in dropped}
        now = self.clock()
        with self.history.batch() as b:
            for action in mission.actions:
                if action.vehicle in iris:
                    b.set_task_state(mission.mission_id, action.iri, TaskState.SKIPPED, now)
        for codename in dropped:
            self.notify(
                "vehicle_dropped",
                mission.mission_id,
                codename,
                {"availability": avail.get(codename), "reason": "unavailable when the mission started"},
            )

    def _remember_fleet(self, desc: Graph, vehicles: Mapping[str, Vehicle]) -> None:
        for iri in vehicles:
            self._fleet_graph.remove((URIRef(iri), None, None))
        for triple in desc:
            self._fleet_graph.add(triple)
        self.fleet.update(vehicles)
        self.codename_iris.update({v.codename: iri for iri, v in vehicles.items()})

    def _refused(
        self, mission_id: str | None, reasons: list[str], report: ValidationReport | None
    ) -> StartResult:
        self.notify("mission_refused", mission_id, None, {"reasons": reasons})
        return StartResult(mission_id, False, tuple(reasons), report)

    def _persist_start_timings(self, mission_id: str, laps: Mapping[str, float]) -> None:
        now = self.clock()
        with self.history.batch() as b:
            for sub, ms in laps.items():
                b.record_timing(mission_id, "start", sub, ms, now)

    # ------------------------------------------------------------------ dispatch
    def _dispatch(self, rt: MissionRuntime, vvs: list[VirtualVehicle]) -> dict[str, str | None]:
        """Publish each vehicle's pending work, its current task (task mode) or its whole plan (full
        mode). Returns codename → first task sent.

        The dispatch is recorded in history only once the transport has handed the message over (for
        MQTT QoS 1: the broker's PUBACK), so a recorded dispatch is one the broker holds; a crash
        before that leaves it unrecorded, and :meth:`restore` sends it again.
        """
        first: dict[str, str | None] = {}
        states: dict[str, TaskState] | None = None
        for vv in vvs:
            if rt.mode == "full":
                tasks = [t for t in vv.tasks[vv.cursor :] if not vv.states[t.task].is_final]
                if vv.dispatched or not tasks:
                    first[vv.codename] = None
                    continue
                message = protocol.full_plan_message(rt.mission_id, tasks)
                vv.dispatched = True
                for t in tasks:
                    vv.states[t.task] = TaskState.DISPATCHED
            else:
                pending = vv.pending_dispatch()
                if pending is None:
                    first[vv.codename] = None
                    continue
                if states is None and self._dependencies(rt, pending):
                    states = self._states(rt)  # once per call, only when some task has dependencies
                waits = self._waits_for(rt, pending, states) if states is not None else ()
                if waits:
                    # mtrr:dependsOn: held back until what it depends on is COMPLETED (any vehicle).
                    first[vv.codename] = None
                    if rt.waiting.get(pending.task) != (vv.vehicle.iri, waits):
                        rt.waiting[pending.task] = (vv.vehicle.iri, waits)
                        self.notify(
                            "task_waiting",
                            rt.mission_id,
                            vv.codename,
                            {"task": pending.task, "depends_on": list(waits)},
                        )
                    continue
                rt.waiting.pop(pending.task, None)
                task = vv.mark_dispatched()
                message = protocol.task_message(task)
                tasks = [task]
            first[vv.codename] = tasks[0].task
            self.transport.publish(
                protocol.tasks_topic(vv.codename),
                message,
                qos=1,
                on_sent=functools.partial(self._record_dispatch, rt.mission_id, vv.vehicle.iri, tasks),
            )
        if any(first.values()):
            self._tell_tasks(rt.mission_id)
        return first

    def _record_dispatch(self, mission_id: str, vehicle_iri: str, tasks: list[Task]) -> None:
        """Record tasks the transport has handed over (runs on the transport's thread for MQTT)."""
        with self._lock:
            now = self.clock()
            try:
                with self.history.batch() as b:
                    for t in tasks:
                        b.record_dispatch(mission_id, vehicle_iri, t, now)
                        b.set_task_state(mission_id, t.task, TaskState.DISPATCHED, now)
            except StoreError as exc:
                # The message is with the broker; unrecorded, it is sent again after a restart.
                log.error("dispatch of %s not recorded: %s", [t.task for t in tasks], exc)

    # ------------------------------------------------------------------ activity 2: task reports
    def on_task_status(self, topic: str, payload: bytes) -> None:
        """Transport handler for ``mtrr/vehicles/{v}/task_status``; never raises."""
        if not self._within_limits(topic, payload):
            return
        try:
            report = protocol.parse_task_status(topic, payload)
        except MessageError as exc:
            self._refuse_message(topic, exc)
            return
        self._guard(self.handle_task_status, report)

    def handle_task_status(self, report: TaskStatusReport) -> str:
        """Store a task status report and react: notify the operator of what matters, publish the
        vehicle's next task on COMPLETED, complete the mission when every vehicle plan is over.

        Returns what happened: ``accepted``, ``duplicate``, ``stale`` or ``refused``.
        """
        with self._lock:
            return self._task_status(report)

    def _task_status(self, r: TaskStatusReport) -> str:
        watch = Stopwatch()
        self._heard(r.vehicle)
        self._stamped_ahead("task status", r.vehicle, r.msg_id, r.time, refuse=False)
        rt = self.missions.get(r.mission)
        vv = rt.by_codename(r.vehicle) if rt else None
        task = vv.task(r.task) if vv else None
        watch.lap("vehicle_info")
        if rt is None or vv is None or task is None:
            reason = (
                f"unknown mission {r.mission!r}"
                if rt is None
                else f"vehicle {r.vehicle} is not in mission {r.mission!r}"
                if vv is None
                else f"task {r.task} is not in the plan of {r.vehicle} in mission {r.mission!r}"
            )
            if not self.history.append_status(r, accepted=False, note=reason):
                return "duplicate"
            self.notify(
                "report_refused", r.mission if rt else None, r.vehicle, {"reason": reason, "task": r.task}
            )
            return "refused"
        decision = _decide(rt, vv, task, r.status)
        now = self.clock()
        try:
            with self.history.batch() as b:
                # The vehicle's IRI is journaled with the report (the graph names it so, live or replayed).
                iri = self.codename_iris.get(r.vehicle, vv.vehicle.iri)
                if not b.append_status(r, accepted=decision.accepted, note=decision.note, vehicle_iri=iri):
                    raise _Rollback
                if decision.task_state is not None:
                    b.set_task_state(rt.mission_id, task.task, decision.task_state, now)
                    if decision.plan_end is not None:
                        for t in vv.tasks[vv.cursor + 1 :]:
                            if not vv.states[t.task].is_final:
                                b.set_task_state(rt.mission_id, t.task, TaskState.SKIPPED, now)
        except _Rollback:
            return "duplicate"
        watch.lap("store_status")
        self.writer.notify()
        if not decision.accepted:
            if decision.notify and self.gate.throttle.refused(("not_accepted", r.vehicle)) is not None:
                detail = {"task": r.task, "status": r.status.value, "reason": decision.note}
                self.notify("report_not_accepted", rt.mission_id, r.vehicle, detail)
            self.ledger.add(rt.mission_id, "task_report", watch.finish())
            return "stale"
        # Apply the decision to the in-memory plan controller (history already has it).
        ended = False
        if r.status is TaskStatus.RUNNING:
            vv.states[task.task] = TaskState.RUNNING
        elif r.status is TaskStatus.COMPLETED:
            if rt.mode == "full":
                vv.states[task.task] = TaskState.COMPLETED
                while (
                    vv.cursor < len(vv.tasks) and vv.states[vv.tasks[vv.cursor].task] is TaskState.COMPLETED
                ):
                    vv.cursor += 1
                if vv.cursor >= len(vv.tasks):
                    vv.plan_state = PlanState.COMPLETED
            else:
                vv.complete_current()
            ended = vv.finished
        else:
            vv.end(decision.plan_end or PlanState.FAILED, decision.task_state or TaskState.FAILED)
            ended = True
        watch.lap("other")
        if r.status is TaskStatus.FAILED:
            self.notify("task_failed", rt.mission_id, vv.codename, {"task": task.task, "type": task.type})
        elif r.status is TaskStatus.ABORTED:
            self.notify("task_aborted", rt.mission_id, vv.codename, {"task": task.task, "type": task.type})
        if ended:
            self.notify(
                "vehicle_plan_finished",
                rt.mission_id,
                vv.codename,
                {"outcome": vv.plan_state, "tasks": len(vv.tasks)},
            )
        watch.lap("notify")
        if (
            r.status is TaskStatus.COMPLETED
            and rt.mode == "task"
            and rt.state is MissionState.ACTIVE
            and vv.pending_dispatch()
        ):
            self._dispatch(rt, [vv])
        if r.status is TaskStatus.COMPLETED and rt.waiting and rt.state is MissionState.ACTIVE:
            self._release_waiting(rt, self._touched(rt, task))
        watch.lap("next_action")
        if ended:
            self._release(vv)
            lost = rt.proposals.get(vv.vehicle.iri)
            if lost is not None and lost.lost and vv.plan_state == PlanState.COMPLETED:
                # It was judged lost but finished its plan: nothing left to take over.
                del rt.proposals[vv.vehicle.iri]
                self.notify(
                    "reassignment_withdrawn", rt.mission_id, vv.codename, {"reason": "plan completed"}
                )
            if r.status in (TaskStatus.FAILED, TaskStatus.ABORTED):
                self._orphan(
                    rt,
                    vv,
                    f"task {task.task} {r.status.value} on {vv.codename}",
                    str(vocab.data_iri("status", r.vehicle, r.msg_id)),
                )
            self._adapt(rt)
            self._check_mission_end(rt)
            # The last report of a mission also pays for its end (final flush, rules): kept apart so
            # it does not pass for the report's own "other".
            watch.lap("mission_end")
        self._tell_tasks(rt.mission_id)
        self.ledger.add(rt.mission_id, "task_report", watch.finish())
        return "accepted"

    # ------------------------------------------------------------------ activity 3: environment
    def on_state(self, topic: str, payload: bytes) -> None:
        """Transport handler for ``mtrr/vehicles/{v}/state``; never raises."""
        if not self._within_limits(topic, payload):
            return
        try:
            vector = protocol.parse_state_vector(topic, payload)
        except MessageError as exc:
            self._refuse_message(topic, exc)
            return
        self._guard(self.handle_state_vector, vector)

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
        with self._lock:
            if self._stamped_ahead("state vector", vector.vehicle, vector.msg_id, vector.time, refuse=True):
                self._heard(vector.vehicle)  # it arrived: the vehicle is in contact, whatever its clock
                return
            ack = self.transport.defer_ack() if self.intake_batch > 1 else None
            self._intake.append((vector, self._vehicle_mission.get(vector.vehicle), ack))
            # A vector owed an acknowledgement is committed at the end of its burst: the broker sends
            # no more than its in-flight window unacknowledged, so a timer would stall it.
            if len(self._intake) >= self.intake_batch or (
                ack is not None and not self.transport.more_waiting()
            ):
                self._flush_intake()
            self._heard(vector.vehicle)

    def flush_intake(self) -> int:
        """Commit the held state vectors, then acknowledge those that wait for it; returns how many
        were new."""
        with self._lock:
            return self._flush_intake()

    def _flush_intake(self) -> int:
        if not self._intake:
            return 0
        held, self._intake = self._intake, []
        batch = [(v, m) for v, m, _ in held]
        watch = Stopwatch()
        try:
            try:
                stored = self.history.append_state_vectors(batch, self.codename_iris)
            except HistoryRefused:
                # One vector the history refuses (a value it cannot hold) must not take the batch with
                # it: each is stored on its own, and only the refused ones are lost, each notified.
                stored = self._store_each(batch)
        except BaseException:
            # Nothing of the batch is durable: vectors still owed an acknowledgement are held for the
            # next flush (the broker's in-flight window bounds them); the others are lost, as before.
            self._intake = [item for item in held if item[2] is not None] + self._intake
            raise
        watch.lap("history")
        for _, _, ack in held:  # in arrival order; the transport keeps MQTT's order across topics
            if ack is not None:
                ack.ack()
        self.writer.notify()
        watch.lap("graph")
        # Salinity is a property of the vector's node (no second write, unlike the seed, where it took
        # a separate ontology call): nothing is spent on it here; the plume rules read it later.
        watch.lap("salinity")
        laps = watch.finish()
        for observer in self._vector_observers:  # after the laps: the console's cost is not intake's
            observer([v for v, _ in batch])
        per_mission: dict[str | None, int] = {}
        for _, mission_id in batch:
            per_mission[mission_id] = per_mission.get(mission_id, 0) + 1
        for mission_id, n in per_mission.items():
            share = n / len(batch)
            self.ledger.add(mission_id, "env_report", {k: v * share for k, v in laps.items()}, count=n)
        return stored

    def _store_each(self, batch: list[tuple[StateVector, str | None]]) -> int:
        stored = 0
        for item in batch:
            try:
                stored += self.history.append_state_vectors([item], self.codename_iris)
            except HistoryRefused as exc:
                self._not_stored(item[0], exc)
        return stored

    def _not_stored(self, report: object, exc: HistoryRefused) -> None:
        """A report the history refuses for good: logged and notified (one per burst), not retried."""
        vehicle = getattr(report, "vehicle", None)
        msg_id = getattr(report, "msg_id", None)
        log.error("report %r of %s not stored: %s", msg_id, vehicle, exc)
        if self.gate.throttle.refused(("not_stored", str(vehicle))) is not None:
            detail = {"msg_id": msg_id, "reason": str(exc)[:1000]}
            self._guard(self.notify, "report_not_stored", None, vehicle, detail)

    # ------------------------------------------------------------------ activity 4: events
    def on_event(self, topic: str, payload: bytes) -> None:
        """Transport handler for ``mtrr/vehicles/{v}/events``; never raises."""
        if not self._within_limits(topic, payload):
            return
        try:
            event = protocol.parse_event(topic, payload)
        except MessageError as exc:
            self._refuse_message(topic, exc)
            return
        self._guard(self.handle_event, event)

    def handle_event(self, event: EventReport) -> bool:
        """Store a vehicle's event report and notify the operator. Returns False for a duplicate."""
        with self._lock:
            self._heard(event.vehicle)
            self._stamped_ahead("event", event.vehicle, event.msg_id, event.time, refuse=False)
            watch = Stopwatch()
            mission_id = self._vehicle_mission.get(event.vehicle)
            if not self.history.append_event(event, mission_id, self.codename_iris.get(event.vehicle)):
                return False
            watch.lap("store_event")
            self.writer.notify()
            self.notify(
                "vehicle_event",
                mission_id,
                event.vehicle,
                {"type": event.type, "severity": event.severity, "description": event.description},
            )
            watch.lap("notify")
            self.ledger.add(mission_id, "event_report", watch.finish())
            return True

    # ------------------------------------------------------------------ activity 5: abort, pause
    def abort(
        self, mission_id: str, vehicle: str | None = None, *, reason: str = "operator"
    ) -> dict[str, Any]:
        """Abort one vehicle's plan (``vehicle`` = codename; the others go on) or the whole mission:
        ABORT on each vehicle's control topic, states recorded; later reports for the aborted tasks
        dispatch nothing. Raises :class:`UnknownMission` / :class:`MissionError`."""
        with self._lock:
            rt = self._runtime(mission_id)
            if not rt.state.is_active:
                raise MissionError(f"mission {mission_id!r} is {rt.state.value}: nothing to abort")
            if vehicle is not None:
                vv = rt.by_codename(vehicle)
                if vv is None:
                    raise UnknownVehicle(f"vehicle {vehicle} is not in mission {mission_id!r}")
                if vv.finished:
                    raise MissionError(
                        f"the plan of {vehicle} in mission {mission_id!r} is already {vv.plan_state}"
                    )
                targets = [vv]
            else:
                targets = [vv for vv in rt.vehicles.values() if not vv.finished]
            now = self.clock()
            for vv in targets:
                self.transport.publish(
                    protocol.control_topic(vv.codename), protocol.control_message(mission_id, "ABORT"), qos=1
                )
                cur = vv.current()
                rest = [t for t in vv.tasks[vv.cursor + 1 :] if not vv.states[t.task].is_final]
                vv.end(PlanState.ABORTED, TaskState.ABORTED)
                with self.history.batch() as b:
                    if cur is not None:
                        b.set_task_state(mission_id, cur.task, TaskState.ABORTED, now)
                    for t in rest:
                        b.set_task_state(mission_id, t.task, TaskState.SKIPPED, now)
                self._release(vv)
                rt.proposals.pop(vv.vehicle.iri, None)
                # No proposal: the operator chose to stop this vehicle; `reassign` still moves its
                # remaining work when asked.
                self.notify("vehicle_plan_aborted", mission_id, vv.codename, {"reason": reason})
            if vehicle is None:
                outcome = self._outcome(rt, aborted=True)
                self._set_state(rt, MissionState.ABORTED, f"{reason}; {outcome.summary()}")
                self._record_outcome(rt, outcome)
                self.notify("mission_aborted", mission_id, None, {"reason": reason, **outcome.detail()})
                self.writer.notify()
            else:
                self._adapt(rt)
                self._check_mission_end(rt)
            return rt.summary()

    def pause(self, mission_id: str) -> dict[str, Any]:
        """Stop dispatching: reports are still stored; completed tasks wait for ``resume``."""
        with self._lock:
            rt = self._runtime(mission_id)
            if rt.state is not MissionState.ACTIVE:
                raise MissionError(
                    f"mission {mission_id!r} is {rt.state.value}: only an active mission pauses"
                )
            self._set_state(rt, MissionState.PAUSED, "operator")
            self.notify("mission_paused", mission_id, None, {})
            return rt.summary()

    def resume(self, mission_id: str) -> dict[str, Any]:
        """Continue where the mission stopped: publish each vehicle's next task that waited."""
        with self._lock:
            rt = self._runtime(mission_id)
            if rt.state is not MissionState.PAUSED:
                raise MissionError(
                    f"mission {mission_id!r} is {rt.state.value}: only a paused mission resumes"
                )
            self._set_state(rt, MissionState.ACTIVE, "operator")
            if rt.mode == "task":
                self._dispatch(rt, list(rt.vehicles.values()))
            self.notify("mission_resumed", mission_id, None, {})
            return rt.summary()

    def status(self, mission_id: str | None = None) -> list[dict[str, Any]]:
        """Summaries of one mission or of every mission this manager runs or ran since it started,
        each with its open proposals, waiting tasks and open events (mtrr_kg/mission_status.py); one
        that ended before this manager started is summarized from the history (mtrr_kg/recorded.py)."""
        from mtrr_kg.mission_status import mission_status

        with self._lock:
            if mission_id is not None and mission_id not in self.missions:
                summary = recorded.recorded_summary(self.history, mission_id)
                if summary is not None:
                    return [summary]
            runtimes = [self._runtime(mission_id)] if mission_id is not None else list(self.missions.values())
            return [mission_status(rt, self.inference.open_events(rt.mission_id)) for rt in runtimes]

    # ------------------------------------------------------------------ adaptation (docs/adaptation.md)
    def reassign(
        self,
        mission_id: str,
        vehicle: str,
        *,
        to: str | None = None,
        decline: bool = False,
    ) -> dict[str, Any]:
        """Accept (or ``decline``) the proposal to reassign the remaining work of ``vehicle``
        (codename) in ``mission_id``: to ``to`` (codename; any capable vehicle of the mission, busy or
        not: the work goes after its own), else to the proposed free vehicle.

        Returns ``{"mission", "changes": [...], "pending": [...]}``. Raises :class:`UnknownMission`,
        or :class:`MissionError` naming what is wrong (nothing proposed for it, ``to`` not capable,
        no capable vehicle free now), changing nothing.
        """
        with self._lock:
            rt = self._runtime(mission_id)
            if not rt.state.is_active:
                raise MissionError(f"mission {mission_id!r} is {rt.state.value}: nothing to reassign")
            source = rt.by_codename(vehicle)
            if source is None:
                raise UnknownVehicle(f"vehicle {vehicle} is not in mission {mission_id!r}")
            proposal = rt.proposals.get(source.vehicle.iri)
            if (
                proposal is None
                and source.plan_state in (PlanState.FAILED, PlanState.ABORTED)
                and not decline
            ):
                units = [u for u in self._units(rt, source) if not self._reassigned(rt, u[0])]
                if units:
                    proposal = Proposal(
                        source.vehicle.iri,
                        units,
                        f"operator reassigns the work of {vehicle} ({source.plan_state})",
                    )
                    rt.proposals[source.vehicle.iri] = proposal
            if proposal is None:
                raise MissionError(
                    f"nothing of {vehicle} is proposed for reassignment in mission {mission_id!r} "
                    f"(its plan is {source.plan_state})"
                )
            if decline:
                del rt.proposals[source.vehicle.iri]
                self.notify(
                    "reassignment_declined",
                    mission_id,
                    vehicle,
                    {"actions": [u[0] for u in proposal.units]},
                )
                self._check_mission_end(rt)
                return {"mission": mission_id, "changes": [], "pending": []}
            target: VirtualVehicle | None = None
            if to is not None:
                target = rt.by_codename(to)
                if target is None:
                    raise UnknownVehicle(f"vehicle {to} is not in mission {mission_id!r}")
                if (
                    target.plan_state in (PlanState.FAILED, PlanState.ABORTED)
                    or target.vehicle.iri in rt.proposals
                ):
                    raise MissionError(
                        f"{to} cannot take work: its plan in mission {mission_id!r} is {target.plan_state}"
                    )
                if rt.mode == "full" and not target.finished:
                    raise MissionError(
                        f"{to} is busy and mission {mission_id!r} runs in full mode (each vehicle holds its "
                        "whole plan): only a vehicle that completed its plan can take more"
                    )
                if self._vehicle_mission.get(target.codename) not in (None, mission_id):
                    raise MissionError(f"{to} has joined mission {self._vehicle_mission[target.codename]!r}")
            changes = self._reassign(rt, proposal, "operator", target)
            if not changes:
                capable = self._candidates(rt, proposal)
                names = sorted(rt.vehicles[iri].codename for iri in capable if iri in rt.vehicles)
                if target is not None:
                    raise MissionError(
                        f"{to} cannot take over the work of {vehicle} "
                        f"(capable vehicles of the mission: {', '.join(names) or 'none'})"
                    )
                raise MissionError(
                    f"no capable vehicle of mission {mission_id!r} is free now for the work of {vehicle} "
                    f"(capable: {', '.join(names) or 'none'}; name one with --to to queue it after its own)"
                )
            self._check_mission_end(rt)
            left = rt.proposals.get(source.vehicle.iri)
            return {
                "mission": mission_id,
                "changes": changes,
                "pending": [] if left is None else [u[0] for u in left.units],
            }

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
        from mtrr_kg.adaptation import EDIT_KINDS, edit_change

        with self._lock:
            rt = self._runtime(mission_id)
            if not rt.state.is_active:
                raise MissionError(
                    f"mission {mission_id!r} is {rt.state.value}: its plan can no longer change"
                )
            vv = rt.by_codename(vehicle)
            if vv is None:
                raise UnknownVehicle(f"vehicle {vehicle} is not in mission {mission_id!r}")
            if vv.plan_state in (PlanState.FAILED, PlanState.ABORTED):
                raise MissionError(
                    f"the plan of {vehicle} in mission {mission_id!r} is {vv.plan_state}: "
                    "reassign its work instead of editing it"
                )
            if kind not in EDIT_KINDS:
                raise MissionError(f"unknown edit {kind!r} (known: {', '.join(EDIT_KINDS)})")
            if rt.mode == "full":
                raise MissionError(
                    f"mission {mission_id!r} runs in full mode: each vehicle holds its whole plan, which "
                    "an edit cannot change (edits need task mode)"
                )
            if self._vehicle_mission.get(vv.codename) not in (None, mission_id):
                raise MissionError(
                    f"{vehicle} has joined mission {self._vehicle_mission[vv.codename]!r} "
                    "since its plan here ended"
                )
            if actions is not None and input_size(actions) > self.limits.max_plan_bytes:
                raise MissionError(
                    f"the actions to insert are {input_size(actions)} bytes, over the plan limit of "
                    f"{self.limits.max_plan_bytes}"
                )
            insert = None if actions is None else _as_graph(actions, "edit actions", self.limits)
            if action is not None:
                self._check_untouched(rt, vv, action)
            if after is not None:
                self._check_not_behind(rt, vv, after)
            change = edit_change(
                rt.plan,
                mission_id=mission_id,
                mission_iri=rt.mission.iri,
                number=rt.changes + 1,
                vehicle=vv.vehicle.iri,
                kind=kind,  # type: ignore[arg-type]  # checked against EDIT_KINDS above
                time=self.clock(),
                target=action,
                after=after,
                insert=insert,
                reason=f"operator {kind} on the plan of {vehicle}",
            )
            self._apply_change(rt, change)
            return {"number": change.number, **change.detail}

    def _check_untouched(self, rt: MissionRuntime, vv: VirtualVehicle, action: str) -> None:
        """An edit may withdraw only work the vehicle has not started: no step dispatched or final."""
        for t in vv.tasks:
            if t.task == action or t.params.get("parent") == action:
                state = vv.states[t.task]
                if state is not TaskState.PENDING:
                    raise MissionError(
                        f"action {action} of {vv.codename} is already {state.value} ({t.task}): "
                        "only work not yet sent can be replaced or skipped"
                    )

    def _check_not_behind(self, rt: MissionRuntime, vv: VirtualVehicle, after: str) -> None:
        """An insertion point may not lie behind the vehicle's current high-level action."""
        cur = vv.current()
        if cur is None:
            return
        current_high = cur.params.get("parent") if isinstance(cur.params.get("parent"), str) else cur.task
        order = [t.params.get("parent") or t.task for t in vv.tasks]
        if after in order and current_high in order and order.index(after) < order.index(current_high):
            raise MissionError(
                f"action {after} of {vv.codename} is behind its current action {current_high}: "
                "insert after the current action or a later one"
            )

    def _units(self, rt: MissionRuntime, vv: VirtualVehicle) -> list[tuple[str, tuple[str, ...]]]:
        """The work ``vv`` left undone, as ``(high-level action, undone steps)`` in its order. For a
        vehicle that received high-level actions, the steps are the action's decomposition in the plan."""
        units: dict[str, list[str]] = {}
        for t in vv.tasks:
            if vv.states[t.task] is TaskState.COMPLETED:
                continue
            parent = t.params.get("parent")
            if isinstance(parent, str) and t.level == "low":
                units.setdefault(parent, []).append(t.task)
            else:
                units.setdefault(t.task, [])
        out: list[tuple[str, tuple[str, ...]]] = []
        for high, steps in units.items():
            if not steps:
                kids = [
                    a
                    for a in rt.plan.subjects(vocab.parentAction, URIRef(high))
                    if (a, vocab.PROV.wasInvalidatedBy, None) not in rt.plan
                ]
                kids.sort(key=lambda a: sequence_key(rt.plan.value(a, vocab.sequence)))
                steps = [str(a) for a in kids]
            out.append((high, tuple(steps)))
        return out

    def _orphan(self, rt: MissionRuntime, vv: VirtualVehicle, reason: str, trigger: str | None) -> None:
        """Record the work a vehicle whose plan ended left undone as a proposal (policy permitting)."""
        if self.adaptation == "off" or not rt.state.is_active:
            return
        units = self._units(rt, vv)
        if units:
            rt.proposals[vv.vehicle.iri] = Proposal(vv.vehicle.iri, units, reason, trigger)

    def _lost_contact(self, rt: MissionRuntime, vv: VirtualVehicle, event_iri: str, description: str) -> None:
        """An inferred mtrr:LostContact for a vehicle with a running plan: its work is proposed for
        reassignment; under ``auto`` its plan ends (ABORT sent, current task FAILED) and the work moves."""
        if self.adaptation == "off" or not rt.state.is_active or vv.finished:
            return
        units = self._units(rt, vv)
        if not units:
            return
        rt.proposals[vv.vehicle.iri] = Proposal(
            vv.vehicle.iri, units, f"lost contact with {vv.codename}: {description}", event_iri, lost=True
        )
        self._adapt(rt)

    def _end_lost(self, rt: MissionRuntime, vv: VirtualVehicle, reason: str) -> None:
        """End the plan of a vehicle that lost contact, before its work is reassigned: ABORT on its
        control topic (delivered if it comes back), current task FAILED, the rest SKIPPED."""
        if vv.finished:
            return
        now = self.clock()
        cur = vv.current()
        rest = [t for t in vv.tasks[vv.cursor + 1 :] if not vv.states[t.task].is_final]
        self.transport.publish(
            protocol.control_topic(vv.codename), protocol.control_message(rt.mission_id, "ABORT"), qos=1
        )
        vv.end(PlanState.FAILED, TaskState.FAILED)
        with self.history.batch() as b:
            if cur is not None:
                b.set_task_state(rt.mission_id, cur.task, TaskState.FAILED, now)
            for t in rest:
                b.set_task_state(rt.mission_id, t.task, TaskState.SKIPPED, now)
        self._release(vv)
        self.notify(
            "vehicle_plan_finished",
            rt.mission_id,
            vv.codename,
            {"outcome": vv.plan_state, "tasks": len(vv.tasks), "reason": reason},
        )

    def _candidates(self, rt: MissionRuntime, proposal: Proposal) -> dict[str, tuple[str, list[int]]]:
        """Vehicles of the mission able to take over units of ``proposal``, by the candidates query
        over plan, fleet and ontology: vehicle IRI → (level, indexes of the units it can take)."""
        from mtrr_kg.store.memory import MemoryStore
        from mtrr_kg.validation import plan_data_graph

        store = MemoryStore()
        try:
            store.load(plan_data_graph(rt.plan, self._fleet_graph).serialize(format="nt"), format="ntriples")
            out: dict[str, tuple[str, list[int]]] = {}
            for i, (high, _steps) in enumerate(proposal.units):
                rows = run_select(
                    store, "adaptation/candidates", action=URIRef(high), source=URIRef(proposal.source)
                )
                for row in rows:
                    iri = str(row["vehicle"])
                    indexes = out.setdefault(iri, (str(row["level"]), []))[1]
                    if i not in indexes:
                        indexes.append(i)
            return out
        finally:
            store.close()

    def _free(self, rt: MissionRuntime, iri: str) -> bool:
        """A vehicle of the mission that can take work now: its plan completed, reachable."""
        vv = rt.vehicles.get(iri)
        if vv is None or vv.plan_state != PlanState.COMPLETED or iri in rt.proposals:
            return False
        if self._vehicle_mission.get(vv.codename) not in (None, rt.mission_id):
            return False  # it has joined another mission since
        return self.registry.state(vv.codename, self.clock()) is Availability.AVAILABLE

    def _adapt(self, rt: MissionRuntime) -> None:
        """Move proposed work forward: under ``auto`` reassign what a free capable vehicle can take;
        under ``notify`` tell the operator the candidates (once per change of them); drop what no
        vehicle of the mission can ever take, or what waits when no vehicle is left running."""
        if not rt.state.is_active or not rt.proposals or self.adaptation == "off":
            return
        for source in list(rt.proposals):
            proposal = rt.proposals.get(source)
            if proposal is None:
                continue
            try:
                if self.adaptation == "auto":
                    self._reassign(rt, proposal, "manager", None)
                proposal = rt.proposals.get(source)
                if proposal is None:
                    continue
                capable = self._candidates(rt, proposal)
            except StoreError as exc:
                # A store outage: the proposal stays, the next report or tick tries again.
                log.error("reassignment of the work of %s deferred: %s", source, exc)
                continue
            except MtrrError as exc:
                log.error("reassignment of the work of %s failed: %s", source, exc)
                dropped = rt.proposals.pop(source, None)
                self.notify(
                    "reassignment_impossible",
                    rt.mission_id,
                    rt.vehicles[source].codename,
                    {"reason": str(exc), "actions": [u[0] for u in (dropped.units if dropped else [])]},
                )
                continue
            codename = rt.vehicles[source].codename
            running = [iri for iri in capable if iri in rt.vehicles and not rt.vehicles[iri].finished]
            free = [iri for iri in capable if self._free(rt, iri)]
            covered = {i for iri in capable for i in capable[iri][1]}
            actions = [u[0] for u in proposal.units]
            if not capable or (not running and not free and self.adaptation == "auto"):
                rt.proposals.pop(source)
                self.notify(
                    "reassignment_impossible",
                    rt.mission_id,
                    codename,
                    {
                        "reason": proposal.reason,
                        "actions": actions,
                        "why": "no vehicle of the mission can take this work"
                        if not capable
                        else "no capable vehicle of the mission is left running or reachable",
                    },
                )
                continue
            candidates = tuple(sorted(rt.vehicles[iri].codename for iri in capable))
            seen = candidates + tuple(sorted(rt.vehicles[i].codename for i in free))
            if proposal.notified == seen:
                continue
            proposal.notified = seen
            if self.adaptation == "notify":
                proposed = self._best(rt, free, capable) if free else None
                self.notify(
                    "reassignment_proposed",
                    rt.mission_id,
                    codename,
                    {
                        "reason": proposal.reason,
                        "trigger": proposal.trigger,
                        "actions": actions,
                        "candidates": [
                            {
                                "vehicle": rt.vehicles[iri].codename,
                                "level": capable[iri][0],
                                "free": iri in free,
                                "actions": [actions[i] for i in capable[iri][1]],
                            }
                            for iri in sorted(capable, key=lambda i: rt.vehicles[i].codename)
                        ],
                        "uncovered": [actions[i] for i in range(len(actions)) if i not in covered],
                        "accept": f"mtrr mission reassign {rt.mission_id} {codename}"
                        + (f" --to {rt.vehicles[proposed].codename}" if proposed else " --to VEHICLE"),
                    },
                )
            else:
                self.notify(
                    "reassignment_waiting",
                    rt.mission_id,
                    codename,
                    {
                        "reason": proposal.reason,
                        "actions": actions,
                        "candidates": list(candidates),
                        "why": "every capable vehicle is busy: the work goes to the first that is free",
                    },
                )

    @staticmethod
    def _best(rt: MissionRuntime, choices: list[str], capable: Mapping[str, tuple[str, list[int]]]) -> str:
        """The vehicle to take the work: the one that can take most of it; then one that plans
        onboard (it takes whole actions); then the first codename."""
        return min(
            choices,
            key=lambda iri: (-len(capable[iri][1]), capable[iri][0] != "high", rt.vehicles[iri].codename),
        )

    def _reassign(
        self,
        rt: MissionRuntime,
        proposal: Proposal,
        agent: Literal["manager", "operator"],
        target: VirtualVehicle | None,
    ) -> list[dict[str, Any]]:
        """Apply reassignments of ``proposal``'s units: to ``target`` (operator's choice) or to free
        capable vehicles, most units first. Returns the changes' details; the proposal keeps what is
        left (removed when nothing is)."""
        from mtrr_kg.adaptation import reassignment_change

        source_vv = rt.vehicles[proposal.source]
        if proposal.lost:
            # Judged lost, it may have gone on reporting since: take over only what is still undone.
            proposal.units = [u for u in self._units(rt, source_vv) if not self._reassigned(rt, u[0])]
        done: list[dict[str, Any]] = []
        while proposal.units:
            capable = self._candidates(rt, proposal)
            if target is not None:
                choices = [target.vehicle.iri] if target.vehicle.iri in capable else []
            else:
                choices = [iri for iri in capable if self._free(rt, iri)]
            if not choices:
                break
            best = self._best(rt, choices, capable)
            level, indexes = capable[best]
            units = [proposal.units[i] for i in indexes]
            change = reassignment_change(
                rt.plan,
                mission_id=rt.mission_id,
                mission_iri=rt.mission.iri,
                number=rt.changes + 1,
                source=proposal.source,
                target=best,
                level="high" if level == "high" else "low",
                units=units,
                agent=agent,
                policy=self.adaptation if agent == "manager" else "notify",
                time=self.clock(),
                reason=proposal.reason,
                trigger=proposal.trigger,
                target_codename=rt.vehicles[best].codename,
            )
            changed = self._validate_change(rt, change)
            if proposal.lost:
                # Only once the change is known to apply: a refused one leaves the vehicle its plan.
                self._end_lost(rt, source_vv, proposal.reason)
                proposal.lost = False
            self._commit_change(rt, change, changed)
            done.append({"number": change.number, **change.detail})
            proposal.units = [u for i, u in enumerate(proposal.units) if i not in indexes]
            if target is not None:
                break
        if not proposal.units:
            rt.proposals.pop(proposal.source, None)
        if done:
            self._tell_tasks(rt.mission_id)  # after the proposal went: its change was notified before
        return done

    def _apply_change(self, rt: MissionRuntime, change: PlanChange) -> None:
        """Validate and commit ``change`` (see :meth:`_validate_change`, :meth:`_commit_change`)."""
        self._commit_change(rt, change, self._validate_change(rt, change))

    def _validate_change(self, rt: MissionRuntime, change: PlanChange) -> Graph:
        """The plan after ``change``, when it conforms to the plan shapes; MissionError otherwise."""
        changed = change.changed(rt.plan)
        report = validate_plan(changed, self._fleet_graph)
        problems = [p.text() for p in report.problems]  # as `mtrr validate` explains them
        if rt.mode == "full":
            owner = {str(a): str(v) for a, v in changed.subject_objects(vocab.assignedTo)}
            problems += [
                f"action {a.iri} depends on {d}, an action of another vehicle: "
                "full mode cannot hold a task back"
                for a in change.actions
                for d in a.depends_on
                if owner.get(d, a.vehicle) != a.vehicle
            ]
        if problems:
            raise MissionError(
                f"plan change {change.number} of mission {rt.mission_id!r} refused: the plan after it "
                "does not conform:\n" + "\n".join(f"  - {p}" for p in problems)
            )
        return changed

    def _commit_change(self, rt: MissionRuntime, change: PlanChange, changed: Graph) -> None:
        """Write a validated change: the history first (the change, its new actions PENDING,
        withdrawn ones SKIPPED, one transaction: the record the graph and a restart follow), then
        the virtual vehicles (from the changed plan, in memory), then the mission graph — a graph
        that fails is retried on the next change or :meth:`tick`, and a restart replays it anyway.
        Notifies and dispatches what the change released."""
        from mtrr_kg.adaptation import to_ntriples

        now = self.clock()
        with self.history.batch() as b:
            b.record_plan_change(
                rt.mission_id,
                change.number,
                kind=change.kind,
                agent=change.agent,
                time=change.time,
                detail=change.detail,
                removed=to_ntriples(change.removed),
                added=to_ntriples(change.added),
                actions=change.actions,
            )
            for iri in change.withdrawn:
                b.set_task_state(rt.mission_id, iri, TaskState.SKIPPED, now)
        rt.plan = changed
        rt.changes = change.number
        self._replan(rt)
        self._graph_backlog.append((vocab.mission_graph(rt.mission_id), change.removed, change.added))
        self._write_graph_backlog()
        kind = "reassigned" if change.kind == "reassign" else "plan_edited"
        vehicle = rt.vehicles.get(str(change.detail.get("to") or change.detail.get("vehicle")))
        self.notify(
            kind,
            rt.mission_id,
            vehicle.codename if vehicle else None,
            {"number": change.number, "change": str(change.node), **change.detail},
        )
        self.writer.notify()
        if rt.state is MissionState.ACTIVE:
            self._dispatch(rt, list(rt.vehicles.values()))

    def _write_graph_backlog(self) -> None:
        """Write the plan changes the graph has not taken yet, in order (StoreError: left for later)."""
        self._backlog_tried = time.monotonic()
        while self._graph_backlog:
            mgraph, removed, added = self._graph_backlog[0]
            try:
                self._store_change(mgraph, removed, added)
                self.graph.flush()
            except StoreError as exc:
                log.error("plan change not yet in the graph (retried later): %s", exc)
                return
            self._graph_backlog.pop(0)

    def _store_change(
        self,
        mgraph: URIRef,
        removed: Iterable[tuple[Node, Node, Node]],
        added: Iterable[tuple[Node, Node, Node]],
    ) -> None:
        # A change only ever removes values of functional properties (sequence numbers), so taking
        # out every value of (s, p) takes out the one triple; replaying it is harmless.
        for s, p, _o in removed:
            run_update(self.graph, "store/remove-values", graph=mgraph, s=s, p=p)
        self.graph.add((s, p, o, mgraph) for s, p, o in added)

    def _replan(self, rt: MissionRuntime) -> None:
        """Rebuild every vehicle's task list (after a change), keeping states: the dispatch query,
        run over the changed plan and the fleet in memory (the graph store may be behind)."""
        from mtrr_kg.store.memory import MemoryStore

        mgraph = vocab.mission_graph(rt.mission_id)
        store = MemoryStore()
        try:
            store.load(rt.plan.serialize(format="nt"), format="ntriples", graph=mgraph)
            store.load(self._fleet_graph.serialize(format="nt"), format="ntriples", graph=vocab.FLEET_GRAPH)
            fresh = build_virtual_vehicles(
                store, rt.mission_id, {iri: vv.vehicle for iri, vv in rt.vehicles.items()}
            )
        finally:
            store.close()
        for iri, vv in rt.vehicles.items():
            was_finished = vv.finished
            vv.replan(fresh[iri].tasks)
            if was_finished and not vv.finished:
                self._vehicle_mission[vv.codename] = rt.mission_id
            elif vv.finished:
                self._release(vv)
        current = {c.task for vv in rt.vehicles.values() if (c := vv.pending_dispatch()) is not None}
        for task in [t for t in rt.waiting if t not in current]:
            del rt.waiting[task]

    def _reassigned(self, rt: MissionRuntime, iri: str) -> bool:
        """Whether action ``iri`` was copied to another vehicle by a reassignment."""
        return (None, vocab.PROV.wasDerivedFrom, URIRef(iri)) in rt.plan

    def _recovered(self, rt: MissionRuntime, vv: VirtualVehicle) -> bool:
        """Every action ``vv`` left undone was completed by a vehicle it was reassigned to."""
        states = self._states(rt)
        return all(self._done(rt, high, states) for high, _ in self._units(rt, vv))

    def _states(self, rt: MissionRuntime) -> dict[str, TaskState]:
        out: dict[str, TaskState] = {}
        for vv in rt.vehicles.values():
            for t in vv.tasks:
                out[t.task] = vv.states[t.task]
        return out

    def _done(self, rt: MissionRuntime, iri: str, states: Mapping[str, TaskState], depth: int = 0) -> bool:
        """Whether action ``iri`` counts as done for what depends on it: COMPLETED (a high-level action
        sent as steps: every step COMPLETED; a step of an action sent whole: the action COMPLETED);
        or a copy of it (reassignment) done; or withdrawn by an edit (a replaced action: its revisions
        done; a skipped one: nothing to wait for); a step, when the action it belongs to was copied
        or withdrawn and that is done."""
        if depth > 64:  # a malformed chain of changes: treat as not done rather than recurse forever
            return False
        node = URIRef(iri)
        P = vocab.PROV
        plan = rt.plan
        if (node, P.wasInvalidatedBy, None) in plan:
            revisions = [str(r) for r in plan.subjects(P.wasRevisionOf, node)]
            return all(self._done(rt, r, states, depth + 1) for r in revisions)
        if any(self._done(rt, str(c), states, depth + 1) for c in plan.subjects(P.wasDerivedFrom, node)):
            return True
        parent = plan.value(node, vocab.parentAction)
        if (
            parent is not None
            and ((None, P.wasDerivedFrom, parent) in plan or (parent, P.wasInvalidatedBy, None) in plan)
            and self._done(rt, str(parent), states, depth + 1)
        ):
            return True
        if iri in states:
            return states[iri] is TaskState.COMPLETED
        steps = [str(a) for a in plan.subjects(vocab.parentAction, node)]
        sent = [states[a] for a in steps if a in states]
        if sent:
            return all(s is TaskState.COMPLETED for s in sent)
        if parent is not None and str(parent) in states:
            return states[str(parent)] is TaskState.COMPLETED
        return False

    def _dependencies(self, rt: MissionRuntime, task: Task) -> set[str]:
        """The mtrr:dependsOn targets of ``task`` and of the action it is a step of."""
        node = URIRef(task.task)
        deps = {str(d) for d in rt.plan.objects(node, vocab.dependsOn)}
        parent = task.params.get("parent")
        if isinstance(parent, str):
            deps |= {str(d) for d in rt.plan.objects(URIRef(parent), vocab.dependsOn)}
        return deps

    def _waits_for(
        self, rt: MissionRuntime, task: Task, states: dict[str, TaskState] | None = None
    ) -> tuple[str, ...]:
        """The dependencies of ``task`` not yet done (``states``: the mission's, when computed)."""
        deps = self._dependencies(rt, task)
        if not deps:
            return ()
        states = states if states is not None else self._states(rt)
        return tuple(sorted(d for d in deps if not self._done(rt, d, states)))

    def _touched(self, rt: MissionRuntime, task: Task) -> set[str]:
        """The actions whose "done" may have changed when ``task`` completed: it, the action it is a
        step of, what either was copied or revised from (transitively), and their steps."""
        P = vocab.PROV
        out = {task.task}
        parent = task.params.get("parent")
        if isinstance(parent, str):
            out.add(parent)
        frontier = list(out)
        while frontier:
            node = URIRef(frontier.pop())
            for prop in (P.wasDerivedFrom, P.wasRevisionOf):
                for original in rt.plan.objects(node, prop):
                    if str(original) not in out:
                        out.add(str(original))
                        frontier.append(str(original))
        for high in list(out):
            out.update(str(a) for a in rt.plan.subjects(vocab.parentAction, URIRef(high)))
        return out

    def _release_waiting(self, rt: MissionRuntime, touched: set[str] | None = None) -> None:
        """Dispatch the held-back tasks whose dependencies are now done: those waiting for one of
        ``touched`` (every held task when None), the mission's states computed once; a held task no
        longer pending is forgotten."""
        held: list[VirtualVehicle] = []
        states: dict[str, TaskState] | None = None
        for task, (vehicle_iri, deps) in list(rt.waiting.items()):
            if touched is not None and touched.isdisjoint(deps):
                continue
            vv = rt.vehicles[vehicle_iri]
            cur = vv.pending_dispatch()
            if cur is None or cur.task != task:
                del rt.waiting[task]  # withdrawn, or its plan ended
                continue
            states = states if states is not None else self._states(rt)
            if not self._waits_for(rt, cur, states):
                held.append(vv)
        if held:
            self._dispatch(rt, held)

    # ------------------------------------------------------------------ restart
    def restore(self) -> list[str]:
        """Reload the fleet registry from the fleet graph and every active (or paused) mission from
        history and the graph, and continue: a current task without a dispatch record is sent now.
        A mission that cannot be restored is skipped with a ``mission_restore_failed`` notification
        (mtrr_kg/recovery.py). Returns the restored mission ids."""
        with self._lock:
            self.load_registry()
            try:  # what the graph lacks past its watermark (a crash), now that vehicles are known
                self.writer.flush()
            except StoreError as exc:
                log.warning("graph replay deferred, the graph refused it: %s", exc)
            # Availability survives the restart: a vehicle heard from just before it is available
            # now (until its freshness window passes), not "never seen" until it reports again.
            now = self.clock()
            codenames = [v.codename for v in self.fleet.values()]
            for codename, last in self.history.last_vector_times(codenames).items():
                self.registry.remember(codename, min(last, now), now)
            # One mission that cannot be restored is skipped and notified, never the manager's end.
            restored = recovery.restore_each(
                self,
                self.history.missions([MissionState.ACTIVE, MissionState.PAUSED]),
                lambda rec: self._restore_one(rec.id, rec.plan_text, rec.mode, rec.state),
            )
            self.writer.notify()
            return restored

    def _restore_one(self, mission_id: str, plan_text: str, mode: str, state: MissionState) -> None:
        # The history's own text, written by a start within its limits of the time: not capped now
        record = read_rdf(
            plan_text, name=f"history of mission {mission_id!r}", max_bytes=None, max_triples=None
        )
        mission = parse_mission(record)
        vehicles_all = parse_fleet(record)
        vehicles = {iri: vehicles_all[iri] for iri in mission.vehicles if iri in vehicles_all}
        mgraph = vocab.mission_graph(mission_id)
        skolem = _skolemizer(mission_id)
        coords, rest = _split_coordinates(record, URIRef(mission.iri))
        # Vehicle descriptions (of every vehicle recorded with the plan) are the fleet's, not the plan's.
        fleet_triples = {t for iri in vehicles_all for t in record.triples((URIRef(iri), None, None))}
        plan = Graph()
        for s, p, o in [*coords, *rest]:
            if (s, p, o) not in fleet_triples:
                plan.add((skolem(s), p, skolem(o)))
        if not self.graph.ask(load_query("store/mission-stored").text, {"missionGraph": mgraph}):
            # The embedded store lost the plan before it reached disk: store it again from history.
            self.graph.add((s, p, o, mgraph) for s, p, o in plan)
        # Replay the plan changes, in order, onto the plan and the graph (harmless when the graph has
        # them already: a removal takes a value out, the addition puts the same one back).
        changes = self.history.plan_changes(mission_id)
        for rec in changes:
            removed, added = from_ntriples(rec.removed), from_ntriples(rec.added)
            apply_to_graph(plan, removed, added)
            self._store_change(mgraph, removed, added)
        desc = Graph()
        for iri in vehicles:
            for p, o in record.predicate_objects(URIRef(iri)):
                desc.add((URIRef(iri), p, o))
        _add_vehicle_classes(desc, record)
        for iri in vehicles:
            run_update(self.graph, "store/delete-vehicle", fleetGraph=vocab.FLEET_GRAPH, vehicle=URIRef(iri))
        self.graph.add((s, p, o, vocab.FLEET_GRAPH) for s, p, o in desc)
        self._remember_fleet(desc, vehicles)
        vvs = build_virtual_vehicles(self.graph, mission_id, vehicles)
        states = self.history.task_states(mission_id)
        sent = {d.task.task for d in self.history.dispatches(mission_id)}
        for vv in vvs.values():
            vv.restore(states, sent)
        rt = MissionRuntime(mission, "full" if mode == "full" else "task", state, vvs, plan, len(changes))
        # Work left undone by a vehicle whose plan FAILED, not yet taken over, is proposed again (the
        # proposal itself, and a decline, are not persisted: docs/adaptation.md).
        for vv in vvs.values():
            # Only a FAILED plan: an ABORTED one may be the operator's choice, which proposes nothing.
            if vv.plan_state == PlanState.FAILED and state.is_active and self.adaptation != "off":
                units = [u for u in self._units(rt, vv) if not self._reassigned(rt, u[0])]
                if units:
                    rt.proposals[vv.vehicle.iri] = Proposal(
                        vv.vehicle.iri, units, f"plan of {vv.codename} ended {vv.plan_state} (restored)"
                    )
        self.missions[mission_id] = rt
        for vv in vvs.values():
            if not vv.finished:
                self._vehicle_mission[vv.codename] = mission_id
        if state is MissionState.ACTIVE:
            self._dispatch(rt, list(vvs.values()))
        self.notify("mission_restored", mission_id, None, rt.summary()["vehicles"])
        self._adapt(rt)
        self._check_mission_end(rt)

    # ------------------------------------------------------------------ inferred events
    def infer(self, *, flush: bool = True) -> list[EventChange]:
        """Run the event rules over the graph now (the serve loop calls this on a timer; the manager
        also runs them after its own flush at a mission's end). With ``flush``, held state vectors are
        committed and the graph writer flushed first, so the rules see every acknowledged report.

        Each event raised or cleared is notified to the operator (``event_inferred`` /
        ``event_cleared``, the class in ``detail``) and so recorded in history; returns them.
        Raises StoreError when the graph refuses (nothing is notified for what was not written).
        """
        with self._lock:
            if flush:
                self._flush_intake()
                self.writer.flush()
            scopes, now = self._scopes(), self.clock()
        # The rules run outside the manager's lock (about a second for 1,000 vehicles on a busy
        # machine: benchmarks/results/inference.md), so intake and task reports go on meanwhile; the
        # engine has its own lock and never re-opens a mission it saw end.
        changes = self.inference.evaluate(scopes, now)
        with self._lock:
            self._notify_events(changes)
        return changes

    def _scopes(self) -> list[MissionScope]:
        # Silence is measured from arrival on this manager's clock (the registry), never from the
        # vehicles' own stamps: a skewed vehicle clock neither delays nor hastens LostContact. A
        # vehicle not heard since a restart counts from the first evaluation (its remembered last
        # seen is a vehicle stamp: an hour-slow clock would make it look lost at once).
        contacts = self.registry.contacts
        return [
            MissionScope(
                rt.mission,
                dict(rt.vehicles),
                rt.state.is_active,
                heard={
                    iri: seen
                    for iri, vv in rt.vehicles.items()
                    if (c := contacts.get(vv.codename)) is not None and (seen := c.arrived) is not None
                },
            )
            for rt in self.missions.values()
        ]

    def _infer(self) -> list[EventChange]:
        changes = self.inference.evaluate(self._scopes(), self.clock())
        self._notify_events(changes)
        return changes

    def _notify_events(self, changes: list[EventChange]) -> None:
        for change in changes:
            e = change.event
            detail: dict[str, Any] = {
                "class": e.cls,
                "event": e.iri,
                "severity": e.severity,
                "description": e.description,
                "evidence": list(e.evidence),
            }
            if change.kind == "cleared":
                detail["reason"] = change.reason or "condition ended"
            kind = "event_inferred" if change.kind == "raised" else "event_cleared"
            self.notify(kind, e.mission_id, e.vehicle, detail)
        for change in changes:
            e = change.event
            rt = self.missions.get(e.mission_id)
            vv = rt.vehicles.get(e.vehicle_iri) if rt is not None else None
            if e.cls != "LostContact" or rt is None or vv is None:
                continue
            if change.kind == "raised":
                self._lost_contact(rt, vv, e.iri, e.description)
                self._check_mission_end(rt)
            elif (p := rt.proposals.get(e.vehicle_iri)) is not None and p.lost:
                # It came back before its plan was ended: nothing to take over.
                del rt.proposals[e.vehicle_iri]
                self.notify(
                    "reassignment_withdrawn",
                    rt.mission_id,
                    vv.codename,
                    {"reason": "contact regained", "actions": [u[0] for u in p.units]},
                )
                self._check_mission_end(rt)

    def _infer_guarded(self) -> None:
        # After the flush inside a report's handling: a graph failure must not fail the (committed)
        # report; the next infer() retries.
        try:
            self._infer()
        except StoreError as exc:
            log.error("event rules failed: %s", exc)

    # ------------------------------------------------------------------ helpers
    def notify(
        self, kind: str, mission: str | None, vehicle: str | None, detail: Mapping[str, Any]
    ) -> Notification:
        """Record a notification and send it to the operator."""
        n = Notification(self.clock(), mission, vehicle, kind, dict(detail))
        self.history.append_notification(n)
        self.transport.publish(protocol.NOTIFICATIONS, protocol.notification_message(n), qos=1)
        for cb in self._observers:
            cb(n)
        return n

    def persist_timings(self) -> None:
        """Write the accumulated per-report timings to history (aggregated rows)."""
        rows = self.ledger.drain()
        if not rows:
            return
        now = self.clock()
        with self.history.batch() as b:
            for mission, activity, sub, total, count in rows:
                b.record_timing(mission, activity, sub, total, now, count=count)

    def _runtime(self, mission_id: str) -> MissionRuntime:
        rt = self.missions.get(mission_id)
        if rt is None:
            record = self.history.mission(mission_id)
            if record is not None:  # ended under an earlier run: over, not unknown (mtrr_kg.recorded)
                raise recorded.ended_error(record)
            raise UnknownMission(f"no mission {mission_id!r} in this manager")
        return rt

    def _set_state(self, rt: MissionRuntime, state: MissionState, reason: str | None) -> None:
        self.history.set_mission_state(rt.mission_id, state, self.clock(), reason)
        rt.state = state
        if not state.is_active:
            for vv in rt.vehicles.values():
                self._release(vv)

    def _release(self, vv: VirtualVehicle) -> None:
        if self._vehicle_mission.get(vv.codename) == vv.mission_id:
            del self._vehicle_mission[vv.codename]

    def _check_mission_end(self, rt: MissionRuntime) -> None:
        if not rt.state.is_active or not all(vv.finished for vv in rt.vehicles.values()):
            return
        if rt.proposals:
            # Every vehicle is done; what is still proposed waits for the operator (policy notify):
            # `mtrr mission reassign` gives it to a vehicle, `--decline` lets the mission end.
            return
        # The final state says what happened (mtrr_kg/outcome.py): COMPLETED only when every
        # vehicle's work was done (a failed or aborted plan whose work its reassigned copies
        # completed counts as done), else PARTIAL, ABORTED or FAILED.
        outcome = self._outcome(rt)
        self._roll_up(rt)
        self._set_state(rt, outcome.state, f"every vehicle plan is over; {outcome.summary()}")
        self._record_outcome(rt, outcome)
        self.notify(outcome.notification, rt.mission_id, None, outcome.detail())
        self._flush_intake()
        self.persist_timings()
        self.writer.flush()
        self._infer_guarded()

    def _outcome(self, rt: MissionRuntime, *, aborted: bool = False) -> MissionOutcome:
        """Each vehicle's outcome and the mission's final state (mtrr_kg/outcome.py)."""
        recovered = functools.partial(self._recovered, rt)
        vehicles = [vehicle_outcome(vv, functools.partial(recovered, vv)) for vv in rt.vehicles.values()]
        for iri in rt.mission.vehicles:
            if iri not in rt.vehicles:  # dropped at the start: unavailable (docs/fleet.md)
                codename = self.fleet[iri].codename if iri in self.fleet else iri
                vehicles.append(VehicleOutcome(codename, iri, "DROPPED"))
        return MissionOutcome.judge(rt.mission_id, vehicles, aborted=aborted)

    def _record_outcome(self, rt: MissionRuntime, outcome: MissionOutcome) -> None:
        """Keep the outcome (status) and put it in the mission graph; the history holds its summary
        already, so a graph that refuses is logged, not fatal."""
        rt.outcome = outcome
        try:
            self.graph.add(outcome.quads(rt.mission.iri))
        except StoreError as exc:
            log.error("outcome of mission %r not in the graph: %s", rt.mission_id, exc)

    def _roll_up(self, rt: MissionRuntime) -> None:
        """Give a final state to the plan's actions that were never dispatched: a high-level action
        decomposed for a legacy vehicle takes its children's outcome; the other level of a vehicle
        that plans onboard is SKIPPED (it was not its level)."""
        dispatched: dict[str, TaskState] = {}
        children: dict[str, list[TaskState]] = {}
        for vv in rt.vehicles.values():
            for task in vv.tasks:
                dispatched[task.task] = vv.states[task.task]
                parent = task.params.get("parent")
                if isinstance(parent, str):
                    children.setdefault(parent, []).append(vv.states[task.task])
        now = self.clock()
        with self.history.batch() as b:
            for action in rt.mission.actions:
                if action.iri in dispatched:
                    continue
                kids = children.get(action.iri)
                if not kids:
                    outcome = TaskState.SKIPPED
                elif all(k is TaskState.COMPLETED for k in kids):
                    outcome = TaskState.COMPLETED
                else:
                    outcome = next(
                        (k for k in kids if k in (TaskState.FAILED, TaskState.ABORTED)), TaskState.SKIPPED
                    )
                b.set_task_state(rt.mission_id, action.iri, outcome, now)

    def set_limits(self, limits: Limits) -> None:
        """Use ``limits`` from now on (the report-rate buckets start full); see mtrr_kg/gate.py."""
        self.limits = limits
        self.gate = ReportGate(limits, self._knows, accept_unregistered=self.accept_unregistered)

    def _knows(self, codename: str) -> bool:
        """A vehicle the manager knows: registered, of a mission, or awaited by a pending start (a
        fleet given with a start registers its vehicles only once they answered)."""
        return codename in self.codename_iris or any(codename in w.vehicles for w in list(self._waits))

    def _within_limits(self, topic: str, payload: bytes) -> bool:
        # Checked before parsing (mtrr_kg/gate.py): a report from an unregistered vehicle, too
        # frequent or oversized costs no parse and no write, and one notification per burst at most.
        refusal = self.gate.check(topic, payload)
        if refusal is None:
            if self.accept_unregistered:
                self._announce(topic)
            return True
        if refusal.notify:
            log.warning("refused message on %s: %s", topic[:300], refusal.reason)
            self._guard(self.notify, refusal.kind, None, refusal.vehicle, refusal.detail)
        return False

    def _stamped_ahead(
        self, report: str, vehicle: str, msg_id: str, stamped: datetime, *, refuse: bool
    ) -> bool:
        """Whether a report is stamped beyond the tolerance ahead of the manager's clock; if so it is
        counted and, first of a run, notified (``clock_skew``) and logged (mtrr_kg/clock.py)."""
        flag = self.future_stamps.check(vehicle, stamped, self.clock())
        if flag is None:
            return False
        if flag.first:
            detail = flag.detail(report, msg_id, refused=refuse)
            log.warning("%s", detail["reason"])
            self.notify("clock_skew", self._vehicle_mission.get(vehicle), vehicle, detail)
        return True

    def _announce(self, topic: str) -> None:
        """Under ``accept_unregistered``: the first report of an unknown codename makes it known under
        its minted IRI (the one the graph writer would mint), until a fleet description registers it."""
        try:
            codename = protocol.vehicle_of(topic)[0]
        except MessageError:
            return
        if codename in self.codename_iris:
            return
        with self._lock:
            if codename not in self.codename_iris:
                self.codename_iris[codename] = str(vocab.data_iri("vehicle", codename))
                self._guard(self.notify, "vehicle_announced", None, codename, {"topic": topic})

    def _refuse_message(self, topic: str, exc: MessageError) -> None:
        log.warning("refused message on %s: %s", topic, exc)
        try:
            vehicle = protocol.vehicle_of(topic)[0]
        except MessageError:
            vehicle = None
        self._guard(self.notify, "message_refused", None, vehicle, {"topic": topic, "reason": str(exc)})

    def _guard(self, func: Callable[..., Any], *args: Any) -> None:
        # A transport handler must never die: a store outage or a bug in one report is logged and
        # notified, and the manager goes on with the next message.
        try:
            func(*args)
        except HistoryRefused as exc:
            # Refused for good (it would fail again): not left for redelivery, the operator is told.
            if args and func != self.notify:
                self._not_stored(args[0], exc)
            else:
                log.error("%s failed: %s", getattr(func, "__name__", func), exc)
        except StoreError as exc:
            log.error("%s failed: %s", getattr(func, "__name__", func), exc)
            if self.propagate_store_errors:
                raise
        except MtrrError as exc:
            log.error("%s failed: %s", getattr(func, "__name__", func), exc)
        except Exception:
            log.exception("unexpected error in %s", getattr(func, "__name__", func))


# ---------------------------------------------------------------------- pure helpers
def _decide(rt: MissionRuntime, vv: VirtualVehicle, task: Task, status: TaskStatus) -> _Decision:
    """What a report for ``task`` does, given the plan controller's state (pure)."""
    if not rt.state.is_active:
        return _Decision(False, f"mission is {rt.state.value}")
    if vv.finished:
        return _Decision(False, f"the vehicle plan is {vv.plan_state}")
    state = vv.states[task.task]
    if state.is_final:
        return _Decision(False, f"task is already {state.value}")
    if state is TaskState.PENDING:
        # Never sent (a paused mission, a task held by mtrr:dependsOn, or simply ahead in the plan):
        # a vehicle cannot be working on it, so its status is not believed.
        return _Decision(False, "task was never dispatched to the vehicle", notify=True)
    cur = vv.current()
    if rt.mode == "task" and (cur is None or cur.task != task.task):
        return _Decision(False, "task is not the vehicle's current task")
    if status is TaskStatus.RUNNING:
        return _Decision(True, None, TaskState.RUNNING)
    if status is TaskStatus.COMPLETED:
        return _Decision(True, None, TaskState.COMPLETED)
    if status is TaskStatus.FAILED:
        return _Decision(True, None, TaskState.FAILED, PlanState.FAILED)
    return _Decision(True, None, TaskState.ABORTED, PlanState.ABORTED)


def _label(plan: Graph, iri: str) -> str | None:
    label = plan.value(URIRef(iri), vocab.RDFS.label)
    return None if label is None else str(label)


def _add_vehicle_classes(descriptions: Graph, source: Graph) -> None:
    """Add to vehicle descriptions the classes the ontology's axioms (and the class axioms of the
    ``source`` fleet file) derive, such as mtrr:PlanningVehicle: they are stored with the description,
    where the dispatch query reads them."""
    for triple in vehicle_classes(descriptions, axioms=source):
        descriptions.add(triple)


def _as_graph(source: Graph | str | Path, what: str, limits: Limits) -> Graph:
    return read_plan_input(source, what, limits)


def _split_coordinates(
    plan: Graph, mission: URIRef
) -> tuple[list[tuple[Node, Node, Node]], list[tuple[Node, Node, Node]]]:
    """The mission's reference point and operating area (links and geometry nodes), and the rest."""
    coords: set[tuple[Node, Node, Node]] = set()
    for prop in (vocab.referencePoint, vocab.operatingArea):
        for geom in plan.objects(mission, prop):
            coords.add((mission, prop, geom))
            coords.update(plan.triples((geom, None, None)))
    rest = [t for t in plan if t not in coords]
    return sorted(coords), rest


def _skolemizer(mission_id: str) -> Callable[[Node], Node]:
    """Replace blank nodes by IRIs scoped to the mission, so stored plans have stable node names."""
    names: dict[BNode, URIRef] = {}

    def skolem(term: Node) -> Node:
        if isinstance(term, BNode):
            if term not in names:
                names[term] = vocab.data_iri("node", mission_id, str(len(names) + 1))
            return names[term]
        return term

    return skolem
