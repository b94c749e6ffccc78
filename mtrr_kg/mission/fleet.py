"""The fleet registry and availability: which vehicles the manager knows, whether each is in
contact, and the waits for vehicles asked for a fresh state (docs/fleet.md).

A vehicle heard from is available (:func:`heard`); time passing makes it stale or unreachable
(:func:`tick`); a pending start or a ``fleet status --refresh`` waits (:class:`~.state.Wait`) until
its vehicles answered or its deadline passed (:func:`check_waits`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping
from datetime import datetime
from typing import Any

from rdflib import Graph, URIRef

from mtrr_kg import protocol, vocab
from mtrr_kg.errors import InputError, MissionError, MissionRefused, UnknownVehicle
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import Book, Wait
from mtrr_kg.model import Vehicle
from mtrr_kg.plan import parse_fleet
from mtrr_kg.queries import run_update
from mtrr_kg.reasoning import vehicle_classes
from mtrr_kg.registry import (
    NO_MISSION,
    Availability,
    Transition,
    read_fleet_graph,
    remove_description,
    vehicle_row,
)

log = logging.getLogger("mtrr_kg.manager")


def load_fleet(book: Book, ports: Ports, fleet: Graph) -> dict[str, Vehicle]:
    """Register vehicle descriptions (validated by the fleet shapes) and store them in the fleet
    graph. Returns the vehicles read. Raises :class:`MissionRefused` when the fleet is invalid."""
    from mtrr_kg.validation import validate_fleet

    report = validate_fleet(fleet)
    if not report.conforms:
        raise MissionRefused("the fleet description does not conform:\n" + report.text())
    vehicles = parse_fleet(fleet)
    if not vehicles:
        raise MissionRefused("the fleet description describes no vehicle (mtrr:Vehicle, AUV, USV)")
    store_fleet(book, ports, fleet, vehicles)
    ports.graph.flush()  # the registry must survive a restart of the embedded store
    names = sorted(v.codename for v in vehicles.values())
    ports.notify("fleet_loaded", None, None, {"vehicles": names})
    return vehicles


def load_registry(book: Book, ports: Ports) -> dict[str, Vehicle]:
    """Reload the registry from the fleet graph: every vehicle described there is known again, so
    plans may name it without a fleet. Returns the vehicles."""
    desc = read_fleet_graph(ports.graph)
    try:
        vehicles = parse_fleet(desc)
    except InputError as exc:
        log.error("the fleet graph holds an unreadable vehicle description: %s", exc)
        return {}
    book.remember_fleet(desc, vehicles)
    return vehicles


def registered(book: Book, codename: str) -> Vehicle:
    """The registry's vehicle ``codename``; MissionError naming the known ones when unknown."""
    for v in book.fleet.values():
        if v.codename == codename:
            return v
    known = ", ".join(sorted(v.codename for v in book.fleet.values())) or "none"
    raise UnknownVehicle(f"no vehicle {codename!r} in the fleet registry (known: {known})")


def remove_vehicle(book: Book, ports: Ports, codename: str) -> Vehicle:
    """Remove a vehicle from the registry (fleet graph and memory); returns its record.

    Raises :class:`MissionError` when it is unknown, or in an active mission or a pending start
    (abort its plan first)."""
    vehicle = registered(book, codename)
    busy = book.busy(vehicle)
    if busy is not None:
        raise MissionError(
            f"vehicle {codename} is in active mission {busy!r}: abort its plan before removing it"
        )
    remove_description(ports.graph, vehicle.iri)
    ports.graph.flush()
    book.fleet_graph.remove((URIRef(vehicle.iri), None, None))
    del book.fleet[vehicle.iri]
    book.codename_iris.pop(codename, None)
    ports.notify("vehicle_removed", None, codename, {"iri": vehicle.iri})
    return vehicle


def fleet_list(book: Book, ports: Ports) -> list[dict[str, Any]]:
    """Every registered vehicle: codename, type, capabilities, planning level, last seen,
    availability (evaluated now) and active mission."""
    now = ports.clock()
    return [fleet_row(book, ports, v, now) for v in sorted(book.fleet.values(), key=lambda v: v.codename)]


def fleet_show(book: Book, ports: Ports, codename: str) -> dict[str, Any]:
    """One vehicle's registry entry, with its outstanding request and its description (Turtle)."""
    vehicle = registered(book, codename)
    row = fleet_row(book, ports, vehicle, ports.clock())
    deadline = book.registry.deadline(codename)
    row["request_deadline"] = None if deadline is None else protocol.format_time(deadline)
    desc = Graph()
    desc.bind("mtrr", vocab.MTRR_NS)
    for triple in book.fleet_graph.triples((URIRef(vehicle.iri), None, None)):
        desc.add(triple)
    row["description"] = desc.serialize(format="turtle")
    return row


def fleet_status(
    book: Book,
    ports: Ports,
    *,
    refresh: bool = False,
    on_done: Callable[[list[dict[str, Any]]], None] | None = None,
) -> list[dict[str, Any]] | None:
    """Availability of every registered vehicle now (the rows of :func:`fleet_list`); with
    ``refresh`` and ``on_done``, None, and ``on_done`` called once the vehicles asked answered."""
    now = ports.clock()
    ask = [
        v.codename
        for v in book.fleet.values()
        if book.registry.state(v.codename, now) is not Availability.AVAILABLE
    ]
    if refresh and ask:
        request_state(book, ports, ask)
        if on_done is not None:
            done = on_done
            book.waits.append(
                Wait(
                    frozenset(ask),
                    now + book.registry.request_timeout,
                    lambda: done(fleet_list(book, ports)),
                )
            )
            return None
    return fleet_list(book, ports)


def request_state(book: Book, ports: Ports, codenames: Iterable[str], mission_id: str | None = None) -> None:
    """Ask each vehicle for a state vector now: ``REPORT_STATE`` on its control topic, with
    ``mission_id`` (default: its active mission, else ``"-"``); its request timeout starts."""
    now = ports.clock()
    for codename in codenames:
        mid = mission_id or book.vehicle_mission.get(codename) or NO_MISSION
        ports.transport.publish(
            protocol.control_topic(codename), protocol.control_message(mid, "REPORT_STATE"), qos=1
        )
        book.registry.asked(codename, now)


def tick(book: Book, ports: Ports, now: datetime) -> list[Transition]:
    """Let time pass: notify every availability change and resolve the waits that are due."""
    transitions = book.registry.tick(now)
    for t in transitions:
        notify_transition(book, ports, t)
    check_waits(book, now)
    return transitions


def fleet_row(book: Book, ports: Ports, vehicle: Vehicle, now: datetime) -> dict[str, Any]:
    codename = vehicle.codename
    row = vehicle_row(
        vehicle,
        book.registry.state(codename, now),
        book.registry.contacts.get(codename),
        book.vehicle_mission.get(codename),
    )
    row["future_reports"] = ports.future_stamps.counts.get(codename, 0)  # mtrr_kg/clock.py
    return row


def heard(book: Book, ports: Ports, codename: str) -> None:
    """A message from ``codename`` arrived: it is available; waits on it may resolve."""
    now = ports.clock()
    t = book.registry.seen(codename, now)
    if t is not None:
        notify_transition(book, ports, t)
        if book.waits:
            check_waits(book, now)


def notify_transition(book: Book, ports: Ports, t: Transition) -> None:
    ports.notify(
        f"vehicle_{t.after.value}",
        book.vehicle_mission.get(t.codename),
        t.codename,
        {
            "before": t.before.value,
            "last_seen": None if t.last_seen is None else protocol.format_time(t.last_seen),
        },
    )


def check_waits(book: Book, now: datetime) -> None:
    """Resolve each wait whose vehicles all answered or whose deadline passed (once each)."""
    for w in list(book.waits):
        if w not in book.waits:  # resolved by a nested call
            continue
        answered = all(book.registry.state(c, now) is Availability.AVAILABLE for c in w.vehicles)
        if answered or now >= w.deadline:
            book.waits.remove(w)
            try:
                w.resolve()
            except Exception:  # a wait must never break the transport thread or the tick
                log.exception("resolving the wait for %s failed", ", ".join(sorted(w.vehicles)))


def store_fleet(book: Book, ports: Ports, fleet: Graph, vehicles: Mapping[str, Vehicle]) -> None:
    """Replace each vehicle's description in the fleet graph and the registry by ``fleet``'s (a
    reloaded fleet may drop a capability)."""
    described = describe(vehicles, fleet)
    replace_descriptions(ports, vehicles, described)
    book.remember_fleet(described, vehicles)


def replace_descriptions(ports: Ports, vehicles: Iterable[str], described: Graph) -> None:
    """Put ``described`` in the fleet graph in place of the descriptions of ``vehicles`` (IRIs)."""
    for iri in vehicles:
        run_update(ports.graph, "store/delete-vehicle", fleetGraph=vocab.FLEET_GRAPH, vehicle=URIRef(iri))
    ports.graph.add((s, p, o, vocab.FLEET_GRAPH) for s, p, o in described)


def describe(vehicles: Iterable[str], source: Graph) -> Graph:
    """The descriptions of ``vehicles`` (IRIs) in ``source``, with the classes its axioms derive.

    A vehicle's ``mtrr:currentState`` in ``source`` is left out: it is runtime state, which only the
    graph writer sets (from the vehicle's state vectors); a description is no place for it."""
    desc = Graph()
    for iri in vehicles:
        for p, o in source.predicate_objects(URIRef(iri)):
            if p != vocab.currentState:
                desc.add((URIRef(iri), p, o))
    add_vehicle_classes(desc, source)
    return desc


def add_vehicle_classes(descriptions: Graph, source: Graph) -> None:
    """Add to vehicle descriptions the classes the ontology's axioms (and the class axioms of the
    ``source`` fleet file) derive, such as mtrr:PlanningVehicle: they are stored with the description,
    where the dispatch query reads them."""
    for triple in vehicle_classes(descriptions, axioms=source):
        descriptions.add(triple)
