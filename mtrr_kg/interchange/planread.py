"""A plan graph read back into legs and steps, for the exporters.

The inverse of :func:`mtrr_kg.interchange.common.build_plan_graph` on the plans it writes, and a
best effort on any valid plan: a vehicle's low-level actions are grouped under their high-level
parent (in the order the dispatcher sends them: the parent's sequence, then their own); a low-level
action without a parent is a leg of its own; a high-level action without steps becomes its own
single step when that has a meaning (TRANSIT → GOTO_WAYPOINT, HOVER → HOVER).
"""

from __future__ import annotations

from dataclasses import dataclass

from rdflib import Graph, Literal, URIRef
from shapely import wkt as shapely_wkt
from shapely.errors import ShapelyError
from shapely.geometry import Point, Polygon

from mtrr_kg import vocab as V
from mtrr_kg.errors import InputError
from mtrr_kg.interchange.common import LEG_TASKS, STEP_TASKS, Leg, Step
from mtrr_kg.interchange.geodesy import Position
from mtrr_kg.model import Action
from mtrr_kg.plan import local_name, parse_mission
from mtrr_kg.store.base import GraphStore

__all__ = ["VehiclePlan", "stored_mission", "vehicle_codenames", "vehicle_plan"]


@dataclass(frozen=True)
class VehiclePlan:
    """One vehicle's part of a mission, as legs; with the mission's geography and the vehicle's kind."""

    mission_id: str
    codename: str
    kind: str | None  # "AUV", "USV" or None when the graph does not say
    legs: tuple[Leg, ...]
    reference: Position | None
    area: tuple[Position, ...] | None


def _geometry(wkt: str | None, where: str) -> Point | Polygon | None:
    if wkt is None:
        return None
    try:
        geom = shapely_wkt.loads(wkt)
    except (ShapelyError, ValueError) as exc:
        raise InputError(f"{where}: target is not WKT: {exc}") from None
    if not isinstance(geom, Point | Polygon):
        raise InputError(f"{where}: target {wkt!r} is neither a point nor a polygon")
    return geom


def _ring(poly: Polygon) -> tuple[Position, ...]:
    coords = list(poly.exterior.coords)[:-1]
    return tuple(Position(lat=y, lon=x) for x, y in coords)


def _float(graph: Graph, node: URIRef, prop: URIRef) -> float | None:
    value = graph.value(node, prop)
    return float(value.toPython()) if isinstance(value, Literal) else None


def vehicle_codenames(graph: Graph) -> dict[str, str]:
    """Codename → IRI of every vehicle the graph describes or the mission assigns (by local name
    when the graph has no codename for it)."""
    names: dict[str, str] = {}
    for vehicle in set(graph.objects(None, V.assignedVehicle)):
        code = graph.value(vehicle, V.codename)
        names[str(code) if code is not None else local_name(str(vehicle))] = str(vehicle)
    return names


def _step(graph: Graph, action: Action, task: str) -> Step:
    geom = _geometry(action.target_wkt, f"action {action.iri}")
    if not isinstance(geom, Point):
        raise InputError(
            f"action {action.iri}: a {task} step needs a point target, not {action.target_wkt!r}"
        )
    return Step(
        task=task,
        at=Position(lat=geom.y, lon=geom.x),
        speed=action.speed,
        depth=action.depth,
        altitude=action.altitude,
        duration=_float(graph, URIRef(action.iri), V.duration),
    )


def vehicle_plan(graph: Graph, codename: str) -> VehiclePlan:
    """The legs of vehicle ``codename`` in the one mission of ``graph``.

    Raises:
        InputError: no such vehicle in the mission, no action for it, or an action with no
            equivalent in the exchange formats (its task type named).
    """
    mission = parse_mission(graph)
    names = vehicle_codenames(graph)
    if codename not in names:
        known = ", ".join(sorted(names)) or "none"
        raise InputError(f"mission {mission.mission_id}: no vehicle {codename!r} (its vehicles: {known})")
    iri = names[codename]
    mine = [a for a in mission.actions if a.vehicle == iri]
    if not mine:
        raise InputError(f"mission {mission.mission_id}: vehicle {codename} has no action")
    highs = sorted((a for a in mine if a.level == "high"), key=lambda a: a.sequence)
    by_parent: dict[str | None, list[Action]] = {}
    for a in mine:
        if a.level == "low":
            by_parent.setdefault(a.parent, []).append(a)
    legs = [
        _high_leg(graph, high, sorted(by_parent.pop(high.iri, []), key=lambda a: a.sequence))
        for high in highs
    ]
    legs += _orphan_legs(graph, by_parent)
    ref = _geometry(mission.reference_wkt, f"mission {mission.mission_id} reference point")
    area = _geometry(mission.area_wkt, f"mission {mission.mission_id} operating area")
    kind = None
    types = set(graph.objects(URIRef(iri), V.RDF.type))
    if V.AUV in types:
        kind = "AUV"
    elif V.USV in types:
        kind = "USV"
    return VehiclePlan(
        mission_id=mission.mission_id,
        codename=codename,
        kind=kind,
        legs=tuple(legs),
        reference=Position(lat=ref.y, lon=ref.x) if isinstance(ref, Point) else None,
        area=_ring(area) if isinstance(area, Polygon) else None,
    )


def _high_leg(graph: Graph, high: Action, children: list[Action]) -> Leg:
    """The leg of high-level action ``high``: its low-level ``children`` as steps, or itself as one
    step (a SURVEY needs its rows)."""
    if high.task_type not in LEG_TASKS:
        raise InputError(
            f"action {high.iri}: task type {high.task_type} has no equivalent in QGroundControl or "
            f"Neptus plans (exported: {', '.join(LEG_TASKS)})"
        )
    steps: list[Step] = []
    for child in children:
        if child.task_type not in STEP_TASKS:
            raise InputError(
                f"action {child.iri}: task type {child.task_type} has no equivalent in QGroundControl "
                f"or Neptus plans (exported: {', '.join(STEP_TASKS)})"
            )
        steps.append(_step(graph, child, child.task_type))
    if not steps:
        if high.task_type == "SURVEY":
            raise InputError(f"action {high.iri}: a SURVEY without low-level rows cannot be exported")
        steps.append(_step(graph, high, "GOTO_WAYPOINT" if high.task_type == "TRANSIT" else "HOVER"))
    geom = _geometry(high.target_wkt, f"action {high.iri}")
    return Leg(
        task=high.task_type,
        steps=tuple(steps),
        origin=f"action {high.iri}",
        key=local_name(high.iri),
        area=_ring(geom) if isinstance(geom, Polygon) else None,
        needs=frozenset(local_name(str(c)) for c in graph.objects(URIRef(high.iri), V.needsCapability)),
    )


def _orphan_legs(graph: Graph, by_parent: dict[str | None, list[Action]]) -> list[Leg]:
    """Low-level actions whose parent is not one of this vehicle's high-level actions: a leg each."""
    legs: list[Leg] = []
    for parent, orphans in sorted(by_parent.items(), key=lambda kv: str(kv[0])):
        for orphan in sorted(orphans, key=lambda a: a.sequence):
            if orphan.task_type not in STEP_TASKS:
                raise InputError(f"action {orphan.iri}: task type {orphan.task_type} cannot be exported")
            step = _step(graph, orphan, orphan.task_type)
            legs.append(
                Leg(
                    task="HOVER" if step.task == "HOVER" else "TRANSIT",
                    steps=(step,),
                    origin=f"action {orphan.iri} (parent {parent})",
                    key=local_name(orphan.iri),
                )
            )
    return legs


def stored_mission(store: GraphStore, mission_id: str) -> Graph:
    """Mission ``mission_id`` as the manager stored it (its named graph: plan, statuses, …) together
    with the fleet graph (the vehicles' codenames and classes).

    Raises:
        InputError: the store holds no such mission.
    """
    graph = Graph()
    stored = store.export("nt", graph=V.mission_graph(mission_id))
    if not stored.strip():
        raise InputError(
            f"no mission {mission_id!r} in the graph store",
            hint="give the plan file with --plan, or the store with --graph / --data",
        )
    graph.parse(data=stored.decode("utf-8"), format="nt")
    graph.parse(data=store.export("nt", graph=V.FLEET_GRAPH).decode("utf-8"), format="nt")
    return graph
