"""What every importer produces, and the one builder that turns it into a plan graph.

An importer (:mod:`.qgc`, :mod:`.neptus`) reads a foreign file into :class:`ImportedPlan`: per
vehicle, a list of :class:`Leg` (one high-level action each) made of :class:`Step` (its low-level
actions). :func:`build_plan_graph` then writes the plan in our vocabulary, two levels always, so the
same graph serves a vehicle that plans onboard (it receives the legs) and one that does not (it
receives the steps):

- a waypoint is a ``TRANSIT`` leg with one ``GOTO_WAYPOINT`` step;
- a loiter or station keeping is a ``HOVER`` leg with one ``HOVER`` step (the hold time in
  ``mtrr:duration``);
- a survey is a ``SURVEY`` leg over its polygon, its steps ``GOTO_WAYPOINT`` (to a row's start) and
  ``FOLLOW_ROW`` (along the row, to its end).

Sensors the source switches on become ``mtrr:needsCapability`` on the leg (its steps are parts of
it), so the shapes check that the assignee carries them whichever level it receives.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal

from rdflib import BNode, Graph, Literal, URIRef

from mtrr_kg import vocab as V
from mtrr_kg.errors import InputError
from mtrr_kg.interchange.geodesy import Position
from mtrr_kg.interchange.provenance import Provenance, add_provenance

__all__ = [
    "Findings",
    "ImportedPlan",
    "Leg",
    "Step",
    "build_plan_graph",
    "labelled",
    "polygon_wkt",
    "resolve_vehicles",
]

LEG_TASKS = ("TRANSIT", "SURVEY", "HOVER")
STEP_TASKS = ("GOTO_WAYPOINT", "FOLLOW_ROW", "HOVER")


@dataclass(frozen=True)
class Step:
    """One low-level action: where, and how (speed m/s, depth m, altitude above the seabed m, hold s)."""

    task: str
    at: Position
    speed: float | None = None
    depth: float | None = None
    altitude: float | None = None
    duration: float | None = None


@dataclass(frozen=True)
class Leg:
    """One high-level action and its steps.

    ``origin`` says where it came from in words (``"item 5"``, ``"plan q, node Goto1"``), ``key`` the
    same as an IRI-friendly slug; ``area`` is a survey's polygon (a ring, not closed); ``needs`` are
    capability local names (``"SideScanSonar"``).
    """

    task: str
    steps: tuple[Step, ...]
    origin: str
    key: str
    area: tuple[Position, ...] | None = None
    needs: frozenset[str] = frozenset()


@dataclass
class ImportedPlan:
    """A foreign plan read into our terms, before it becomes a graph."""

    mission_id: str
    legs: dict[str, list[Leg]]  # codename → legs, in execution order
    provenance: Provenance
    reference: Position | None = None
    area: tuple[Position, ...] | None = None
    notes: list[str] = field(default_factory=list)


class Findings:
    """What an importer could not take (refusals) and what it changed on the way (notes).

    Refusals end the import with one :class:`InputError` listing them all, unless
    ``skip_unsupported``: then each refused element is left out and listed among the notes.
    """

    def __init__(self, label: str, skip_unsupported: bool) -> None:
        self.label = label
        self.skip_unsupported = skip_unsupported
        self.refused: list[str] = []
        self.notes: list[str] = []

    def unsupported(self, where: str, what: str) -> None:
        self.refused.append(f"{where}: {what}")

    def note(self, text: str) -> None:
        self.notes.append(text)

    def finish(self) -> list[str]:
        """The notes, the skipped elements among them; InputError when refusals are not skipped."""
        if self.refused and not self.skip_unsupported:
            listed = "\n".join(f"  - {r}" for r in self.refused)
            raise InputError(
                f"{self.label}: {len(self.refused)} element(s) cannot be imported:\n{listed}",
                hint="--skip-unsupported imports the rest and lists what it left out",
            )
        return [*self.notes, *(f"skipped {r}" for r in self.refused)]


def labelled(label: str, exc: InputError) -> InputError:
    """``exc`` with its message prefixed by ``label`` (the file), unless it already names it."""
    if exc.message.startswith(label):
        return exc
    return InputError(f"{label}: {exc.message}", hint=exc.hint)


def resolve_vehicles(
    codenames: Sequence[str], fleet: Mapping[str, str] | None
) -> tuple[dict[str, URIRef], list[str]]:
    """Codename → vehicle IRI, from ``fleet`` (codename → IRI) when given, else minted.

    Raises:
        InputError: a codename that is not in ``fleet``.
    """
    iris: dict[str, URIRef] = {}
    notes: list[str] = []
    for codename in codenames:
        if fleet is None:
            iris[codename] = V.data_iri("vehicle", codename)
        elif codename in fleet:
            iris[codename] = URIRef(fleet[codename])
        else:
            known = ", ".join(sorted(fleet)) or "none"
            raise InputError(
                f"vehicle {codename!r} is not in the fleet (known: {known})",
                hint="give the fleet description that names it with --fleet FLEET.ttl",
            )
    if fleet is None and codenames:
        notes.append(
            "no fleet given: vehicles named "
            + ", ".join(f"{c} = <{iris[c]}>" for c in codenames)
            + "; pass --fleet to use the IRIs of your fleet description"
        )
    return iris, notes


def polygon_wkt(ring: Sequence[Position]) -> str:
    """``POLYGON((lon lat, …))``, closed."""
    points = [*ring, ring[0]] if ring[0] != ring[-1] else list(ring)
    inner = ", ".join(p.wkt()[len("POINT(") : -1] for p in points)
    return f"POLYGON(({inner}))"


def _decimal(value: float) -> Literal:
    return Literal(Decimal(repr(float(value))), datatype=V.XSD.decimal)


def _geometry(graph: Graph, subject: URIRef, prop: URIRef, wkt: str) -> None:
    node = BNode()
    graph.add((subject, prop, node))
    graph.add((node, V.RDF.type, V.GEO.Geometry))
    graph.add((node, V.GEO.asWKT, Literal(wkt, datatype=V.GEO.wktLiteral)))


def _same(values: Sequence[float | None]) -> float | None:
    return values[0] if values and all(v == values[0] for v in values) else None


def _parameters(
    graph: Graph,
    action: URIRef,
    speed: float | None,
    depth: float | None,
    altitude: float | None,
    duration: float | None,
) -> None:
    for prop, value in (
        (V.speed, speed),
        (V.depth, depth),
        (V.altitude, altitude),
        (V.duration, duration),
    ):
        if value is not None:
            graph.add((action, prop, _decimal(value)))


def build_plan_graph(plan: ImportedPlan, vehicles: Mapping[str, URIRef]) -> Graph:
    """The plan graph of ``plan``: mission, plan, two-level actions, provenance.

    ``vehicles`` maps every codename of ``plan.legs`` to its IRI.

    Raises:
        InputError: the plan has no action at all (everything was skipped or there was nothing).
    """
    if not any(plan.legs.values()):
        raise InputError(f"{plan.provenance.file_name}: nothing to import: no action for any vehicle")
    g = Graph()
    g.bind("mtrr", V.MTRR)
    g.bind("geo", V.GEO)
    g.bind("prov", V.PROV)
    mission = V.data_iri("mission", plan.mission_id)
    plan_node = V.data_iri("plan", plan.mission_id)
    g.add((mission, V.RDF.type, V.Mission))
    g.add((mission, V.missionId, Literal(plan.mission_id)))
    g.add((mission, V.hasPlan, plan_node))
    g.add((plan_node, V.RDF.type, V.MissionPlan))
    if plan.reference is not None:
        _geometry(g, mission, V.referencePoint, plan.reference.wkt())
    if plan.area is not None:
        _geometry(g, mission, V.operatingArea, polygon_wkt(plan.area))
    for codename, legs in plan.legs.items():
        if not legs:
            continue
        vehicle = vehicles[codename]
        g.add((mission, V.assignedVehicle, vehicle))
        low_seq = 0
        for high_seq, leg in enumerate(legs, start=1):
            high = V.data_iri("action", plan.mission_id, codename, f"{high_seq}-{leg.key}")
            g.add((plan_node, V.hasAction, high))
            g.add((high, V.RDF.type, V.HighLevelAction))
            g.add((high, V.taskType, V.MTRR[leg.task]))
            g.add((high, V.assignedTo, vehicle))
            g.add((high, V.sequence, Literal(high_seq)))
            g.add((high, V.RDFS.comment, Literal(f"{plan.provenance.tool}: {leg.origin}")))
            if leg.area is not None:
                _geometry(g, high, V.target, polygon_wkt(leg.area))
            else:
                _geometry(g, high, V.target, leg.steps[-1].at.wkt())
            steps = leg.steps
            _parameters(
                g,
                high,
                _same([s.speed for s in steps]),
                _same([s.depth for s in steps]),
                _same([s.altitude for s in steps]),
                steps[-1].duration if leg.task == "HOVER" else None,
            )
            for cap in sorted(leg.needs):
                g.add((high, V.needsCapability, V.MTRR[cap]))
            for step_no, step in enumerate(steps, start=1):
                low_seq += 1
                low = V.data_iri("action", plan.mission_id, codename, f"{high_seq}-{leg.key}", str(step_no))
                g.add((plan_node, V.hasAction, low))
                g.add((low, V.RDF.type, V.LowLevelAction))
                g.add((low, V.taskType, V.MTRR[step.task]))
                g.add((low, V.assignedTo, vehicle))
                g.add((low, V.sequence, Literal(low_seq)))
                g.add((low, V.parentAction, high))
                _geometry(g, low, V.target, step.at.wkt())
                _parameters(g, low, step.speed, step.depth, step.altitude, step.duration)
    add_provenance(g, plan_node, plan.provenance)
    return g
