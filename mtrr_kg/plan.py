"""RDF plans and fleets ⇄ model records.

Reading is the boundary where rdflib's parser errors become :class:`~mtrr_kg.errors.RdfSyntaxError`
(file, line, parser message) and where a plan graph that cannot be turned into a mission becomes a
:class:`~mtrr_kg.errors.PlanError` naming the node and field. This module does not *validate* a plan
(that is :mod:`mtrr_kg.validation`); it only requires what it needs to build the records.
"""

from __future__ import annotations

import logging
from decimal import Decimal
from pathlib import Path

from rdflib import BNode, Graph, Literal, URIRef, plugin
from rdflib.parser import Parser
from rdflib.term import Node

from mtrr_kg import vocab as V
from mtrr_kg.errors import InputError, PlanError, RdfSyntaxError
from mtrr_kg.limits import DEFAULT_MAX_PLAN_TRIPLES, LimitExceeded
from mtrr_kg.model import Action, Level, Mission, Vehicle
from mtrr_kg.rdf_input import (
    JSON_LD_FORMATS,
    TURTLE_FORMATS,
    XML_FORMATS,
    CappedMemory,
    TooManyTriples,
    check_json_ld,
    check_turtle_lists,
    check_xml,
    read_capped,
)

__all__ = [
    "DEFAULT_MAX_BYTES",
    "local_name",
    "mission_to_graph",
    "parse_action",
    "parse_fleet",
    "parse_mission",
    "read_rdf",
]

#: Largest file :func:`read_rdf` reads by default. The trial's largest plan is about 15 kB; rdflib
#: needs about 40 s and over 1 GB of memory per 25 MB of Turtle, so a bigger file is a mistake (or an
#: attack) to refuse with a clear message rather than a process to stall.
DEFAULT_MAX_BYTES = 16 * 1024 * 1024

_FORMATS = {
    ".ttl": "turtle",
    ".turtle": "turtle",
    ".nt": "nt",
    ".n3": "n3",
    ".trig": "trig",
    ".nq": "nquads",
    ".rdf": "xml",
    ".owl": "xml",
    ".xml": "xml",
    ".jsonld": "json-ld",
    ".json": "json-ld",
}


class _IllTypedLiteralFilter(logging.Filter):
    """Drops rdflib's warning (with a traceback) for a literal whose text does not fit its datatype
    (``"1x"^^xsd:integer``): the shapes report such a literal as a problem naming the node, so the
    warning is only noise on stderr, and a traceback reads like a crash (issue 14, item 14)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("Failed to convert Literal lexical form to value")


logging.getLogger("rdflib.term").addFilter(_IllTypedLiteralFilter())

# The vehicle classes the ontology declares, most specific first; a vehicle's kind is the first match.
_VEHICLE_KINDS = (V.AUV, V.USV, V.Vehicle)


def read_rdf(
    source: Path | str,
    *,
    format: str | None = None,
    name: str | None = None,
    max_bytes: int | None = DEFAULT_MAX_BYTES,
    max_triples: int | None = DEFAULT_MAX_PLAN_TRIPLES,
    max_list_items: int | None = None,
    allow_remote_context: bool = False,
) -> Graph:
    """Read RDF from a file, or from text, as untrusted input (:mod:`mtrr_kg.rdf_input`).

    Nothing is fetched from the network (a JSON-LD remote ``@context`` is refused unless
    ``allow_remote_context``), RDF/XML entity declarations are refused, a file is read at most to
    ``max_bytes`` (counted while reading: pipes and ``/dev/stdin`` too), and the parser stops at
    ``max_triples``, so time and memory stay proportional to the limits.

    Args:
        source: a file path; or, when ``name`` is given, the RDF text itself (a ``str``).
        format: an rdflib format name; by default guessed from the file suffix, else Turtle.
        name: the name used in messages for text input (e.g. ``"operator start request"``).
        max_bytes: refuse input larger than this (``None``: no limit).
        max_triples: refuse input that parses into more triples (``None``: no limit).
        max_list_items: refuse a Turtle collection ``( … )`` with more items, before parsing it
            (``None``: not checked here; :func:`~mtrr_kg.limits.check_plan_work` checks every list).
        allow_remote_context: let the JSON-LD parser fetch remote contexts (trusted files only).

    Returns:
        The parsed graph (at least one triple).

    Raises:
        InputError: the file is missing, unreadable, too large, empty, holds no triples or too many,
            has a remote context or an entity declaration, or the format is unknown
            (:class:`~mtrr_kg.limits.LimitExceeded` for a limit, naming it).
        RdfSyntaxError: the input does not parse; the message names the source, the line and
            the parser's own message.
    """
    data, label, fmt = _source(source, format, name, max_bytes)
    text = _text(data, label, max_bytes)
    _check_input(text, label, fmt, max_list_items=max_list_items, allow_remote_context=allow_remote_context)
    return _parse(text, label, fmt, max_triples)


def _source(
    source: Path | str, format: str | None, name: str | None, max_bytes: int | None
) -> tuple[bytes, str, str]:
    """(bytes, label for messages, rdflib format) of text given with its ``name``, or of a file."""
    if isinstance(source, str) and name is not None:
        return source.encode("utf-8"), name, format or "turtle"
    path = Path(source)
    return _read_file(path, max_bytes), str(path), format or _FORMATS.get(path.suffix.lower(), "turtle")


def _text(data: bytes, label: str, max_bytes: int | None) -> str:
    """The input as text: within ``max_bytes``, not blank, valid UTF-8."""
    if max_bytes is not None and len(data) > max_bytes:
        raise _too_large(label, len(data), max_bytes)
    if not data.strip():
        raise InputError(f"{label}: the input is empty (expected RDF, e.g. Turtle)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RdfSyntaxError(
            f"{label}: not RDF text: invalid UTF-8 at byte {exc.start}",
            hint="is this a binary file?",
        ) from None


def _check_input(
    text: str, label: str, fmt: str, *, max_list_items: int | None, allow_remote_context: bool
) -> None:
    """Refuse, before parsing, an unknown format and what would make the parser reach the network
    or work out of proportion (remote contexts, entity declarations, overlong Turtle lists)."""
    try:
        plugin.get(fmt, Parser)
    except plugin.PluginException:
        raise InputError(
            f"{label}: unknown RDF format {fmt!r}", hint="use turtle, nt, xml, json-ld, n3 or trig"
        ) from None
    if fmt in JSON_LD_FORMATS:
        check_json_ld(text, label, allow_remote_context=allow_remote_context)
    elif fmt in XML_FORMATS:
        check_xml(text, label)
    elif (
        fmt in TURTLE_FORMATS
        and max_list_items is not None
        and check_turtle_lists(text, max_list_items) is not None
    ):
        raise LimitExceeded(
            f"{label}: an RDF list of more than {max_list_items} items, over the limit",
            "max_list_items",
            hint="a plan needs no long lists; raise --max-list-items (MTRR_MAX_LIST_ITEMS) if intended",
        )


def _parse(text: str, label: str, fmt: str, max_triples: int | None) -> Graph:
    """The parsed graph, at most ``max_triples`` and at least one triple."""
    store = CappedMemory(max_triples)
    graph = Graph(store=store)
    try:
        graph.parse(data=text, format=fmt)
    except TooManyTriples:
        raise LimitExceeded(
            f"{label}: more than {max_triples} triples, over the limit for RDF input",
            "max_plan_triples",
            hint="a mission plan has a few thousand; raise --max-plan-triples (MTRR_MAX_PLAN_TRIPLES) "
            "if this is intended",
        ) from None
    except RecursionError:
        raise InputError(f"{label}: nested too deeply to be a plan") from None
    except Exception as exc:  # rdflib's parsers raise many unrelated types; all mean "does not parse"
        raise _syntax_error(label, fmt, exc) from None
    store.max_triples = None  # the cap is for the parser; callers may add to the graph freely
    if len(graph) == 0:
        raise InputError(f"{label}: the input holds no triples (only comments or prefixes?)")
    return graph


def _too_large(label: str, size: int, max_bytes: int, *, more: bool = False) -> InputError:
    # ``more``: reading stopped at the limit, so the true size is unknown
    amount = f"more than {max_bytes} bytes" if more else f"{size / 1e6:.1f} MB"
    return InputError(
        f"{label}: {amount} is larger than the {max_bytes / 1e6:.1f} MB limit for RDF input",
        hint="a mission plan is a few kilobytes; pass a larger max_bytes if this is intended",
    )


def _read_file(path: Path, max_bytes: int | None) -> bytes:
    try:
        size = path.stat().st_size
        if max_bytes is not None and size > max_bytes:
            raise _too_large(str(path), size, max_bytes)
        # The size above is only what the file claims: a pipe, /dev/stdin or a growing file says
        # 0 (or less than it holds), so the limit is enforced again while reading.
        data = read_capped(path, max_bytes)
        if max_bytes is not None and len(data) > max_bytes:
            raise _too_large(str(path), len(data), max_bytes, more=True)
        return data
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not an RDF file") from None
    except PermissionError:
        raise InputError(f"{path}: permission denied") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read: {exc.strerror or exc}") from None


def _syntax_error(label: str, fmt: str, exc: Exception) -> RdfSyntaxError:
    line: int | None = None
    why = str(exc)
    lines = getattr(exc, "lines", None)  # notation3.BadSyntax (Turtle, N3, TriG)
    if isinstance(lines, int):
        line = lines + 1
        why = str(getattr(exc, "_why", why))
    get_line = getattr(exc, "getLineNumber", None)  # SAXParseException (RDF/XML)
    if callable(get_line):
        line = int(get_line())
        get_message = getattr(exc, "getMessage", None)
        if callable(get_message):
            why = str(get_message())
    if line is None:
        why = why.splitlines()[0] if why else type(exc).__name__
    where = f"{label}, line {line}" if line is not None else label
    hint = None
    if line == 1 and "expected directive or statement" in why:
        hint = f"the input does not look like {fmt} at all"
    return RdfSyntaxError(f"{where}: {fmt} syntax error: {why}", hint=hint)


def local_name(iri: str) -> str:
    """The part of an IRI after its last ``#`` or ``/`` (``mtrr:SURVEY`` → ``"SURVEY"``)."""
    cut = max(iri.rfind("#"), iri.rfind("/"))
    return iri[cut + 1 :] if cut >= 0 else iri


def _one(graph: Graph, node: Node, prop: URIRef, *, what: str, required: bool = True) -> Node | None:
    values = list(graph.objects(node, prop))
    if len(values) > 1:
        raise PlanError(
            f"{what} {node}: {len(values)} values for {prop.n3(graph.namespace_manager)}, expected one"
        )
    if not values:
        if required:
            raise PlanError(f"{what} {node}: missing {prop.n3(graph.namespace_manager)}")
        return None
    return values[0]


def _float(graph: Graph, node: Node, prop: URIRef, what: str) -> float | None:
    value = _one(graph, node, prop, what=what, required=False)
    if value is None:
        return None
    try:
        if not isinstance(value, Literal):
            raise ValueError
        return float(value.toPython())
    except (TypeError, ValueError):
        raise PlanError(
            f"{what} {node}: {prop.n3(graph.namespace_manager)} is {value.n3()}, not a number"
        ) from None


def _wkt(graph: Graph, node: Node, prop: URIRef, what: str) -> str | None:
    geometry = _one(graph, node, prop, what=what, required=False)
    if geometry is None:
        return None
    wkt = _one(graph, geometry, V.GEO.asWKT, what=f"geometry of {what} {node}", required=True)
    return str(wkt)


def parse_fleet(graph: Graph) -> dict[str, Vehicle]:
    """The vehicles described in ``graph``, keyed by IRI.

    A vehicle is a node typed ``mtrr:Vehicle``, ``mtrr:AUV`` or ``mtrr:USV``; its ``kind`` is the
    local name of its most specific such class.

    Raises:
        PlanError: a vehicle without exactly one codename, or with a non-numeric maxDepth.
    """
    vehicles: dict[str, Vehicle] = {}
    for cls in _VEHICLE_KINDS:
        for node in sorted(set(graph.subjects(V.RDF.type, cls)), key=str):
            iri = str(node)
            if iri in vehicles:
                continue
            codename = _one(graph, node, V.codename, what="vehicle")
            label = _one(graph, node, V.RDFS.label, what="vehicle", required=False)
            vehicles[iri] = Vehicle(
                iri=iri,
                codename=str(codename),
                kind=local_name(str(cls)),
                capabilities=frozenset(str(c) for c in graph.objects(node, V.hasCapability)),
                max_depth=_float(graph, node, V.maxDepth, "vehicle"),
                label=None if label is None else str(label),
            )
    return vehicles


def undescribed_vehicles(plan: Graph) -> tuple[list[str], list[str]]:
    """The vehicles ``plan`` assigns (``mtrr:assignedVehicle``, ``mtrr:assignedTo``), and those of
    them it does not describe (no ``rdf:type``), both sorted. A plan whose vehicles are all
    undescribed cannot be validated without a fleet description: every action would be reported."""
    assigned = {str(v) for p in (V.assignedVehicle, V.assignedTo) for v in plan.objects(None, p)}
    missing = sorted(v for v in assigned if (URIRef(v), V.RDF.type, None) not in plan)
    return sorted(assigned), missing


def parse_mission(graph: Graph) -> Mission:
    """The one mission described in ``graph``, with its plan's actions.

    Actions are ordered by vehicle IRI, level (high first) and sequence, so that the order does not
    depend on the order of triples.

    Raises:
        PlanError: no mission, several missions, or a mission, plan or action missing a field this
            needs (missionId, hasPlan, taskType, assignedTo, sequence, level class) — naming the node.
    """
    missions = sorted(set(graph.subjects(V.RDF.type, V.Mission)), key=str)
    if not missions:
        raise PlanError("no mtrr:Mission node in the plan")
    if len(missions) > 1:
        raise PlanError(
            f"{len(missions)} mtrr:Mission nodes in the plan, expected one: {', '.join(map(str, missions))}"
        )
    node = missions[0]
    mission_id = _one(graph, node, V.missionId, what="mission")
    plan = _one(graph, node, V.hasPlan, what="mission")
    assert plan is not None and mission_id is not None  # required=True
    actions = [parse_action(graph, a) for a in set(graph.objects(plan, V.hasAction))]
    actions.sort(key=lambda a: (a.vehicle, a.level != "high", a.sequence, a.iri))
    return Mission(
        iri=str(node),
        mission_id=str(mission_id),
        plan_iri=str(plan),
        vehicles=tuple(sorted(str(v) for v in graph.objects(node, V.assignedVehicle))),
        actions=tuple(actions),
        reference_wkt=_wkt(graph, node, V.referencePoint, "mission"),
        area_wkt=_wkt(graph, node, V.operatingArea, "mission"),
    )


def parse_action(graph: Graph, node: Node) -> Action:
    """One action node of a plan graph as a record; PlanError naming the node when it is malformed."""
    types = set(graph.objects(node, V.RDF.type))
    high, low = V.HighLevelAction in types, V.LowLevelAction in types
    if high == low:
        raise PlanError(f"action {node}: must be exactly one of mtrr:HighLevelAction, mtrr:LowLevelAction")
    level: Level = "high" if high else "low"
    task_type = _one(graph, node, V.taskType, what="action")
    vehicle = _one(graph, node, V.assignedTo, what="action")
    sequence = _one(graph, node, V.sequence, what="action")
    try:
        if not isinstance(sequence, Literal):
            raise ValueError
        seq = int(sequence.toPython())
    except (TypeError, ValueError):
        raise PlanError(f"action {node}: mtrr:sequence is {sequence}, not an integer") from None
    parent = _one(graph, node, V.parentAction, what="action", required=False)
    return Action(
        iri=str(node),
        level=level,
        task_type=local_name(str(task_type)),
        vehicle=str(vehicle),
        sequence=seq,
        parent=None if parent is None else str(parent),
        target_wkt=_wkt(graph, node, V.target, "action"),
        speed=_float(graph, node, V.speed, "action"),
        depth=_float(graph, node, V.depth, "action"),
        altitude=_float(graph, node, V.altitude, "action"),
        depends_on=tuple(sorted(str(d) for d in graph.objects(node, V.dependsOn))),
    )


def _decimal(value: float) -> Literal:
    # repr gives the shortest text that round-trips, so 1.5 is written "1.5", not 1.5000000000000000
    return Literal(Decimal(repr(value)), datatype=V.XSD.decimal)


def _geometry(graph: Graph, subject: URIRef, prop: URIRef, wkt: str | None) -> None:
    if wkt is None:
        return
    geometry = BNode()
    graph.add((subject, prop, geometry))
    graph.add((geometry, V.RDF.type, V.GEO.Geometry))
    graph.add((geometry, V.GEO.asWKT, Literal(wkt, datatype=V.GEO.wktLiteral)))


def mission_to_graph(mission: Mission) -> Graph:
    """The plan graph of ``mission`` (mission, plan, actions; vehicles by IRI only).

    ``parse_mission(mission_to_graph(m)) == m`` for a mission whose task types are ``mtrr:`` terms
    (a task type is kept as its local name in the record).
    """
    g = Graph()
    g.bind("mtrr", V.MTRR)
    g.bind("geo", V.GEO)
    node, plan = URIRef(mission.iri), URIRef(mission.plan_iri)
    g.add((node, V.RDF.type, V.Mission))
    g.add((node, V.missionId, Literal(mission.mission_id)))
    g.add((node, V.hasPlan, plan))
    for vehicle in mission.vehicles:
        g.add((node, V.assignedVehicle, URIRef(vehicle)))
    _geometry(g, node, V.referencePoint, mission.reference_wkt)
    _geometry(g, node, V.operatingArea, mission.area_wkt)
    g.add((plan, V.RDF.type, V.MissionPlan))
    for action in mission.actions:
        a = URIRef(action.iri)
        g.add((plan, V.hasAction, a))
        g.add((a, V.RDF.type, V.HighLevelAction if action.level == "high" else V.LowLevelAction))
        g.add((a, V.taskType, V.MTRR[action.task_type]))
        g.add((a, V.assignedTo, URIRef(action.vehicle)))
        g.add((a, V.sequence, Literal(action.sequence)))
        if action.parent is not None:
            g.add((a, V.parentAction, URIRef(action.parent)))
        _geometry(g, a, V.target, action.target_wkt)
        for prop, value in ((V.speed, action.speed), (V.depth, action.depth), (V.altitude, action.altitude)):
            if value is not None:
                g.add((a, prop, _decimal(value)))
        for dep in action.depends_on:
            g.add((a, V.dependsOn, URIRef(dep)))
    return g
