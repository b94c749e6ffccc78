"""A mission starts: validate, check availability, store, build its virtual vehicles, first dispatch.

:func:`start` runs the seed's steps in order, each timed as its sub-activity (mtrr_kg/timing.py):
:func:`validate` (shapes and preconditions; a refusal returns every reason and writes nothing),
:func:`check_availability` (SWARMs 4.2.1; may leave the start pending on a :class:`~.state.Wait`),
:func:`store` (the plan and the vehicles in the graph in one commit, then the mission in history)
and :func:`launch` (the dispatch query, the routing of reports, the first tasks).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path

from rdflib import BNode, Graph, URIRef
from rdflib.plugins.serializers.nt import _nt_row  # rdflib's own N-Triples line (escapes literals)
from rdflib.term import Node

from mtrr_kg import protocol, recovery, vocab
from mtrr_kg.errors import InputError, StoreError
from mtrr_kg.fleet import build_virtual_vehicles, plan_virtual_vehicles
from mtrr_kg.limits import Limits
from mtrr_kg.mission import ending
from mtrr_kg.mission.dispatch import Rider, dispatch
from mtrr_kg.mission.fleet import describe, replace_descriptions, request_state
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import Book, MissionRuntime, Mode, Triple, Wait
from mtrr_kg.model import Mission, MissionState, TaskState, Vehicle
from mtrr_kg.plan import parse_fleet, parse_mission
from mtrr_kg.registry import Availability
from mtrr_kg.start_check import Precheck, read_plan_input
from mtrr_kg.store.history import HistoryBatch
from mtrr_kg.timing import Stopwatch
from mtrr_kg.validation import PreconditionState, ValidationReport, cross_vehicle_dependencies, validate_plan
from mtrr_kg.validation.data import gc_paused

log = logging.getLogger("mtrr_kg.manager")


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


@dataclass(frozen=True)
class _Checked:
    """A plan that passed validation: its mission, the fleet it was checked against, its vehicles."""

    mission: Mission
    known: Graph
    report: ValidationReport
    vehicles: dict[str, Vehicle]


def start(
    book: Book,
    ports: Ports,
    plan_in: Graph | str | Path,
    fleet_in: Graph | str | Path | None,
    mode: Mode,
    on_done: Callable[[StartResult], None] | None = None,
    waited_ms: float | None = None,
    prechecked: Precheck | None = None,
) -> StartResult:
    """Start a mission (under the lock): the steps of the module docstring, in order."""
    with gc_paused():  # a large plan's graphs are long-lived: see validation/data.py
        return _start(book, ports, plan_in, fleet_in, mode, on_done, waited_ms, prechecked)


def _start(
    book: Book,
    ports: Ports,
    plan_in: Graph | str | Path,
    fleet_in: Graph | str | Path | None,
    mode: Mode,
    on_done: Callable[[StartResult], None] | None,
    waited_ms: float | None,
    prechecked: Precheck | None,
) -> StartResult:
    watch = Stopwatch()
    now = ports.clock()
    plan = as_graph(plan_in, "plan", ports.limits)
    fleet = as_graph(fleet_in, "fleet", ports.limits) if fleet_in is not None else None
    checked = validate(book, ports, plan, fleet, mode, prechecked)
    if isinstance(checked, StartResult):
        return checked
    mission, report = checked.mission, checked.report
    watch.lap("validate")

    # --- availability (SWARMs 4.2.1): each assigned vehicle heard from recently, else asked
    dropped: tuple[str, ...] = ()
    avail: dict[str, str] = {}
    if ports.settings.availability is not None:
        answered = check_availability(book, ports, checked, plan, fleet, mode, on_done, waited_ms)
        if isinstance(answered, StartResult):
            return answered
        dropped, avail = answered
    watch.lap("availability")
    if waited_ms is not None:
        watch.laps["availability"] += waited_ms

    stored_plan = store(book, ports, checked, plan, fleet, mode, now, watch)
    if isinstance(stored_plan, StartResult):
        return stored_plan

    laps: dict[str, float] = {}

    def record_laps(b: HistoryBatch) -> None:
        # The start's timings go into the commit of its first dispatch records (one commit, not
        # one per vehicle and one more for the timings); the laps end before it.
        watch.lap("publish_first")
        laps.update(watch.finish())
        write_start_timings(b, mission.mission_id, laps, ports.clock())

    rider = Rider("the start's timings", record_laps)
    # From here the history holds the mission ACTIVE: whatever fails now (a first task that
    # cannot be encoded, a bug) must not leave it so, or every restart would meet it again.
    try:
        rt, first = launch(
            book, ports, mission, checked.vehicles, stored_plan, mode, dropped, avail, watch, rider
        )
    except Exception as exc:
        reason = recovery.fail_recorded_start((book, ports), mission.mission_id, exc)
        return refused(ports, mission.mission_id, [reason], report)
    # Started: what follows is bookkeeping, whose failure does not undo the start.
    if not rider.committed:  # not written with the first dispatches (or that commit failed)
        if not laps:
            watch.lap("publish_first")
            laps = watch.finish()
        try:
            persist_start_timings(ports, mission.mission_id, laps)
        except StoreError as exc:
            log.error("start timings of mission %r not recorded: %s", mission.mission_id, exc)
    ports.notify(
        "mission_started",
        mission.mission_id,
        None,
        {"mode": mode, "vehicles": sorted(vv.codename for vv in rt.vehicles.values())},
    )
    ports.writer.notify()
    ending.check_mission_end(book, ports, rt)
    return StartResult(mission.mission_id, True, (), report, laps, first, dropped=dropped, availability=avail)


def validate(
    book: Book, ports: Ports, plan: Graph, fleet: Graph | None, mode: Mode, prechecked: Precheck | None
) -> _Checked | StartResult:
    """The plan, checked: shapes and preconditions against the fleet known now (reusing a check
    made before the lock when the state it assumed still holds); else the refusal."""
    try:
        mission = parse_mission(plan)
    except InputError as exc:
        return refused(ports, None, [str(exc)], None)
    known, state = start_context(book, ports, fleet)
    if prechecked is not None and prechecked.holds(known, state):
        report = prechecked.report  # validated before the lock was taken, against this very state
    else:
        report = validate_plan(plan, known, state=state)
    if not report.conforms:
        # The same lines as `mtrr validate` prints: each names its action, type and vehicle.
        return refused(ports, mission.mission_id, [p.text() for p in report.problems], report)
    vehicles_all = parse_fleet(known)
    missing = [v for v in mission.vehicles if v not in vehicles_all]
    if missing:
        return refused(
            ports,
            mission.mission_id,
            [f"vehicle {v} is not described in the fleet (give --fleet or load it first)" for v in missing],
            report,
        )
    crossing = _crossing_dependencies(mission) if mode == "full" else []
    if crossing:
        return refused(ports, mission.mission_id, crossing, report)
    return _Checked(mission, known, report, {iri: vehicles_all[iri] for iri in mission.vehicles})


def _crossing_dependencies(mission: Mission) -> list[str]:
    """Full mode: the mtrr:dependsOn links between actions of different vehicles, as reasons."""
    owner = {a.iri: a.vehicle for a in mission.actions}
    return [
        f"action {a.iri} depends on {d}, an action of another vehicle: full mode sends each "
        "vehicle's whole plan at once and cannot hold a task back (start it in task mode)"
        for a, d in cross_vehicle_dependencies(mission.actions, owner)
    ]


def start_context(book: Book, ports: Ports, fleet: Graph | None) -> tuple[Graph, PreconditionState]:
    """What a new plan is validated against: the known fleet (with ``fleet``) and the preconditions."""
    known = Graph()
    for triple in book.fleet_graph:
        known.add(triple)
    if fleet is not None:
        for triple in fleet:
            known.add(triple)
    state = PreconditionState(
        used_mission_ids=frozenset(
            {m.mission_id for m in ports.history.missions()}
            | set(book.missions)
            | {w.mission_id for w in book.waits if w.mission_id}
        ),
        busy_vehicles={
            **{iri: w.mission_id for w in book.waits if w.mission_id for iri in w.vehicle_iris},
            **{
                iri: mid
                for mid, rt in book.missions.items()
                if rt.state.is_active
                for iri, vv in rt.vehicles.items()
                if not vv.finished
            },
        },
    )
    return known, state


def check_availability(
    book: Book,
    ports: Ports,
    checked: _Checked,
    plan: Graph,
    fleet: Graph | None,
    mode: Mode,
    on_done: Callable[[StartResult], None] | None,
    waited_ms: float | None,
) -> StartResult | tuple[tuple[str, ...], dict[str, str]]:
    """The start's availability step: ``(dropped codenames, availability)`` to go on, or the
    pending or refused result to return. First pass (``waited_ms`` None): vehicles not available
    are asked and a wait is registered, whose resolution runs the start again with ``waited_ms``."""
    mission, vehicles, report = checked.mission, checked.vehicles, checked.report
    now = ports.clock()
    states = {v.codename: book.registry.state(v.codename, now) for v in vehicles.values()}
    avail = {c: s.value for c, s in states.items()}
    missing = sorted(c for c, s in states.items() if s is not Availability.AVAILABLE)
    if not missing:
        return (), avail
    policy = book.registry.policy
    if waited_ms is None:
        request_state(book, ports, missing, mission.mission_id)
        t0 = ports.monotonic()  # how long the start waited for answers: its availability lap

        def resolve() -> None:
            result = start(book, ports, plan, fleet, mode, None, (ports.monotonic() - t0) * 1000.0)
            if on_done is not None:
                on_done(result)

        book.waits.append(
            Wait(
                frozenset(missing),
                now + book.registry.request_timeout,
                resolve,
                mission.mission_id,
                frozenset(vehicles),
                {v.codename: iri for iri, v in vehicles.items()},
            )
        )
        ports.notify(
            "mission_waiting",
            mission.mission_id,
            None,
            {"vehicles": missing, "availability": avail, "timeout_s": policy.request_timeout},
        )
        return StartResult(mission.mission_id, False, (), report, pending=tuple(missing), availability=avail)
    reasons = [_unavailable_reason(book, c, avail[c]) for c in missing]
    if policy.on_unavailable == "drop" and len(missing) < len(states):
        return tuple(missing), avail
    if policy.on_unavailable == "drop":
        reasons.append("no vehicle of the mission is available: nothing to start")
    return replace(refused(ports, mission.mission_id, reasons, report), availability=avail)


def _unavailable_reason(book: Book, codename: str, availability: str) -> str:
    policy = book.registry.policy
    last = book.registry.contacts.get(codename)
    seen = (
        f"last seen {protocol.format_time(last.last_seen)}"
        if last is not None and last.last_seen is not None
        else "never seen by this manager"
    )
    return (
        f"vehicle {codename} is {availability}: no state vector or status within "
        f"{policy.request_timeout:g} s of a REPORT_STATE request "
        f"({seen}; freshness window {policy.freshness:g} s)"
    )


def store(
    book: Book,
    ports: Ports,
    checked: _Checked,
    plan: Graph,
    fleet: Graph | None,
    mode: Mode,
    now: datetime,
    watch: Stopwatch,
) -> Graph | StartResult:
    """Store coordinates, plan and vehicles in the graph (one commit), then the mission in history
    (no partial write: a history that refuses takes the graph copy with it). Returns the plan as
    stored (blank nodes named), which is also the runtime's plan; else the refusal."""
    mission, known, report = checked.mission, checked.known, checked.report
    mgraph = vocab.mission_graph(mission.mission_id)
    skolem = skolemizer(mission.mission_id)
    coords, rest = split_coordinates(plan, URIRef(mission.iri))
    # The plan as stored (blank nodes named): a restart then rebuilds the very same node names,
    # which the graph and later plan changes use. Also the runtime's plan (MissionRuntime.plan).
    stored_plan, lines = runtime_plan(coords, skolem)
    watch.lap("store_coordinates")
    lines += runtime_plan(rest, skolem, stored_plan)[1]
    # N-Triples (a subset of Turtle, so it reads back as Turtle), written line by line as the plan is
    # copied (one pass, no second walk of the graph); the same text goes to the graph store, which
    # parses it in one transaction with no per-term Python work (converting 100,000 rdflib quads one
    # by one took seconds), and to the history.
    plan_nt = "".join(lines)
    watch.lap("store_plan")
    # The assigned vehicles, and every other vehicle of a fleet given with the plan (it joins the
    # registry, so later plans may name it without a fleet).
    stored = {**checked.vehicles, **(parse_fleet(fleet) if fleet is not None else {})}
    vehicle_desc = describe(stored, known)
    watch.lap("store_vehicles")
    try:
        load_plan(ports, plan_nt, lines, mgraph)
    except (StoreError, InputError) as exc:
        if len(lines) > BULK_PLAN_TRIPLES:
            _clear_quietly(ports, mgraph)  # the bulk loader may have stored part of it
        return refused(ports, mission.mission_id, [f"the graph store refused the plan: {exc}"], report)
    watch.lap("store_plan")
    replace_descriptions(ports, stored, vehicle_desc)
    book.remember_fleet(vehicle_desc, stored)
    watch.lap("store_vehicles")

    # The history keeps the plan and the vehicles' descriptions: on restart they are re-stored if
    # the (not fsync'd) embedded graph lost them. Two N-Triples documents concatenated are one.
    plan_text = plan_nt + vehicle_desc.serialize(format="nt")
    try:
        ports.history.record_mission(
            mission, checked.vehicles, mode=mode, plan_text=plan_text, state=MissionState.ACTIVE, time=now
        )
    except StoreError as exc:
        ports.graph.clear(mgraph)  # no partial write: the graph copy goes too
        return refused(ports, mission.mission_id, [f"the history refused the mission: {exc}"], report)
    watch.lap("store_plan")
    return stored_plan


#: A plan of more triples than this goes into the graph store by its bulk loader (see :func:`load_plan`):
#: the transactional load of a 10,000-action plan (106,000 triples) took 2.5 s of CPU in RocksDB, the
#: bulk loader 0.6 s; a 62-action plan (about 700 triples) is loaded in a transaction.
BULK_PLAN_TRIPLES = 20_000


def load_plan(ports: Ports, plan_nt: str, lines: list[str], mgraph: URIRef) -> None:
    """The plan (``plan_nt``, its N-Triples ``lines``) into its mission graph.

    Up to :data:`BULK_PLAN_TRIPLES` triples in one transaction. A larger plan goes through the store's
    bulk loader, which is not atomic: a reader may see part of the plan while it loads (the mission is
    not in the history yet: not started), and a crash in the middle leaves part of it in the graph of
    a mission that never started, until the next start-up's restore empties it
    (:func:`~mtrr_kg.mission.restore.sweep_unstarted_missions`: a mission graph the history does not
    know and that holds no report). That graph is also emptied first, so a later start of the same
    mission id (never recorded, so still free) does not inherit it; a load that fails is emptied
    again."""
    if len(lines) <= BULK_PLAN_TRIPLES:
        ports.graph.load(plan_nt, "ntriples", graph=mgraph)
        return
    ports.graph.clear(mgraph)
    tail = f" <{mgraph}> .\n"
    # Each N-Triples line ends " .\n": the graph goes before that end (an N-Quads line).
    ports.graph.bulk_load("".join(line[:-3] + tail for line in lines))


def _clear_quietly(ports: Ports, mgraph: URIRef) -> None:
    try:
        ports.graph.clear(mgraph)
    except StoreError as exc:  # the refusal that follows says what failed first
        log.error("mission graph %s not emptied after a failed load: %s", mgraph, exc)


def launch(
    book: Book,
    ports: Ports,
    mission: Mission,
    vehicles: Mapping[str, Vehicle],
    stored_plan: Graph,
    mode: Mode,
    dropped: tuple[str, ...],
    avail: Mapping[str, str],
    watch: Stopwatch,
    also: Rider | None = None,
) -> tuple[MissionRuntime, dict[str, str | None]]:
    """Build a virtual vehicle per vehicle (the dispatch query), route their reports to the
    mission and publish the first actions (their records committed with what ``also`` writes).
    Returns the runtime and codename → first task."""
    # --- parse vehicles: one virtual vehicle each, by the dispatch query
    if dropped:
        drop_vehicles(ports, mission, vehicles, dropped, avail)
    taken = {iri: v for iri, v in vehicles.items() if v.codename not in dropped}
    # The plan as stored is in memory: read the dispatch order from it (linear), and ask the
    # dispatch query (which restore and plan changes use) only for a plan it cannot read alone.
    vvs = plan_virtual_vehicles(mission.mission_id, stored_plan, taken, planners(book, taken))
    if vvs is None:
        vvs = build_virtual_vehicles(ports.graph, mission.mission_id, taken)
    rt = MissionRuntime(mission, mode, MissionState.ACTIVE, vvs, stored_plan)
    watch.lap("parse_vehicles")

    # --- subscribe: route the vehicles' reports to this mission
    book.missions[mission.mission_id] = rt
    book.route(rt)
    watch.lap("subscribe")

    # --- publish the first actions
    return rt, dispatch(ports, rt, list(vvs.values()), also=also)


def planners(book: Book, vehicles: Mapping[str, Vehicle]) -> set[str]:
    """The vehicles whose stored description makes them plan onboard (what the dispatch query
    matches: the materialized mtrr:PlanningVehicle, or the mtrr:OnboardPlanning capability)."""
    fleet = book.fleet_graph
    return {
        iri
        for iri in vehicles
        if (URIRef(iri), vocab.RDF.type, vocab.PlanningVehicle) in fleet
        or (URIRef(iri), vocab.hasCapability, vocab.OnboardPlanning) in fleet
    }


def drop_vehicles(
    ports: Ports,
    mission: Mission,
    vehicles: Mapping[str, Vehicle],
    dropped: tuple[str, ...],
    avail: Mapping[str, str],
) -> None:
    """Start without ``dropped`` (``drop`` policy): their actions are SKIPPED, the operator told."""
    iris = {iri for iri, v in vehicles.items() if v.codename in dropped}
    now = ports.clock()
    with ports.history.batch() as b:
        for action in mission.actions:
            if action.vehicle in iris:
                b.set_task_state(mission.mission_id, action.iri, TaskState.SKIPPED, now)
    for codename in dropped:
        ports.notify(
            "vehicle_dropped",
            mission.mission_id,
            codename,
            {"availability": avail.get(codename), "reason": "unavailable when the mission started"},
        )


def refused(
    ports: Ports, mission_id: str | None, reasons: list[str], report: ValidationReport | None
) -> StartResult:
    """A refused start, notified (``mission_refused``) with every reason."""
    ports.notify("mission_refused", mission_id, None, {"reasons": reasons})
    return StartResult(mission_id, False, tuple(reasons), report)


def persist_start_timings(ports: Ports, mission_id: str, laps: Mapping[str, float]) -> None:
    with ports.history.batch() as b:
        write_start_timings(b, mission_id, laps, ports.clock())


def write_start_timings(b: HistoryBatch, mission_id: str, laps: Mapping[str, float], now: datetime) -> None:
    for sub, ms in laps.items():
        b.record_timing(mission_id, "start", sub, ms, now)


def as_graph(source: Graph | str | Path, what: str, limits: Limits) -> Graph:
    return read_plan_input(source, what, limits)


def runtime_plan(
    triples: list[Triple], skolem: Callable[[Node], Node], into: Graph | None = None
) -> tuple[Graph, list[str]]:
    """``triples`` skolemized, added to ``into`` (a new graph when None), and their N-Triples lines.

    A new graph is backed by rdflib's ``SimpleMemory`` store: the runtime plan is one graph, never a
    dataset, and the default store's per-context bookkeeping was a third of the cost of this copy
    (about 1 µs of 3 per triple, 106,000 triples at 10,000 actions)."""
    graph = into if into is not None else Graph(store="SimpleMemory")
    add = graph.add
    lines: list[str] = []
    line = lines.append
    for s, p, o in triples:
        t = (skolem(s), p, skolem(o))
        add(t)
        line(_nt_row(t))
    return graph, lines


def split_coordinates(plan: Graph, mission: URIRef) -> tuple[list[Triple], list[Triple]]:
    """The mission's reference point and operating area (links and geometry nodes), and the rest."""
    coords: set[Triple] = set()
    for prop in (vocab.referencePoint, vocab.operatingArea):
        for geom in plan.objects(mission, prop):
            coords.add((mission, prop, geom))
            coords.update(plan.triples((geom, None, None)))
    rest = [t for t in plan if t not in coords]
    return sorted(coords), rest


def skolemizer(mission_id: str) -> Callable[[Node], Node]:
    """Replace blank nodes by IRIs scoped to the mission, so stored plans have stable node names."""
    names: dict[BNode, URIRef] = {}

    def skolem(term: Node) -> Node:
        if isinstance(term, BNode):
            if term not in names:
                names[term] = vocab.data_iri("node", mission_id, str(len(names) + 1))
            return names[term]
        return term

    return skolem
