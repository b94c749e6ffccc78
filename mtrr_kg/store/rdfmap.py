"""Reports as RDF: model records → N-Quads lines, with a strict term serializer.

The hot path (state vectors at thousands per second) never builds rdflib terms: each record becomes
N-Quads text directly. Every IRI and every string literal is checked and serialized by pyoxigraph's
constructors (``NamedNode``, ``Literal``: the same rules as :mod:`mtrr_kg.store.terms`, and as fast as
the regex and escape table they replace), so user text (msg ids, descriptions) can never break out of
its term. Numbers and times keep a template (``"…"^^<xsd:double>`` from ``repr``): they carry no user
text to escape, and the template pays (measured: an xsd:double 0.8 µs against 1.9 µs through
``ox.Literal``, an xsd:dateTime 2.9 against 4.2 µs; 10–13 of them per state vector, about a tenth
of the writer's CPU per vector). Minted IRIs come from
:func:`mtrr_kg.vocab.data_iri` (deterministic, percent-encoded): a replayed report lands on the same
node, so loading a batch twice adds no fact.

Graph layout of a state vector, in the mission's named graph (``GRAPH["observations"]`` outside a
mission), one node with direct properties (12–15 triples)::

    <sv> a mtrr:StateVector ; mtrr:reportedBy <vehicle> ; mtrr:inMission <mission> ;
         mtrr:time "…"^^xsd:dateTime ; mtrr:latitude/longitude/depth/altitude/speed/heading "…"^^xsd:double ;
         [mtrr:battery/salinity/temperature "…"^^xsd:double] ; mtrr:msgId "…" ;
         mtrr:trackBucket <https://w3id.org/mtrr/id/track/{codename}/{YYYY-MM-DDTHH:M0}> .

``<sv>`` is ``data_iri("sv", codename, msg_id)``. The track bucket (one per vehicle and 10 minutes of
UTC time) lets a time-window query find a vehicle's vectors through the object index instead of
scanning every vector of the vehicle: a window of up to 10 minutes touches at most two buckets
(:func:`track_buckets`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from datetime import UTC, datetime, timedelta
from functools import lru_cache
from typing import Any

import pyoxigraph as ox
from rdflib import URIRef

from mtrr_kg import vocab
from mtrr_kg.errors import QueryError
from mtrr_kg.model import EventReport, StateVector, Task, TaskStatusReport
from mtrr_kg.store.terms import sparql_term

#: Named graph of observations made outside any mission.
OBSERVATIONS_GRAPH = URIRef(vocab.GRAPH["observations"])
#: Links a state vector to its (vehicle, 10-minute) bucket. To move into vocab.py with the ontology.
trackBucket = vocab.MTRR.trackBucket
BUCKET_MINUTES = 10

_XSD = str(vocab.XSD)
_DOUBLE = f"^^<{_XSD}double>"
_INTEGER = f"^^<{_XSD}integer>"
_DATETIME = f"^^<{_XSD}dateTime>"


def is_iri(value: str) -> bool:
    """Whether ``value`` is an absolute IRI that N-Triples/SPARQL can carry as ``<value>``."""
    try:
        ox.NamedNode(value)
    except (ValueError, TypeError):
        return False
    return True


def iri(value: str) -> str:
    """``<value>``; ValueError when ``value`` is not an absolute IRI (spaces, ``>``, quotes, no scheme)."""
    try:
        return str(ox.NamedNode(value))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"not an absolute IRI: {value!r} ({exc})") from None


def string(value: str) -> str:
    """A plain string literal, escaped (quotes, backslashes, line breaks, control characters)."""
    return str(ox.Literal(value))


def double(value: float) -> str:
    """An ``xsd:double`` literal whose lexical form round-trips the float exactly."""
    x = float(value)
    if math.isfinite(x):
        return f'"{x!r}"{_DOUBLE}'
    return f'"{"NaN" if math.isnan(x) else "INF" if x > 0 else "-INF"}"{_DOUBLE}'


def integer(value: int) -> str:
    return f'"{int(value)}"{_INTEGER}'


def date_time(value: datetime) -> str:
    """An ``xsd:dateTime`` literal in UTC with microseconds (``…Z``); the datetime must be aware."""
    if value.tzinfo is None:
        raise ValueError(f"naive datetime {value.isoformat()}: times must be timezone-aware")
    text = value.astimezone(UTC).replace(tzinfo=None).isoformat()
    return f'"{text}Z"{_DATETIME}'


def term(node: object) -> str:
    """N-Triples form of an rdflib URIRef or Literal (for VALUES blocks and tests), checked;
    ValueError for anything else or a term pyoxigraph refuses."""
    from rdflib import Literal

    if not isinstance(node, (URIRef, Literal)):
        raise ValueError(f"cannot serialize {node!r} as an N-Triples term")
    try:
        return sparql_term(node)
    except QueryError as exc:
        raise ValueError(exc.message) from None


def mission_graph_of(mission_id: str | None) -> URIRef:
    """Where a report lives: its mission's named graph, or the observations graph outside missions."""
    return vocab.mission_graph(mission_id) if mission_id is not None else OBSERVATIONS_GRAPH


def _bucket_start(time: datetime) -> datetime:
    t = time.astimezone(UTC)
    return t.replace(minute=t.minute - t.minute % BUCKET_MINUTES, second=0, microsecond=0)


def track_bucket(codename: str, time: datetime) -> URIRef:
    """The (vehicle, 10-minute) bucket IRI a vector at ``time`` carries."""
    return _bucket(codename, _bucket_start(time))


@lru_cache(maxsize=4096)
def _bucket(codename: str, start: datetime) -> URIRef:
    return vocab.data_iri("track", codename, start.strftime("%Y-%m-%dT%H:%M"))


_SAFE_PART = re.compile(r"[A-Za-z0-9._~-]+")


@lru_cache(maxsize=1024)
def _node_prefix(kind: str, codename: str) -> str:
    return str(vocab.data_iri(kind, codename, "x"))[:-1]


def report_node(kind: str, codename: str, msg_id: str) -> str:
    """``data_iri(kind, codename, msg_id)`` as a string, fast for the common unreserved msg ids."""
    if _SAFE_PART.fullmatch(msg_id):
        return _node_prefix(kind, codename) + msg_id
    return str(vocab.data_iri(kind, codename, msg_id))


def track_buckets(codename: str, start: datetime, end: datetime) -> list[URIRef]:
    """Every bucket a window ``[start, end]`` touches (two for any 10-minute window), oldest first."""
    out: list[URIRef] = []
    t = _bucket_start(start)
    while t <= end.astimezone(UTC):
        out.append(track_bucket(codename, t))
        t += timedelta(minutes=BUCKET_MINUTES)
    return out


# Pre-serialized predicates and classes: constants of the vocabulary, not user values.
_P = {
    name: iri(str(getattr(vocab, name)))
    for name in (
        "reportedBy",
        "inMission",
        "time",
        "latitude",
        "longitude",
        "depth",
        "altitude",
        "speed",
        "heading",
        "battery",
        "salinity",
        "temperature",
        "msgId",
        "aboutAction",
        "status",
        "progress",
        "eventType",
        "severity",
        "description",
        "dispatchedAction",
        "dispatchedTo",
        "dispatchLevel",
        "sequence",
        "missionState",
        "taskState",
    )
}
_P["bucket"] = iri(str(trackBucket))
_A = iri(str(vocab.RDF.type))
_SV = iri(str(vocab.StateVector))
_STATUS_REPORT = iri(str(vocab.TaskStatusReport))
_EVENT_REPORT = iri(str(vocab.VehicleEventReport))
_DISPATCH = iri(str(vocab.Dispatch))
_STATUS = {name: iri(str(getattr(vocab, name))) for name in vocab.TASK_STATUSES}


def state_vector_nquads(v: StateVector, vehicle_iri: str, mission_iri: str | None, graph: URIRef) -> str:
    """The N-Quads of one state vector (see the module docstring for the layout)."""
    s = f"<{report_node('sv', v.vehicle, v.msg_id)}>"
    g = f" {_graph_term(graph)} .\n"
    p = _P
    parts = [
        s + f" {_A} {_SV}" + g,
        s + f" {p['reportedBy']} {iri(vehicle_iri)}" + g,
        s + f" {p['time']} {date_time(v.time)}" + g,
        s + f" {p['latitude']} {double(v.lat)}" + g,
        s + f" {p['longitude']} {double(v.lon)}" + g,
        s + f" {p['depth']} {double(v.depth)}" + g,
        s + f" {p['altitude']} {double(v.altitude)}" + g,
        s + f" {p['speed']} {double(v.speed)}" + g,
        s + f" {p['heading']} {double(v.heading)}" + g,
        s + f" {p['msgId']} {string(v.msg_id)}" + g,
        s + f" {p['bucket']} <{track_bucket(v.vehicle, v.time)}>" + g,
    ]
    if mission_iri is not None:
        parts.append(s + f" {p['inMission']} {iri(mission_iri)}" + g)
    for name in ("battery", "salinity", "temperature"):
        value = getattr(v, name)
        if value is not None:
            parts.append(s + f" {p[name]} {double(value)}" + g)
    return "".join(parts)


@lru_cache(maxsize=16384)
def _graph_term(graph: str) -> str:
    """``iri(graph)``, cached: graphs, vehicles and missions recur in every batch."""
    return iri(graph)


#: Fields of a journaled state vector after (vehicle, msg_id, time): their predicates, in the order
#: :func:`state_vector_nquads` writes them (the optional ones last, after the mission).
_SV_VALUES = ("latitude", "longitude", "depth", "altitude", "speed", "heading")
_SV_OPTIONAL = ("battery", "salinity", "temperature")


@lru_cache(maxsize=16384)
def _bucket_text(codename: str, start: str) -> str:
    return f"<{vocab.data_iri('track', codename, start)}>"


def utc_key(time: datetime) -> str:
    """``time`` in UTC as ``isoformat()`` writes it (``…+00:00``): such strings sort as the times do
    (microseconds have six digits when present, and ``+`` sorts before ``.``)."""
    return time.astimezone(UTC).isoformat()


def journaled_state_vector_nquads(
    p: list[Any], vehicle_iri: str, mission_iri: str | None, graph: URIRef
) -> tuple[str, str, str, str] | None:
    """The N-Quads of a journaled state vector (payload of :func:`journal.sv_payload
    <mtrr_kg.store.history.journal.sv_payload>`), exactly as :func:`state_vector_nquads` writes the
    record, without rebuilding it: ``(nquads, node, time literal, utc_key)``; None unless its time is
    written in UTC (``…+00:00``, as the wire parser stamps every vector), when the caller takes the
    record's path. The writer's hot loop: this skips the datetime round trip of each vector."""
    when = p[2]
    if not (isinstance(when, str) and when.endswith("+00:00") and len(when) in (25, 32) and when[0] != "0"):
        return None
    codename, msg_id = p[0], p[1]
    node = f"<{report_node('sv', codename, msg_id)}>"
    g = f" {_graph_term(graph)} .\n"
    s, pr = node + " ", _P
    literal = f'"{when[:-6]}Z"{_DATETIME}'
    parts = [
        f"{s}{_A} {_SV}{g}",
        f"{s}{pr['reportedBy']} {_graph_term(vehicle_iri)}{g}",
        f"{s}{pr['time']} {literal}{g}",
    ]
    parts += [f"{s}{pr[name]} {double(value)}{g}" for name, value in zip(_SV_VALUES, p[3:9], strict=True)]
    parts.append(f"{s}{pr['msgId']} {string(msg_id)}{g}")
    parts.append(f"{s}{pr['bucket']} {_bucket_text(codename, when[:15] + '0')}{g}")
    if mission_iri is not None:
        parts.append(f"{s}{pr['inMission']} {_graph_term(mission_iri)}{g}")
    for name, value in zip(_SV_OPTIONAL, p[9:12], strict=True):
        if value is not None:
            parts.append(f"{s}{pr[name]} {double(value)}{g}")
    return "".join(parts), node, literal, when


def _node(subject: str, graph: URIRef, pairs: Iterable[tuple[str, str]]) -> str:
    """N-Quads of one node: ``subject`` (serialized) with each (predicate, object) in ``graph``."""
    g = f" {iri(graph)} .\n"
    return "".join(f"{subject} {p} {o}{g}" for p, o in pairs)


def status_nquads(r: TaskStatusReport, vehicle_iri: str, mission_iri: str, graph: URIRef) -> str:
    """The N-Quads of one (accepted) task status report, node ``data_iri("status", vehicle, msg_id)``."""
    p = _P
    pairs = [
        (_A, _STATUS_REPORT),
        (p["reportedBy"], iri(vehicle_iri)),
        (p["inMission"], iri(mission_iri)),
        (p["aboutAction"], iri(r.task)),
        (p["status"], _STATUS[r.status.value]),
        (p["time"], date_time(r.time)),
        (p["msgId"], string(r.msg_id)),
    ]
    if r.progress is not None:
        pairs.append((p["progress"], double(r.progress)))
    return _node(iri(vocab.data_iri("status", r.vehicle, r.msg_id)), graph, pairs)


def event_nquads(e: EventReport, vehicle_iri: str, mission_iri: str | None, graph: URIRef) -> str:
    """The N-Quads of one vehicle event report, node ``data_iri("event", vehicle, msg_id)``."""
    p = _P
    pairs = [
        (_A, _EVENT_REPORT),
        (p["reportedBy"], iri(vehicle_iri)),
        (p["time"], date_time(e.time)),
        (p["eventType"], string(e.type)),
        (p["severity"], string(e.severity)),
        (p["description"], string(e.description)),
        (p["msgId"], string(e.msg_id)),
    ]
    if mission_iri is not None:
        pairs.append((p["inMission"], iri(mission_iri)))
    return _node(iri(vocab.data_iri("event", e.vehicle, e.msg_id)), graph, pairs)


def dispatch_nquads(
    node: URIRef, task: Task, vehicle_iri: str, mission_iri: str, time: datetime, graph: URIRef
) -> str:
    """The N-Quads of one dispatch (a task sent to a vehicle) as node ``node``."""
    p = _P
    pairs = [
        (_A, _DISPATCH),
        (p["inMission"], iri(mission_iri)),
        (p["dispatchedAction"], iri(task.task)),
        (p["dispatchedTo"], iri(vehicle_iri)),
        (p["dispatchLevel"], string(task.level)),
        (p["sequence"], integer(task.seq)),
        (p["time"], date_time(time)),
    ]
    return _node(iri(node), graph, pairs)


def values_block(variables: Iterable[str], rows: Iterable[Iterable[str]]) -> str:
    """A SPARQL ``VALUES`` block from already-serialized terms (each made by this module)."""
    names = " ".join(f"?{v}" for v in variables)
    body = "\n".join("(" + " ".join(row) + ")" for row in rows)
    return f"VALUES ({names}) {{\n{body}\n}}"
