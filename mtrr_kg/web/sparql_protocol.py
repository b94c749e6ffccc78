"""The SPARQL 1.1 Protocol's query operation over the station's graph store, apart from any web framework.

`SPARQL 1.1 Protocol <https://www.w3.org/TR/sparql11-protocol/>`_ §2.1: a query goes in, a result
document in the negotiated format comes out, or a :class:`ProtocolError` carrying the HTTP status and a
message a person can act on. :mod:`mtrr_kg.web.sparql` turns these into HTTP responses.

Limits (options of ``mtrr serve``, see :class:`EndpointLimits`): a query runs for at most ``timeout``
seconds and answers at most ``max_rows`` solutions (triples for CONSTRUCT, DESCRIBE and graph reads);
past either the request is refused with a message saying which limit and how to stay inside it — an
answer is never cut short silently. At most ``max_running`` queries evaluate at once.

On the embedded store (pyoxigraph) every query reads one snapshot of the store (the writer thread keeps
writing, and is never blocked) and the engine releases the GIL while it evaluates, so a query in a
worker thread does not stall the manager. ``SERVICE`` is refused before evaluation: Oxigraph would
otherwise open an HTTP connection to any host a query names.
"""

from __future__ import annotations

import io
import json
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import IO, cast

import pyoxigraph as ox
from rdflib import BNode, Literal, URIRef
from rdflib.term import Node

from mtrr_kg.errors import MtrrError
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.terms import UPDATE_KEYWORDS, keywords, projected_variables, query_form, to_ox

__all__ = [
    "GRAPH_TYPES",
    "RESULT_TYPES",
    "Answer",
    "EndpointLimits",
    "ProtocolError",
    "evaluate",
    "graph_document",
    "negotiate",
    "refuse_service",
    "serialize",
]

DEFAULT_TIMEOUT = 30.0
DEFAULT_MAX_ROWS = 100_000
DEFAULT_MAX_RUNNING = 4

_XSD_STRING = "http://www.w3.org/2001/XMLSchema#string"

#: Result formats of SELECT and ASK, by media type (the first is the default).
RESULT_TYPES: dict[str, ox.QueryResultsFormat] = {
    "application/sparql-results+json": ox.QueryResultsFormat.JSON,
    "application/sparql-results+xml": ox.QueryResultsFormat.XML,
    "text/csv": ox.QueryResultsFormat.CSV,
    "text/tab-separated-values": ox.QueryResultsFormat.TSV,
    "application/json": ox.QueryResultsFormat.JSON,
    "application/xml": ox.QueryResultsFormat.XML,
    "text/xml": ox.QueryResultsFormat.XML,
}
#: RDF formats of CONSTRUCT, DESCRIBE, graph reads and the service description (the first is the default).
GRAPH_TYPES: dict[str, ox.RdfFormat] = {
    "text/turtle": ox.RdfFormat.TURTLE,
    "application/n-triples": ox.RdfFormat.N_TRIPLES,
    "application/ld+json": ox.RdfFormat.JSON_LD,
    "application/rdf+xml": ox.RdfFormat.RDF_XML,
    "application/x-turtle": ox.RdfFormat.TURTLE,
    "text/plain": ox.RdfFormat.N_TRIPLES,
    # JSON-LD is JSON: a client asking a CONSTRUCT for JSON (SPARQLWrapper's JSON) gets it.
    "application/json": ox.RdfFormat.JSON_LD,
}
#: ``format=NAME`` overrides of the Accept header (for browsers and curl), by short name: the first
#: type offered for the answer wins, so ``json`` and ``xml`` mean SPARQL results for SELECT and ASK
#: and JSON-LD or RDF/XML for graphs (SPARQLWrapper sends ``format=json`` for a CONSTRUCT too).
FORMAT_NAMES: dict[str, tuple[str, ...]] = {
    "json": ("application/sparql-results+json", "application/ld+json"),
    "xml": ("application/sparql-results+xml", "application/rdf+xml"),
    "csv": ("text/csv",),
    "tsv": ("text/tab-separated-values",),
    "turtle": ("text/turtle",),
    "n3": ("text/turtle",),  # Turtle is N3
    "ntriples": ("application/n-triples",),
    "jsonld": ("application/ld+json",),
    "json-ld": ("application/ld+json",),
    "rdfxml": ("application/rdf+xml",),
    "rdf+xml": ("application/rdf+xml",),
    "rdf": ("application/rdf+xml",),
}


class ProtocolError(MtrrError):
    """A request the endpoint refuses: ``status`` is the HTTP status to answer with, ``retry_after``
    (seconds) a ``Retry-After`` header to send with it."""

    def __init__(
        self, status: int, message: str, *, hint: str | None = None, retry_after: int | None = None
    ) -> None:
        super().__init__(message, hint=hint)
        self.status = status
        self.retry_after = retry_after


@dataclass(frozen=True)
class EndpointLimits:
    """What one query may take: ``timeout`` seconds, ``max_rows`` solutions or triples, and at most
    ``max_running`` queries evaluating at once (``mtrr serve --sparql-timeout/--sparql-max-rows``)."""

    timeout: float = DEFAULT_TIMEOUT
    max_rows: int = DEFAULT_MAX_ROWS
    max_running: int = DEFAULT_MAX_RUNNING
    _running: threading.BoundedSemaphore = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_running", threading.BoundedSemaphore(self.max_running))


@dataclass
class Answer:
    """A query's answer, held in full (it was counted against the cap): solutions with their
    ``variables``, a ``boolean``, or ``triples``. On the embedded store, solutions come as ``tsv``
    instead (the engine's own SPARQL TSV document, one line per solution), never as Python rows."""

    form: str
    variables: list[str] = field(default_factory=list)
    rows: list[tuple[ox.NamedNode | ox.BlankNode | ox.Literal | ox.Triple | None, ...]] = field(
        default_factory=list
    )
    boolean: bool | None = None
    triples: list[ox.Triple] = field(default_factory=list)
    tsv: bytes | None = None


# --- content negotiation
def _accepted(header: str) -> list[tuple[float, int, str]]:
    ranges: list[tuple[float, int, str]] = []
    for position, part in enumerate(header.split(",")):
        media, *params = (piece.strip() for piece in part.split(";"))
        if not media:
            continue
        quality = 1.0
        for param in params:
            key, _, value = param.partition("=")
            if key.strip().lower() == "q":
                try:
                    quality = float(value)
                except ValueError:
                    quality = 0.0
        ranges.append((quality, position, media.lower()))
    return ranges


def negotiate(accept: str | None, offered: Sequence[str], format_name: str | None = None) -> str:
    """The media type to answer with, from ``offered`` (first = default), for an Accept header
    (quality values and wildcards honoured) or ``format=`` values that override it (names or media
    types, comma-separated; the first one offered wins).

    Raises ProtocolError 406 naming the offered types when none is acceptable."""
    if format_name:
        # Each comma-separated piece is a name or a media type: SPARQLWrapper sends both
        # (format=json-ld&format=application/ld+json,application/x-json+ld).
        for piece in (p.strip().lower() for p in format_name.split(",")):
            for media in FORMAT_NAMES.get(piece, (piece,)):
                if media in offered:
                    return media
        names = ", ".join(name for name, types in FORMAT_NAMES.items() if set(types) & set(offered))
        raise ProtocolError(406, f"format={format_name!r} is not offered for this answer; use one of {names}")
    if not accept or not accept.strip():
        return offered[0]
    best: tuple[float, int, int] | None = None
    chosen = None
    for quality, position, media in _accepted(accept):
        if quality <= 0:
            continue
        for rank, candidate in enumerate(offered):
            major = candidate.split("/")[0]
            if media in (candidate, "*/*", f"{major}/*"):
                # Specific types beat wildcards at equal quality; then the client's order, then ours.
                key = (quality, 0 if "*" in media else 1, -position * 100 - rank)
                if best is None or key > best:
                    best, chosen = key, candidate
                break
    if chosen is None:
        raise ProtocolError(
            406,
            f"cannot answer in any type the Accept header asks for ({accept.strip()[:200]})",
            hint=f"this answer is offered as {', '.join(offered[:4])}",
        )
    return chosen


# --- the query operation
def refuse_service(text: str) -> None:
    """ProtocolError 400 when the query names a ``SERVICE`` (federation would reach outside hosts)."""
    if "SERVICE" in keywords(text):
        raise ProtocolError(
            400,
            "SERVICE is not allowed: this endpoint never calls other hosts",
            hint="query the other endpoint yourself and join the answers on your side",
        )


def _refuse_non_query(text: str) -> None:
    """ProtocolError 400 for a text that is no query: an update, or a query that does not parse
    (the parser's message then says where; it runs on an empty store, so nothing is evaluated)."""
    if UPDATE_KEYWORDS & set(keywords(text)):
        raise ProtocolError(400, "this is a SPARQL Update, not a query: send it as update=, with POST")
    try:
        ox.Store().query(text)
    except SyntaxError as exc:
        raise ProtocolError(400, f"SPARQL syntax error: {exc}") from None
    except (RuntimeError, OSError):
        pass
    raise ProtocolError(400, "this text is not a single SPARQL query")


class _Deadline:
    def __init__(self, limits: EndpointLimits) -> None:
        self.limits = limits
        self.end = time.monotonic() + limits.timeout

    def check(self) -> None:
        if time.monotonic() > self.end:
            raise ProtocolError(
                503,
                f"the query ran longer than the endpoint's limit of {self.limits.timeout:g} s",
                hint="narrow it (a time window, a LIMIT), or raise mtrr serve --sparql-timeout",
            )

    def count(self, n: int, what: str) -> None:
        if n > self.limits.max_rows:
            raise ProtocolError(
                400,
                f"the answer has more than {self.limits.max_rows} {what} (the endpoint's limit)",
                hint="add a LIMIT (and OFFSET to page), or raise mtrr serve --sparql-max-rows",
            )
        if n % 256 == 0:
            self.check()


class _CountingSink(io.RawIOBase):
    """Where the engine writes a SELECT's answer as SPARQL TSV: one line per solution after the
    header, so counting newlines counts rows, and past the cap or the deadline ``write`` refuses
    (the engine stops there and reports an OSError; :attr:`refusal` says why).

    Why TSV written by the engine rather than rows taken one by one: every solution fetched from
    Python takes the GIL back from the graph writer's thread (measured: the 10-minute track's 601
    rows cost 2-3x the engine's own time that way, far more while the writer runs), while the
    engine writes the whole document in a few large chunks. TSV spells every term exactly (IRIs,
    blank node labels, literals with datatype or language), so the other formats are converted
    from it losslessly."""

    def __init__(self, deadline: _Deadline) -> None:
        super().__init__()
        self.deadline = deadline
        self.parts: list[bytes] = []
        self.lines = 0
        self.refusal: ProtocolError | None = None

    def writable(self) -> bool:
        return True

    def write(self, data: bytes | bytearray | memoryview) -> int:  # type: ignore[override]
        chunk = bytes(data)
        self.lines += chunk.count(b"\n")
        try:
            self.deadline.check()
            if self.lines - 1 > self.deadline.limits.max_rows:  # the header is the first line
                self.deadline.count(self.lines - 1, "rows")
        except ProtocolError as exc:
            self.refusal = exc
            raise OSError(exc.message) from None
        self.parts.append(chunk)
        return len(chunk)


def _graph_nodes(iris: Iterable[str]) -> list[ox.NamedNode]:
    nodes = []
    for iri in iris:
        try:
            nodes.append(ox.NamedNode(iri))
        except ValueError:
            raise ProtocolError(400, f"not an IRI in default-graph-uri/named-graph-uri: {iri!r}") from None
    return nodes


def evaluate(
    graph: GraphStore,
    text: str,
    limits: EndpointLimits,
    *,
    default_graphs: Sequence[str] = (),
    named_graphs: Sequence[str] = (),
) -> Answer:
    """Run the query ``text`` on ``graph`` within ``limits`` (call it in a worker thread).

    ``default_graphs``/``named_graphs`` are the protocol's ``default-graph-uri``/``named-graph-uri``:
    graphs *of this store* that make up the query's dataset (nothing is ever fetched).
    Raises ProtocolError: 400 for an update sent as a query, SERVICE, a syntax error (with the
    parser's message) or too many rows; 503 past the timeout or when ``max_running`` queries run."""
    refuse_service(text)
    store = getattr(graph, "store", None) if graph.embedded else None
    embedded = isinstance(store, ox.Store)
    # On the embedded store the engine's parser tells a query from anything else, and its answer
    # tells the form: rdflib's parser (query_form) holds the GIL ~10 ms for every text it has not
    # seen, i.e. for every named query with new parameter values.
    form = "" if embedded else query_form(text)
    if form == "UPDATE":
        _refuse_non_query(text)
    # A query waits its turn (up to the timeout) rather than being refused at once: bursts of
    # analysts queue, and at most max_running evaluations compete with the manager for the CPU.
    if not limits._running.acquire(timeout=limits.timeout):
        raise ProtocolError(
            503,
            f"{limits.max_running} queries kept the endpoint busy for {limits.timeout:g} s; try again later",
        )
    try:
        deadline = _Deadline(limits)  # the time spent waiting for a turn does not count
        if isinstance(store, ox.Store):
            return _evaluate_oxigraph(store, text, deadline, default_graphs, named_graphs)
        if default_graphs or named_graphs:
            raise ProtocolError(400, f"default-graph-uri/named-graph-uri are not supported on {graph.url}")
        return _evaluate_generic(graph, text, form, deadline)
    finally:
        limits._running.release()


def _evaluate_oxigraph(
    store: ox.Store,
    text: str,
    deadline: _Deadline,
    default_graphs: Sequence[str],
    named_graphs: Sequence[str],
) -> Answer:
    """The query on the embedded store; its form is the kind of answer the engine gives (CONSTRUCT
    and DESCRIBE are sent alike), a text the engine does not parse is refused as
    :func:`_refuse_non_query` says (an update, or the syntax error)."""
    options: dict[str, object] = {}
    if default_graphs:
        options["default_graph"] = _graph_nodes(default_graphs)
    if named_graphs:
        options["named_graphs"] = _graph_nodes(named_graphs)
    result: ox.QuerySolutions | ox.QueryBoolean | ox.QueryTriples | None = None
    try:
        result = store.query(text, **options)  # type: ignore[arg-type]
        if isinstance(result, ox.QueryBoolean):
            return Answer("ASK", boolean=bool(result))
        if isinstance(result, ox.QuerySolutions):
            names = [v.value for v in result.variables]
            sink = _CountingSink(deadline)
            try:
                result.serialize(cast("IO[bytes]", sink), format=ox.QueryResultsFormat.TSV)
            except OSError:
                if sink.refusal is not None:  # the cap or the deadline, raised inside write()
                    raise sink.refusal from None
                raise
            return Answer("SELECT", variables=names, tsv=b"".join(sink.parts))
        answer = Answer("CONSTRUCT")
        for triple in result:
            answer.triples.append(triple)
            deadline.count(len(answer.triples), "triples")
        return answer
    except SyntaxError as exc:
        if query_form(text) == "UPDATE":  # only on this error path: the parser is slow
            _refuse_non_query(text)
        raise ProtocolError(400, f"SPARQL syntax error: {exc}") from None
    except RuntimeError as exc:  # evaluation errors the engine reports (unsupported function, …)
        raise ProtocolError(400, f"the query cannot be evaluated: {exc}") from None
    except OSError as exc:
        raise ProtocolError(503, f"the graph store failed the query: {exc}") from None
    finally:
        # pyoxigraph's result iterators must be dropped on the thread that made them; a raised
        # ProtocolError's traceback would otherwise carry them to the event loop's thread.
        result = None


def _evaluate_generic(graph: GraphStore, text: str, form: str, deadline: _Deadline) -> Answer:
    # A remote back end answers in full; the cap is applied to what came back.
    try:
        if form == "ASK":
            return Answer(form, boolean=graph.ask(text))
        if form == "SELECT":
            rows = graph.select(text)
            names = list(projected_variables(text) or dict.fromkeys(k for row in rows for k in row))
            deadline.count(len(rows), "rows")
            return Answer(form, names, [tuple(_ox(row.get(n)) for n in names) for row in rows])
        triples = list(graph.construct(text))
        deadline.count(len(triples), "triples")
        return Answer(form, triples=[ox.Triple(to_ox(s), to_ox(p), to_ox(o)) for s, p, o in triples])  # type: ignore[arg-type]
    except ProtocolError:
        raise
    except MtrrError as exc:
        raise ProtocolError(400 if "syntax" in exc.message.lower() else 503, exc.message) from None


def _ox(term: Node | None) -> ox.NamedNode | ox.BlankNode | ox.Literal | None:
    if term is None:
        return None
    if isinstance(term, (URIRef, BNode, Literal)):
        converted = to_ox(term)
        assert not isinstance(converted, ox.Triple)
        return converted
    raise ProtocolError(500, f"the store returned a term the endpoint cannot send: {term!r}")


# --- serialization
def _json_term(term: ox.NamedNode | ox.BlankNode | ox.Literal | ox.Triple) -> dict[str, object]:
    if isinstance(term, ox.NamedNode):
        return {"type": "uri", "value": term.value}
    if isinstance(term, ox.BlankNode):
        return {"type": "bnode", "value": term.value}
    if isinstance(term, ox.Literal):
        out: dict[str, object] = {"type": "literal", "value": term.value}
        if term.language:
            out["xml:lang"] = term.language
        elif term.datatype.value != _XSD_STRING:
            out["datatype"] = term.datatype.value
        return out
    return {
        "type": "triple",
        "value": {
            "subject": _json_term(term.subject),
            "predicate": _json_term(term.predicate),
            "object": _json_term(term.object),
        },
    }


def _solutions_json(answer: Answer) -> bytes:
    if answer.boolean is not None:
        return json.dumps({"head": {}, "boolean": answer.boolean}).encode()
    bindings = [
        {name: _json_term(term) for name, term in zip(answer.variables, row, strict=True) if term is not None}
        for row in answer.rows
    ]
    document = {"head": {"vars": answer.variables}, "results": {"bindings": bindings}}
    return json.dumps(document, ensure_ascii=False).encode()


def serialize(answer: Answer, media_type: str) -> bytes:
    """The answer as a document of ``media_type`` (a key of RESULT_TYPES or GRAPH_TYPES as fits)."""
    if answer.form in ("CONSTRUCT", "DESCRIBE"):
        return ox.serialize(answer.triples, format=GRAPH_TYPES[media_type], prefixes=_prefixes()) or b""
    target = RESULT_TYPES[media_type]
    if answer.tsv is not None:
        if target == ox.QueryResultsFormat.TSV:
            return answer.tsv
        parsed_tsv = ox.parse_query_results(answer.tsv, ox.QueryResultsFormat.TSV)
        return parsed_tsv.serialize(format=target) or b""
    document = _solutions_json(answer)
    if target == ox.QueryResultsFormat.JSON:
        return document
    # Oxigraph's own serializers write XML, CSV and TSV exactly to their specs; the collected
    # answer reaches them through its JSON form.
    parsed = ox.parse_query_results(document, ox.QueryResultsFormat.JSON)
    return parsed.serialize(format=target) or b""


def offered_types(form: str) -> list[str]:
    """The media types an answer of ``form`` can be sent as (the default first)."""
    return list(GRAPH_TYPES if form in ("CONSTRUCT", "DESCRIBE") else RESULT_TYPES)


def _prefixes() -> dict[str, str]:
    from mtrr_kg.store.terms import EXPORT_PREFIXES

    return dict(EXPORT_PREFIXES)


# --- Graph Store Protocol reads
_EXPORT_NAMES = {
    ox.RdfFormat.TURTLE: "turtle",
    ox.RdfFormat.N_TRIPLES: "ntriples",
    ox.RdfFormat.JSON_LD: "jsonld",
    ox.RdfFormat.RDF_XML: "xml",
}


def graph_document(graph: GraphStore, name: str | None, media_type: str, limits: EndpointLimits) -> bytes:
    """The triples of the named graph ``name`` (None: the default graph) as ``media_type``
    (`Graph Store Protocol <https://www.w3.org/TR/sparql11-http-rdf-update/>`_ §5.2, GET).

    Raises ProtocolError 404 for a graph the store does not hold, 400 past ``max_rows`` triples."""
    fmt = GRAPH_TYPES[media_type]
    target: ox.NamedNode | ox.DefaultGraph
    try:
        target = ox.DefaultGraph() if name is None else ox.NamedNode(name)
    except ValueError:
        raise ProtocolError(400, f"graph={name!r} is not an IRI") from None
    store = getattr(graph, "store", None) if graph.embedded else None
    if not isinstance(store, ox.Store):  # a remote back end: its own export, in full
        if name is None:
            raise ProtocolError(400, f"the default graph cannot be read from {graph.url} here")
        return graph.export(_EXPORT_NAMES[fmt], URIRef(name))
    if isinstance(target, ox.NamedNode) and not store.contains_named_graph(target):
        raise ProtocolError(404, f"the store holds no graph {name}")
    deadline = _Deadline(limits)

    def triples() -> Iterator[ox.Triple]:
        for n, quad in enumerate(store.quads_for_pattern(None, None, None, target), start=1):
            deadline.count(n, "triples")
            yield quad.triple

    try:
        collected = list(triples())
    except OSError as exc:
        raise ProtocolError(503, f"the graph store failed the read: {exc}") from None
    return ox.serialize(collected, format=fmt, prefixes=_prefixes()) or b""
