"""Plan and fleet validation: SHACL shapes, geometry checks and mission preconditions, explained.

What is checked lives in ``shapes/`` (plan.ttl, fleet.ttl) and in the ontology (which capabilities
and vehicle classes a task type needs); this module runs it and explains the outcome in plan terms.

How it runs, and why:

* The data graph is the plan, the fleet and a small extract of the ontology (class hierarchy,
  individuals' types, task type requirements), merged once per call.
* Core SHACL constraints run in pySHACL.
* The shapes' SPARQL constraints (``sh:sparql``) run on an in-memory Oxigraph copy of the same data
  graph, with ``$this`` pre-bound through query substitutions. They are standard SHACL-SPARQL and
  any engine gives the same results (a test checks this against pySHACL on every test plan); pySHACL
  0.40 re-parses each query per focus node with rdflib, which costs over 100 ms per plan where
  Oxigraph takes about 5 ms.
* WKT parsing and "target inside the operating area" use shapely (SHACL has no geometry functions).
* Preconditions (mission id already used, vehicle busy) come from the manager's state.

Every finding becomes a :class:`Problem` and a ``sh:ValidationResult`` in the report graph.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from functools import cache
from typing import Any

import pyoxigraph as ox
import pyshacl
import shapely
import shapely.errors
from rdflib import BNode, Graph, Literal, URIRef
from rdflib.term import Node

from mtrr_kg import vocab as V
from mtrr_kg.errors import InputError
from mtrr_kg.plan import local_name
from mtrr_kg.resources import ontology_dir, shapes_dir

__all__ = [
    "PreconditionState",
    "Problem",
    "ValidationReport",
    "plan_data_graph",
    "validate_fleet",
    "validate_plan",
]

SH = V.SH
MTRRSH = "https://w3id.org/mtrr/shapes#"
_SH_PREFIX = "http://www.w3.org/ns/shacl#"


@dataclass(frozen=True)
class PreconditionState:
    """The manager's state a new mission is checked against.

    Attributes:
        used_mission_ids: ids of every mission the manager knows (active or finished).
        busy_vehicles: vehicle IRI → id of the active (or paused) mission holding it.
    """

    used_mission_ids: frozenset[str] = frozenset()
    busy_vehicles: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Problem:
    """One finding, in plan terms.

    Attributes:
        focus: IRI (or blank node label) of the node at fault: the action when one is involved.
        message: what is wrong, in plan terms.
        constraint: IRI of the shape or constraint that found it (``mtrrsh:…``).
        severity: ``"Violation"``, ``"Warning"`` or ``"Info"``.
        kind: ``"action"``, ``"mission"``, ``"plan"``, ``"vehicle"`` or ``"node"``.
        action: the action's IRI when the problem is about an action.
        task_type: the action's task type (local name), when known.
        vehicle: codename of the vehicle concerned, when known.
        mission_id: the mission's id, when the problem is about the mission.
        path: the property concerned (IRI), when known.
        value: the offending value, when there is one.
    """

    focus: str
    message: str
    constraint: str
    severity: str = "Violation"
    kind: str = "node"
    action: str | None = None
    task_type: str | None = None
    vehicle: str | None = None
    mission_id: str | None = None
    path: str | None = None
    value: str | None = None

    def subject(self) -> str:
        """The node described for a reader: ``action …/a1 (SURVEY, PORTO1)``, ``mission … ('fig4')``."""
        if self.kind == "action":
            details = ", ".join(x for x in (self.task_type, self.vehicle) if x)
            return f"action {self.focus}" + (f" ({details})" if details else "")
        if self.kind == "mission":
            return f"mission {self.focus}" + (f" ('{self.mission_id}')" if self.mission_id else "")
        if self.kind == "plan":
            return f"plan {self.focus}"
        if self.kind == "vehicle":
            if self.vehicle and self.message.startswith(f"vehicle {self.vehicle} "):
                return f"vehicle {self.focus}"
            return f"vehicle {self.vehicle} ({self.focus})" if self.vehicle else f"vehicle {self.focus}"
        return self.focus

    def text(self) -> str:
        """One line: subject, message and, for core constraints, the property and value."""
        extra = []
        if self.path and local_name(self.path) not in self.message:
            extra.append(f"property {_curie(self.path)}")
        if self.value is not None and self.value not in self.message and self.value != self.focus:
            extra.append(f"value {self.value}")
        suffix = f" [{'; '.join(extra)}]" if extra else ""
        return f"{self.subject()}: {self.message}{suffix}"


@dataclass
class ValidationReport:
    """The outcome of a validation: conformance, explained problems, and the SHACL report graph.

    ``graph`` is a standard SHACL validation report (one ``sh:ValidationReport`` with
    ``sh:conforms`` and a ``sh:ValidationResult`` per finding, precondition findings included).
    """

    conforms: bool
    problems: list[Problem]
    graph: Graph

    def text(self) -> str:
        """A human summary: one line per problem, sorted."""
        if self.conforms:
            return "conforms: yes"
        lines = [f"conforms: no ({len(self.problems)} problem{'s' if len(self.problems) != 1 else ''})"]
        lines += [f"- {p.text()}" for p in self.problems]
        return "\n".join(lines)

    def to_json(self) -> str:
        """``{"conforms": bool, "problems": [{focus, message, constraint, …, "text"}]}`` as JSON text."""
        problems = [{**asdict(p), "text": p.text()} for p in self.problems]
        return json.dumps({"conforms": self.conforms, "problems": problems}, indent=2, ensure_ascii=False)

    def to_turtle(self) -> str:
        """The SHACL validation report graph in Turtle."""
        return self.graph.serialize(format="turtle")


# --- Resources, loaded once ---------------------------------------------------------------------


@cache
def _ontology() -> Graph:
    g = Graph()
    for name in ("mtrr.ttl", "imports.ttl"):
        g.parse(ontology_dir() / name, format="turtle")
    return g


@cache
def _ontology_extract() -> Graph:
    """The part of the ontology the shapes need as data: named-class hierarchy, the types of named
    individuals (capabilities, task types, states) and the task types' requirements. The whole
    ontology (about 800 triples) would double the data graph of a large plan for no benefit."""
    out = Graph()
    for s, p, o in _ontology():
        if not isinstance(s, URIRef) or not isinstance(o, URIRef):
            continue
        if (
            p == V.RDFS.subClassOf
            or p in (V.requiresCapability, V.requiresVehicleClass)
            or (p == V.RDF.type and str(o).startswith(V.MTRR_NS))
        ):
            out.add((s, p, o))
    return out


@dataclass(frozen=True)
class _SparqlConstraint:
    shape: URIRef
    constraint: URIRef
    target_class: URIRef
    query: str
    message: str
    severity: URIRef


@dataclass(frozen=True)
class _Shapes:
    core: Graph  # the shapes without their sh:sparql constraints (run by pySHACL)
    sparql: tuple[_SparqlConstraint, ...]  # run on Oxigraph


@cache
def _shapes(names: tuple[str, ...]) -> _Shapes:
    """The shapes files, split into core shapes (for pySHACL) and SPARQL constraints (for Oxigraph).

    The split supports what the mtrr-kg shapes use, and the tests hold them to it: SPARQL
    constraints are named nodes with one ``sh:select`` projecting ``$this`` and one ``sh:message``,
    on shapes targeted by ``sh:targetClass``; prefixes come from ``sh:declare``.
    """
    full = Graph()
    for name in names:
        full.parse(shapes_dir() / name, format="turtle")
    prefixes = "".join(
        f"PREFIX {decl_prefix}: <{decl_ns}>\n"
        for decl_prefix, decl_ns in sorted(
            {
                (str(p), str(n))
                for d in full.objects(None, SH.declare)
                for p in full.objects(d, SH.prefix)
                for n in full.objects(d, SH.namespace)
            }
        )
    )
    constraints = []
    for shape, constraint in full.subject_objects(SH.sparql):
        assert isinstance(shape, URIRef) and isinstance(constraint, URIRef), "shapes use named constraints"
        severity = full.value(shape, SH.severity) or SH.Violation
        for target in full.objects(shape, SH.targetClass):
            constraints.append(
                _SparqlConstraint(
                    shape=shape,
                    constraint=constraint,
                    target_class=URIRef(str(target)),
                    query=prefixes + str(full.value(constraint, SH.select)),
                    message=str(full.value(constraint, SH.message) or ""),
                    severity=URIRef(str(severity)),
                )
            )
    core = Graph()
    core += full
    core.remove((None, SH.sparql, None))
    constraints.sort(key=lambda c: str(c.constraint))
    return _Shapes(core=core, sparql=tuple(constraints))


_PLAN_SHAPES = ("plan.ttl", "fleet.ttl")
_FLEET_SHAPES = ("fleet.ttl",)


# --- Public API ---------------------------------------------------------------------------------


def plan_data_graph(plan: Graph, fleet: Graph | None = None) -> Graph:
    """The data graph the shapes run on: the ontology extract, the fleet and the plan (a new graph;
    the inputs are not modified)."""
    data = Graph()
    data += _ontology_extract()
    if fleet is not None:
        data += fleet
    data += plan
    return data


def validate_plan(
    plan: Graph, fleet: Graph | None = None, *, state: PreconditionState | None = None
) -> ValidationReport:
    """Validate a mission plan against the shapes, the fleet and (optionally) the manager's state.

    Args:
        plan: the plan graph (one ``mtrr:Mission`` with its ``mtrr:MissionPlan`` and actions).
        fleet: the fleet description; without it, the plan itself must describe its vehicles.
        state: the manager's state for the start preconditions (mission id unused, vehicles free).

    Returns:
        The report; ``conforms`` is false when any violation was found. Never raises on bad plan
        content: every problem is reported.
    """
    data = plan_data_graph(plan, fleet)
    results = _run_shapes(data, _shapes(_PLAN_SHAPES))
    results += _geometry_checks(data)
    results += _dependency_order_checks(data)
    if state is not None:
        results += _precondition_checks(data, state)
    return _report(data, results)


def validate_fleet(fleet: Graph) -> ValidationReport:
    """Validate a fleet description: codenames (one, unique), maxDepth (decimal ≥ 0), capabilities."""
    data = Graph()
    data += _ontology_extract()
    data += fleet
    return _report(data, _run_shapes(data, _shapes(_FLEET_SHAPES)))


# --- Running the checks -------------------------------------------------------------------------


@dataclass(frozen=True)
class _Result:
    """One finding before explanation; mirrors the fields of a sh:ValidationResult."""

    focus: Node
    message: str
    shape: URIRef
    constraint: URIRef | None
    component: URIRef
    severity: URIRef = SH.Violation
    path: Node | None = None
    value: Node | None = None


def _run_shapes(data: Graph, shapes: _Shapes) -> list[_Result]:
    results: list[_Result] = []
    conforms, report, _ = pyshacl.validate(
        data, shacl_graph=shapes.core, inference="none", advanced=False, allow_warnings=False
    )
    if not conforms:
        for r in report.subjects(V.RDF.type, SH.ValidationResult):
            shape = report.value(r, SH.sourceShape)
            results.append(
                _Result(
                    focus=report.value(r, SH.focusNode),
                    message=str(report.value(r, SH.resultMessage) or ""),
                    shape=shape if isinstance(shape, URIRef) else URIRef(f"{MTRRSH}anonymous"),
                    constraint=None,
                    component=report.value(r, SH.sourceConstraintComponent),
                    severity=report.value(r, SH.resultSeverity) or SH.Violation,
                    path=report.value(r, SH.resultPath),
                    value=report.value(r, SH.value),
                )
            )
    if shapes.sparql:
        results += _run_sparql(_to_oxigraph(data), shapes.sparql)
    return results


def _ox_term(term: Node) -> ox.NamedNode | ox.BlankNode | ox.Literal:
    if isinstance(term, URIRef):
        try:
            return ox.NamedNode(str(term))
        except ValueError as exc:
            # rdflib's Turtle parser lets some invalid IRIs through (spaces, '<'); refuse the input here
            # instead of failing with a bare ValueError (found by the plan fuzzer).
            raise InputError(f"invalid IRI <{term}> in the RDF input: {exc}") from None
    if isinstance(term, BNode):
        return ox.BlankNode(str(term))
    assert isinstance(term, Literal)
    try:
        if term.language:
            return ox.Literal(str(term), language=term.language)
        if term.datatype is not None:
            return ox.Literal(str(term), datatype=ox.NamedNode(str(term.datatype)))
    except ValueError as exc:
        # The same leniency for datatype IRIs and language tags (found by the plan fuzzer).
        raise InputError(f"invalid literal {term.n3()} in the RDF input: {exc}") from None
    return ox.Literal(str(term))


def _rdflib_term(term: Any) -> Node:
    if isinstance(term, ox.NamedNode):
        return URIRef(term.value)
    if isinstance(term, ox.BlankNode):
        return BNode(term.value)
    if term.language:
        return Literal(term.value, lang=term.language)
    return Literal(term.value, datatype=URIRef(term.datatype.value))


def _to_oxigraph(data: Graph) -> ox.Store:
    store = ox.Store()
    convert: dict[Node, Any] = {}

    def term(t: Node) -> Any:
        # The same IRIs recur on every triple (predicates, vehicles): convert each term once.
        found = convert.get(t)
        if found is None:
            found = convert[t] = _ox_term(t)
        return found

    quads = []
    for s, p, o in data:
        if isinstance(s, Literal) or not isinstance(p, URIRef):
            # rdflib's Turtle parser accepts a literal in the predicate position (`[ "x" "y" ]`), which
            # RDF does not: refuse the input with the offending triple (found by the plan fuzzer).
            raise InputError(
                f"invalid triple in the RDF input: {s.n3()} {p.n3()} {o.n3()} "
                "(a subject is an IRI or a blank node, a predicate an IRI)"
            )
        quads.append(ox.Quad(term(s), term(p), term(o)))
    store.bulk_extend(quads)
    return store


_FOCUS_QUERY = """
PREFIX rdf: <http://www.w3.org/1999/02/22-rdf-syntax-ns#>
PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>
SELECT DISTINCT ?class ?focus WHERE { ?focus rdf:type/rdfs:subClassOf* ?class }
"""


def _run_sparql(store: ox.Store, constraints: Iterable[_SparqlConstraint]) -> list[_Result]:
    results: list[_Result] = []
    focus_cache: dict[URIRef, list[Any]] = {}
    this = ox.Variable("this")
    for c in constraints:
        if c.target_class not in focus_cache:
            solutions = store.query(
                _FOCUS_QUERY, substitutions={ox.Variable("class"): _ox_term(c.target_class)}
            )
            focus_cache[c.target_class] = [s["focus"] for s in solutions]  # type: ignore[union-attr]
        for focus in focus_cache[c.target_class]:
            solutions = store.query(c.query, substitutions={this: focus})
            seen: set[tuple[Any, ...]] = set()
            for solution in solutions:  # type: ignore[union-attr]
                bound = {v.value: solution[v] for v in solutions.variables if solution[v] is not None}  # type: ignore[union-attr]
                key = tuple(sorted((k, str(t)) for k, t in bound.items()))
                if key in seen:
                    continue
                seen.add(key)
                value = bound.get("value")
                path = bound.get("path")
                results.append(
                    _Result(
                        focus=_rdflib_term(bound.get("this", focus)),
                        message=_fill(c.message, bound),
                        shape=c.shape,
                        constraint=c.constraint,
                        component=SH.SPARQLConstraintComponent,
                        severity=c.severity,
                        path=None if path is None else _rdflib_term(path),
                        value=None if value is None else _rdflib_term(value),
                    )
                )
    return results


def _fill(template: str, bound: Mapping[str, Any]) -> str:
    """Substitute ``{?var}`` / ``{$var}`` in a sh:message with the solution's values (SHACL 5.3.2)."""
    out = template
    for name, term in bound.items():
        text = term.value if hasattr(term, "value") else str(term)
        out = out.replace(f"{{?{name}}}", text).replace(f"{{${name}}}", text)
    return out


def _check(name: str) -> URIRef:
    return URIRef(MTRRSH + name)


def _wkt_of(data: Graph, node: Node, prop: URIRef) -> tuple[Node, str] | None:
    geometry = data.value(node, prop)
    if geometry is None:
        return None
    wkt = data.value(geometry, V.GEO.asWKT)
    return None if wkt is None else (geometry, str(wkt))


def _parse_wkt(text: str) -> Any:
    # GeoSPARQL lets a WKT literal start with a CRS IRI: "<http://…/CRS84> POINT(…)". Only the default
    # CRS (CRS84, lon lat) is meaningful here; the IRI is stripped so that shapely reads the rest.
    body = text.strip()
    if body.startswith("<"):
        body = body[body.find(">") + 1 :]
    return shapely.from_wkt(body)


def _geometry_checks(data: Graph) -> list[_Result]:
    results: list[_Result] = []
    missions = list(data.subjects(V.RDF.type, V.Mission))
    if not missions:
        results.append(
            _Result(
                focus=URIRef("urn:mtrr:plan"),
                message="the plan holds no mtrr:Mission node",
                shape=_check("PlanHasMission"),
                constraint=_check("PlanHasMission"),
                component=_check("PlanHasMission"),
            )
        )
    parsed: dict[Node, Any] = {}
    for geometry, wkt in data.subject_objects(V.GEO.asWKT):
        owner = next(iter(data.subjects(None, geometry)), geometry)
        try:
            parsed[geometry] = _parse_wkt(str(wkt))
        except (shapely.errors.GEOSException, ValueError, TypeError) as exc:
            results.append(
                _Result(
                    focus=owner,
                    message=f"the WKT {str(wkt)!r} does not parse: {str(exc).splitlines()[0]}",
                    shape=_check("WktParses"),
                    constraint=_check("WktParses"),
                    component=_check("WktParses"),
                    path=V.GEO.asWKT,
                    value=wkt,
                )
            )
    for mission in missions:
        area = _wkt_of(data, mission, V.operatingArea)
        area_shape = parsed.get(area[0]) if area else None
        if area and area_shape is not None and area_shape.geom_type not in ("Polygon", "MultiPolygon"):
            results.append(_geo(mission, f"the operating area is a {area_shape.geom_type}, not a polygon"))
            area_shape = None
        point = _wkt_of(data, mission, V.referencePoint)
        point_shape = parsed.get(point[0]) if point else None
        if point and point_shape is not None and point_shape.geom_type != "Point":
            results.append(_geo(mission, f"the reference point is a {point_shape.geom_type}, not a point"))
        if area_shape is None:
            continue
        for plan in data.objects(mission, V.hasPlan):
            for action in data.objects(plan, V.hasAction):
                target = _wkt_of(data, action, V.target)
                target_shape = parsed.get(target[0]) if target else None
                # covers(): a target on the boundary is inside; the area is closed.
                if target and target_shape is not None and not area_shape.covers(target_shape):
                    results.append(
                        _Result(
                            focus=action,
                            message=f"its target {target[1]} lies outside the mission's operating area",
                            shape=_check("TargetInOperatingArea"),
                            constraint=_check("TargetInOperatingArea"),
                            component=_check("TargetInOperatingArea"),
                            path=V.target,
                        )
                    )
    return results


def _geo(mission: Node, message: str) -> _Result:
    return _Result(
        focus=mission,
        message=message,
        shape=_check("WktParses"),
        constraint=_check("WktParses"),
        component=_check("WktParses"),
    )


def _dependency_order_checks(data: Graph) -> list[_Result]:
    """A deadlock the dependsOn shapes cannot see: each vehicle runs its high-level actions in
    sequence order, so A (vehicle 1) depending on D (vehicle 2) while D's vehicle must first do C,
    which depends on B after A on vehicle 1, never starts. Cycles of mtrr:dependsOn alone are the
    shapes' (mtrrsh:DependsOnAcyclic); here one finding per cycle through the vehicles' order."""
    from graphlib import CycleError, TopologicalSorter

    def high(action: Node) -> Node:
        parent = data.value(action, V.parentAction)
        return parent if parent is not None else action

    order: dict[Node, set[Node]] = {}  # action → actions that must be done before it starts
    by_vehicle: dict[Node, list[tuple[int, str, Node]]] = {}
    for action in data.subjects(V.RDF.type, V.HighLevelAction):
        if (action, V.PROV.wasInvalidatedBy, None) in data:
            continue  # withdrawn by a plan change: no longer in its vehicle's order
        vehicle, seq = data.value(action, V.assignedTo), data.value(action, V.sequence)
        if vehicle is None or not isinstance(seq, Literal):
            continue
        try:
            by_vehicle.setdefault(vehicle, []).append((int(seq.toPython()), str(action), action))
        except (TypeError, ValueError):
            continue
    for actions in by_vehicle.values():
        actions.sort()
        for (_, _, before), (_, _, after) in itertools.pairwise(actions):
            order.setdefault(after, set()).add(before)
    prov = V.PROV

    def standing(action: Node, depth: int = 0) -> set[Node]:
        # What a dependency on ``action`` waits for in a running plan: its revisions when an edit
        # withdrew it, its copies when a reassignment took it over, else itself.
        if depth > 64:
            return set()
        if (action, prov.wasInvalidatedBy, None) in data:
            return {t for r in data.subjects(prov.wasRevisionOf, action) for t in standing(r, depth + 1)}
        copies = list(data.subjects(prov.wasDerivedFrom, action))
        if copies:
            return {t for c in copies for t in standing(c, depth + 1)}
        return {action}

    deps: dict[Node, set[Node]] = {}
    for action, dependency in data.subject_objects(V.dependsOn):
        if (action, prov.wasInvalidatedBy, None) in data:
            continue
        a = high(action)
        for d in {high(t) for t in standing(dependency)} | {high(dependency)}:
            if a != d and (d, prov.wasInvalidatedBy, None) not in data:
                order.setdefault(a, set()).add(d)
                deps.setdefault(a, set()).add(d)
    if not deps:
        return []
    try:
        tuple(TopologicalSorter(deps).static_order())
    except CycleError:
        return []  # a cycle of mtrr:dependsOn alone: the shapes report it
    try:
        tuple(TopologicalSorter(order).static_order())
    except CycleError as exc:
        cycle = exc.args[1]
        names = " → ".join(_curie(str(n)) for n in reversed(cycle))
        return [
            _Result(
                focus=cycle[0],
                message=(
                    "its vehicle would wait forever: mtrr:dependsOn and the vehicles' sequence order "
                    f"form a cycle ({names}), so the mission could never finish"
                ),
                shape=_check("DependencyOrderAcyclic"),
                constraint=_check("DependencyOrderAcyclic"),
                component=_check("DependencyOrderAcyclic"),
                path=V.dependsOn,
            )
        ]
    return []


def _precondition_checks(data: Graph, state: PreconditionState) -> list[_Result]:
    results: list[_Result] = []
    for mission in data.subjects(V.RDF.type, V.Mission):
        for mission_id in data.objects(mission, V.missionId):
            if str(mission_id) in state.used_mission_ids:
                results.append(
                    _Result(
                        focus=mission,
                        message=f"mission id '{mission_id}' is already used",
                        shape=_check("MissionIdUnused"),
                        constraint=_check("MissionIdUnused"),
                        component=_check("MissionIdUnused"),
                        value=mission_id,
                    )
                )
        for vehicle in data.objects(mission, V.assignedVehicle):
            holder = state.busy_vehicles.get(str(vehicle))
            if holder is not None:
                code = data.value(vehicle, V.codename)
                results.append(
                    _Result(
                        focus=vehicle,
                        message=f"vehicle {code or vehicle} is busy in active mission '{holder}'",
                        shape=_check("VehicleAvailable"),
                        constraint=_check("VehicleAvailable"),
                        component=_check("VehicleAvailable"),
                    )
                )
    return results


# --- Explaining ---------------------------------------------------------------------------------


def _curie(iri: str) -> str:
    for prefix, ns in (("mtrr", V.MTRR_NS), ("geo", str(V.GEO)), ("rdf", str(V.RDF)), ("sh", _SH_PREFIX)):
        if iri.startswith(ns):
            return f"{prefix}:{iri[len(ns) :]}"
    return f"<{iri}>"


def _problem(data: Graph, r: _Result) -> Problem:
    # A SPARQL constraint on the mission reports the offending action as its value: explain the
    # action, which is what the operator has to fix.
    node = r.focus
    if r.value is not None and not _is_action(data, r.focus) and _is_action(data, r.value):
        node = r.value
    # A geometry is a blank node nobody can name: explain the action or mission that holds it.
    path = r.path
    if isinstance(node, BNode):
        for owner, prop in data.subject_predicates(node):
            if prop in (V.target, V.referencePoint, V.operatingArea):
                node, path = owner, prop
                break
    kind, action, task_type, vehicle, mission_id = "node", None, None, None, None
    types = set(data.objects(node, V.RDF.type))
    if _is_action(data, node):
        kind, action = "action", str(node)
        tt = data.value(node, V.taskType)
        task_type = None if tt is None else local_name(str(tt))
        assignee = data.value(node, V.assignedTo)
        if assignee is not None:
            code = data.value(assignee, V.codename)
            vehicle = str(code) if code is not None else local_name(str(assignee))
    elif V.Mission in types:
        kind = "mission"
        mid = data.value(node, V.missionId)
        mission_id = None if mid is None else str(mid)
    elif V.MissionPlan in types:
        kind = "plan"
    elif types & {V.Vehicle, V.AUV, V.USV} or (node, V.codename, None) in data:
        kind = "vehicle"
        code = data.value(node, V.codename)
        vehicle = None if code is None else str(code)
    value = None
    if r.value is not None and node != r.value:
        value = str(r.value) if not isinstance(r.value, BNode) else None
    return Problem(
        focus=str(node) if not isinstance(node, BNode) else f"_:{node}",
        message=r.message,
        constraint=str(r.constraint or r.shape),
        severity=local_name(str(r.severity)),
        kind=kind,
        action=action,
        task_type=task_type,
        vehicle=vehicle,
        mission_id=mission_id,
        path=None if path is None or isinstance(path, BNode) else str(path),
        value=value,
    )


def _is_action(data: Graph, node: Node) -> bool:
    return any(t in (V.Action, V.HighLevelAction, V.LowLevelAction) for t in data.objects(node, V.RDF.type))


def _report(data: Graph, results: list[_Result]) -> ValidationReport:
    conforms = not any(r.severity == SH.Violation for r in results)
    graph = Graph()
    graph.bind("sh", SH)
    graph.bind("mtrr", V.MTRR)
    graph.bind("mtrrsh", MTRRSH)
    report = BNode()
    graph.add((report, V.RDF.type, SH.ValidationReport))
    graph.add((report, SH.conforms, Literal(conforms)))
    for r in results:
        node = BNode()
        graph.add((report, SH.result, node))
        graph.add((node, V.RDF.type, SH.ValidationResult))
        graph.add((node, SH.focusNode, r.focus))
        graph.add((node, SH.resultSeverity, r.severity))
        graph.add((node, SH.sourceShape, r.shape))
        graph.add((node, SH.sourceConstraintComponent, r.component))
        graph.add((node, SH.resultMessage, Literal(r.message)))
        if r.constraint is not None:
            graph.add((node, SH.sourceConstraint, r.constraint))
        if r.path is not None and not isinstance(r.path, BNode):
            graph.add((node, SH.resultPath, r.path))
        if r.value is not None:
            graph.add((node, SH.value, r.value))
    problems = sorted((_problem(data, r) for r in results), key=lambda p: (p.focus, p.constraint, p.message))
    return ValidationReport(conforms=conforms, problems=problems, graph=graph)
