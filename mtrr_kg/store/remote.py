"""Remote graph stores: any SPARQL 1.1 endpoint (Query, Update, Graph Store Protocol) over httpx.

One keep-alive client per store, with timeouts; the endpoints come from the store URL (the server
flavours and their paths are here, :meth:`Endpoints.from_url`). Errors are mapped at this boundary: a
network failure or timeout is StoreUnavailable, a query the engine rejects is QueryError carrying the
engine's message, RDF it cannot parse is RdfSyntaxError.

Bound parameters travel as an inline VALUES block built by the checked serializer
(:mod:`mtrr_kg.store.binding`); the read path refuses any text that does not parse as a query
(:mod:`mtrr_kg.store.forms`: Virtuoso's ``/sparql`` would otherwise run an update sent as ``query=``).

Bulk writes: Oxigraph server takes N-Quads in one Graph Store POST (atomic). Elsewhere a batch for one
graph is one Graph Store POST (atomic), a small batch over several graphs one ``INSERT DATA``
(atomic), and a big batch over several graphs one Graph Store POST per graph (atomic per graph).
Incoming RDF text is split by graph with pyoxigraph's parser (Rust); no Python term conversion.

Virtuoso (7.2) prints xsd:double with 6 significant digits in every result format that keeps
datatypes (measured: ``63.4417123456`` comes back as ``63.4417`` in JSON, XML, CSV, N-Triples and
Graph Store GET), while it keeps xsd:decimal exactly (to about 15 significant digits). So on Virtuoso
doubles and floats are written as the xsd:decimal of the same value (in ``add``, ``load``, ``update``
texts and bound parameters): the value round-trips to 15 significant digits and numeric comparison,
ordering and arithmetic are unchanged, but the literal reads back as xsd:decimal
(:attr:`RemoteStore.keeps_double_datatype` is False). xsd:decimal — the ontology's range for
positions and CTD values — round-trips unchanged everywhere.
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from collections.abc import Iterable, Iterator
from decimal import Decimal, InvalidOperation
from functools import lru_cache
from typing import Any, ClassVar, Self
from urllib.parse import parse_qs, urlsplit, urlunsplit

import httpx
import pyoxigraph as ox
from rdflib import BNode, Graph, Literal, URIRef
from rdflib.namespace import XSD
from rdflib.term import Node

from mtrr_kg import redaction
from mtrr_kg.errors import ConfigError, QueryError, RdfSyntaxError, StoreError, StoreUnavailable
from mtrr_kg.store.base import Bindings, GraphStore, Quad, Row
from mtrr_kg.store.binding import bind
from mtrr_kg.store.forms import query_form, syntax_error
from mtrr_kg.store.terms import (
    EXPORT_PREFIXES,
    cached_literal,
    check_iri,
    from_ox,
    nquads,
    rdf_format,
    sparql_term,
    to_ox_quad,
)
from mtrr_kg.store.urls import bad_graph_url

__all__ = ["Endpoints", "RemoteStore"]

#: Above this many quads over several graphs, ``load`` posts graph by graph instead of one INSERT DATA.
INSERT_DATA_LIMIT = 20_000

_RESULTS_JSON = "application/sparql-results+json"
_XSD_DOUBLE = str(XSD.double)
_XSD_FLOAT = str(XSD.float)
_XSD_DECIMAL = str(XSD.decimal)
_XSD_STRING = str(XSD.string)

# Graphs a fresh Virtuoso holds for itself; "the whole store" means every other graph.
_VIRTUOSO_SYSTEM_GRAPHS = (
    "http://www.openlinksw.com/",
    "http://www.w3.org/ns/ldp#",
    "http://localuriqaserver/",
    "http://www.w3.org/2002/07/owl#",
    "urn:activitystreams-owl:map",
)

_COUNT_BY_GRAPH = "SELECT ?g (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } } GROUP BY ?g"
_COUNT_DEFAULT = "SELECT (COUNT(*) AS ?n) WHERE { ?s ?p ?o }"
_COUNT_GRAPH = "SELECT (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } }"
_ALL_QUADS = "SELECT ?s ?p ?o ?g WHERE { GRAPH ?g { ?s ?p ?o } }"
_DEFAULT_TRIPLES = "SELECT ?s ?p ?o WHERE { ?s ?p ?o }"

_DOUBLE_IN_TEXT = re.compile(
    r'"([^"\\\n]*)"\^\^(?:<http://www\.w3\.org/2001/XMLSchema#(?:double|float)>|xsd:(?:double|float)\b)'
)


# --- where each server flavour answers -------------------------------------------------------------
#: flavour → (query, update, Graph Store Protocol) paths below the URL's path, and what that path names
#: when it must not be empty. ``sparql`` is not here: its URL gives every endpoint.
_FLAVOURS: dict[str, tuple[str, str, str, str | None]] = {
    "oxigraph": ("/query", "/update", "/store", None),
    "fuseki": (
        "/query",
        "/update",
        "/data",
        "fuseki+http needs the dataset, e.g. fuseki+http://127.0.0.1:3030/ds",
    ),
    "virtuoso": ("/sparql", "/sparql", "/sparql-graph-crud", None),
    "graphdb": (
        "",
        "/statements",
        "/rdf-graphs/service",
        "graphdb+http needs the repository, e.g. …:7200/repositories/mtrr",
    ),
}


def _timeout(url: str, params: dict[str, list[str]]) -> float:
    if "timeout" not in params:
        return 30.0
    try:
        timeout = float(params["timeout"][-1])
    except ValueError:
        raise bad_graph_url(url, "timeout must be a number of seconds") from None
    if timeout <= 0:
        raise bad_graph_url(url, "timeout must be positive")
    return timeout


class Endpoints:
    """Where a remote store answers: query, update and (optional) Graph Store Protocol URLs."""

    def __init__(
        self, flavor: str, query: str, update: str, store: str | None, timeout: float = 30.0
    ) -> None:
        self.flavor = flavor
        self.query = query
        self.update = update
        self.store = store
        self.timeout = timeout

    @classmethod
    def from_url(cls, url: str) -> Endpoints:
        """The endpoints of a ``FLAVOUR+http(s)://…`` URL (see :mod:`mtrr_kg.store.graph`).

        Raises ConfigError naming the URL and what is wrong with it."""
        flavor, _, transport = url.partition(":")[0].lower().partition("+")
        if transport not in ("http", "https") or flavor not in (*_FLAVOURS, "sparql"):
            raise bad_graph_url(url, f"unknown scheme {flavor}+{transport!s}")
        parts = urlsplit(url)
        if not parts.hostname:
            raise bad_graph_url(url, "no host")
        try:
            parts.port  # noqa: B018 - validates the port
        except ValueError:
            raise bad_graph_url(url, "the port is not a number") from None
        params = parse_qs(parts.query, keep_blank_values=True)
        unknown = set(params) - {"update", "store", "timeout"}
        if unknown:
            raise bad_graph_url(url, f"unknown parameter(s) {', '.join(sorted(unknown))}")
        timeout = _timeout(url, params)
        path = parts.path.rstrip("/")
        base = urlunsplit((transport, parts.netloc, path, "", ""))
        if flavor == "sparql":
            return cls._generic(url, base, params, timeout)
        query, update, store, needs_path = _FLAVOURS[flavor]
        if needs_path and not path:
            raise bad_graph_url(url, needs_path)
        return cls(flavor, base + query, base + update, base + store, timeout)

    @classmethod
    def _generic(cls, url: str, base: str, params: dict[str, list[str]], timeout: float) -> Endpoints:
        # sparql+http: the path is the query endpoint; update defaults to it, store is optional.
        update = params.get("update", [base])[-1]
        store = params.get("store", [None])[-1]
        for name, value in (("update", update), ("store", store)):
            if value is not None and urlsplit(value).scheme not in ("http", "https"):
                raise bad_graph_url(url, f"{name}= must be an http(s) URL, got {value!r}")
        return cls("sparql", base, update, store or None, timeout)

    def __repr__(self) -> str:
        return (
            f"Endpoints({self.flavor!r}, query={self.query!r}, update={self.update!r}, "
            f"store={self.store!r}, timeout={self.timeout})"
        )


def _decimal_lexical(lexical: str) -> str | None:
    """The xsd:decimal form of a double's lexical form, or None when it has none worth storing
    (NaN, infinities, magnitudes beyond what Virtuoso's decimal keeps)."""
    try:
        value = float(lexical)
    except ValueError:
        return None
    if value != value or value in (float("inf"), float("-inf")):
        return None
    if value != 0 and not 1e-12 <= abs(value) < 1e15:
        return None
    try:
        return format(Decimal(repr(value)), "f")
    except InvalidOperation:
        return None


def _virtuoso_text(text: str) -> str:
    def replace(match: re.Match[str]) -> str:
        decimal = _decimal_lexical(match.group(1))
        if decimal is None:
            return match.group(0)
        return f'"{decimal}"^^<{_XSD_DECIMAL}>'

    return _DOUBLE_IN_TEXT.sub(replace, text)


def _virtuoso_term(term: Node) -> Node:
    if isinstance(term, Literal) and str(term.datatype) in (_XSD_DOUBLE, _XSD_FLOAT):
        decimal = _decimal_lexical(str(term))
        if decimal is not None:
            return Literal(decimal, datatype=XSD.decimal)
    return term


def _count(rows: list[Row]) -> int:
    return int(str(rows[0]["n"])) if rows and "n" in rows[0] else 0


@lru_cache(maxsize=8192)
def _iri(value: str) -> URIRef:
    return URIRef(value)


class RemoteStore(GraphStore):
    """A SPARQL 1.1 endpoint behind the :class:`GraphStore` interface (built by ``open_graph_store``).

    Connects lazily; every method raises StoreUnavailable when the server cannot be reached or does
    not answer within the URL's timeout.
    """

    durable_writes: ClassVar[bool] = False
    embedded: ClassVar[bool] = False

    def __init__(self, url: str, endpoints: Endpoints, transport: httpx.BaseTransport | None = None) -> None:
        #: The URL as shown in messages (its password, if any, masked).
        self.url = redaction.url(url)
        self.endpoints = endpoints
        self.virtuoso = endpoints.flavor == "virtuoso"
        #: False on Virtuoso: an xsd:double is stored, and read back, as the xsd:decimal of its value.
        self.keeps_double_datatype = not self.virtuoso
        self._client = httpx.Client(
            timeout=httpx.Timeout(endpoints.timeout, connect=min(endpoints.timeout, 5.0)),
            limits=httpx.Limits(max_keepalive_connections=4, keepalive_expiry=30.0),
            headers={"User-Agent": "mtrr-kg"},
            trust_env=False,  # never route store traffic through a proxy taken from the environment
            transport=transport,
        )

    @classmethod
    def from_url(cls, url: str) -> Self:
        """The store at a ``FLAVOUR+http(s)://…`` URL (ConfigError for a bad one); connects lazily."""
        return cls(url, Endpoints.from_url(url))

    # --- HTTP plumbing
    def _request(
        self,
        method: str,
        url: str,
        *,
        what: str,
        syntax_error: type[StoreError] | type[RdfSyntaxError] = QueryError,
        **kwargs: Any,
    ) -> httpx.Response:
        try:
            response = self._client.request(method, url, **kwargs)
        except httpx.TimeoutException as exc:
            raise StoreUnavailable(
                f"{self.url}: no answer to {what} within {self.endpoints.timeout:g} s ({exc})"
            ) from exc
        except httpx.TransportError as exc:
            raise StoreUnavailable(f"cannot reach the graph store {self.url}: {exc}") from exc
        if response.is_success:
            return response
        body = response.text.strip()[:800]
        status = response.status_code
        if status == 400 or (status == 500 and self._engine_refusal(body)):
            raise syntax_error(f"{self.endpoints.flavor} refused the {what}: {body}")
        if status in (401, 403):
            raise StoreError(
                f"{self.url} denied the {what} (HTTP {status}): {body}",
                hint="on Virtuoso run: isql-vt PORT dba PASSWORD exec='GRANT SPARQL_UPDATE TO \"SPARQL\"'"
                if self.virtuoso
                else "check the endpoint's access rights",
            )
        if status in (502, 503, 504):
            raise StoreUnavailable(f"{self.url} is unavailable (HTTP {status}): {body}")
        raise StoreError(f"{self.url} failed the {what} (HTTP {status}): {body}")

    def _engine_refusal(self, body: str) -> bool:
        # Virtuoso answers 500 for compile and runtime errors of a query; its SQL state says which.
        return self.virtuoso and body.startswith(("Virtuoso 37000", "Virtuoso 22023", "Virtuoso 42"))

    def _prepare(self, text: str, bindings: Bindings | None) -> str:
        return bind(text, bindings, _virtuoso_term if self.virtuoso else None)

    def _query(self, query: str, bindings: Bindings | None, expected: tuple[str, ...], accept: str) -> bytes:
        form = query_form(query)
        if form not in expected:
            error = syntax_error(query)
            raise QueryError(
                f"expected a {' or '.join(expected)} query, got {'an update' if form == 'UPDATE' else form}"
                + (f" (or a text that does not parse: {error})" if error else "")
            )
        text = self._prepare(query, bindings)
        response = self._request(
            "POST", self.endpoints.query, what="query", data={"query": text}, headers={"Accept": accept}
        )
        return response.content

    # --- result parsing
    def _json_term(self, value: dict[str, str]) -> Node:
        kind = value.get("type")
        lexical = value.get("value", "")
        if kind == "uri":
            return _iri(lexical)
        if kind == "bnode":
            return BNode(lexical)
        return cached_literal(lexical, value.get("datatype") or _XSD_STRING, value.get("xml:lang"))

    def _results(self, content: bytes) -> dict[str, Any]:
        try:
            document: dict[str, Any] = json.loads(content)
        except ValueError as exc:
            raise StoreError(f"{self.url} sent results that are not JSON: {content[:200]!r}") from exc
        return document

    # --- reads
    def select(self, query: str, bindings: Bindings | None = None) -> list[Row]:
        document = self._results(self._query(query, bindings, ("SELECT",), _RESULTS_JSON))
        term = self._json_term
        return [
            {name: term(value) for name, value in solution.items()}
            for solution in document.get("results", {}).get("bindings", [])
        ]

    def ask(self, query: str, bindings: Bindings | None = None) -> bool:
        document = self._results(self._query(query, bindings, ("ASK",), _RESULTS_JSON))
        answer = document.get("boolean")
        if not isinstance(answer, bool):
            raise StoreError(f"{self.url} sent an ASK result without a boolean: {document!r}")
        return answer

    def construct(self, query: str, bindings: Bindings | None = None) -> Graph:
        content = self._query(query, bindings, ("CONSTRUCT", "DESCRIBE"), "application/n-triples")
        graph = Graph()
        for triple in self._parse(content, ox.RdfFormat.N_TRIPLES):
            term = from_ox
            graph.add((term(triple.subject), term(triple.predicate), term(triple.object)))
        return graph

    def _parse(
        self, content: bytes | str, fmt: ox.RdfFormat, graph: URIRef | None = None
    ) -> Iterator[ox.Quad]:
        """Quads of RDF text (pyoxigraph's parser); triples go to ``graph`` when given."""
        target = None if graph is None else ox.NamedNode(check_iri(str(graph)))
        try:
            for quad in ox.parse(content, fmt):
                if target is not None and isinstance(quad.graph_name, ox.DefaultGraph):
                    yield ox.Quad(quad.subject, quad.predicate, quad.object, target)
                else:
                    yield quad
        except SyntaxError as exc:
            raise RdfSyntaxError(f"{fmt.name} data does not parse: {exc}") from exc

    def _user_graph(self, graph: str) -> bool:
        return not (self.virtuoso and graph.startswith(_VIRTUOSO_SYSTEM_GRAPHS))

    def graph_sizes(self) -> dict[URIRef, int]:
        """Quads per named graph (Virtuoso's own system graphs left out)."""
        sizes: dict[URIRef, int] = {}
        for row in self.select(_COUNT_BY_GRAPH):
            graph = row.get("g")
            if isinstance(graph, URIRef) and self._user_graph(str(graph)):
                sizes[graph] = int(str(row["n"]))
        return sizes

    def count(self, graph: URIRef | None = None) -> int:
        if graph is not None:
            return _count(self.select(_COUNT_GRAPH, {"g": graph}))
        total = sum(self.graph_sizes().values())
        if not self.virtuoso:  # Virtuoso's default graph is the union of all graphs, not a graph of its own
            total += _count(self.select(_COUNT_DEFAULT))
        return total

    def export(self, format: str = "nquads", graph: URIRef | None = None) -> bytes:
        info = rdf_format(format)
        if graph is None and not info.datasets:
            raise ConfigError(f"{info.name} holds one graph: name the graph to export, or use nquads/trig")
        buffer = ox.Store()
        if graph is None and self.endpoints.flavor == "oxigraph" and self.endpoints.store:
            content = self._request(
                "GET", self.endpoints.store, what="export", headers={"Accept": "application/n-quads"}
            ).content
            buffer.extend(self._parse(content, ox.RdfFormat.N_QUADS))
        else:
            rows = self.select(_ALL_QUADS, None if graph is None else {"g": graph})
            if graph is None and not self.virtuoso:
                rows += self.select(_DEFAULT_TRIPLES)
            buffer.extend(self._rows_to_quads(rows))
        prefixes = EXPORT_PREFIXES if info.ox_format in (ox.RdfFormat.TURTLE, ox.RdfFormat.TRIG) else None
        if graph is None:
            return buffer.dump(format=info.ox_format, prefixes=prefixes) or b""
        return (
            buffer.dump(format=info.ox_format, from_graph=ox.NamedNode(str(graph)), prefixes=prefixes) or b""
        )

    def _rows_to_quads(self, rows: list[Row]) -> Iterator[ox.Quad]:
        for row in rows:
            graph = row.get("g")
            if graph is not None and not self._user_graph(str(graph)):
                continue
            yield to_ox_quad(row["s"], row["p"], row["o"], graph)

    # --- writes
    def update(self, update: str, bindings: Bindings | None = None) -> None:
        text = self._prepare(_virtuoso_text(update) if self.virtuoso else update, bindings)
        self._request("POST", self.endpoints.update, what="update", data={"update": text})

    def add(self, quads: Iterable[Quad]) -> int:
        """Add quads (checked and serialized as N-Quads, then sent as by :meth:`load`)."""
        listed = list(quads)
        if listed:
            self.load(nquads(listed), "nquads")
        return len(listed)

    def load(self, data: str | bytes, format: str = "nquads", graph: URIRef | None = None) -> None:
        """Send RDF text; see the module docstring for how batches travel and what is atomic."""
        info = rdf_format(format)
        if self.virtuoso:
            try:
                text = data.decode("utf-8") if isinstance(data, bytes) else data
            except UnicodeDecodeError as exc:
                raise RdfSyntaxError(f"{info.name} data is not UTF-8: {exc}") from exc
            data = _virtuoso_text(text)
        if self.endpoints.flavor == "oxigraph" and self.endpoints.store and not (info.datasets and graph):
            if info.datasets:
                params = {}
            else:
                params = {"default": ""} if graph is None else {"graph": check_iri(str(graph))}
            self._post_store(data, info.media_type, params)
            return
        groups: dict[str | None, list[ox.Triple]] = defaultdict(list)
        size = 0
        for quad in self._parse(data, info.ox_format, graph):
            name = None if isinstance(quad.graph_name, ox.DefaultGraph) else quad.graph_name.value
            groups[name].append(quad.triple)
            size += 1
        if not size:
            return
        if self.virtuoso and None in groups:
            raise QueryError(
                "Virtuoso has no separate default graph: put the triples in a named graph",
                hint="pass graph=… (mtrr kg load --graph-name IRI)",
            )
        if self.endpoints.store and (len(groups) == 1 or size > INSERT_DATA_LIMIT):
            for name, triples in groups.items():
                self._post_graph(name, triples)
        else:
            self._insert_data(groups)

    def _post_store(self, data: str | bytes, media_type: str, params: dict[str, str]) -> None:
        assert self.endpoints.store is not None
        self._request(
            "POST",
            self.endpoints.store,
            what="load",
            syntax_error=RdfSyntaxError,
            params=params,
            content=data.encode("utf-8") if isinstance(data, str) else data,
            headers={"Content-Type": f"{media_type}; charset=utf-8"},
        )

    def _post_graph(self, name: str | None, triples: list[ox.Triple]) -> None:
        body = ox.serialize(triples, format=ox.RdfFormat.N_TRIPLES) or b""
        if name is None:
            params = {"default": ""}
        else:
            params = {"graph-uri" if self.virtuoso else "graph": check_iri(name)}
        self._post_store(body, "application/n-triples", params)

    def _insert_data(self, groups: dict[str | None, list[ox.Triple]]) -> None:
        parts = ["INSERT DATA {\n"]
        for name, triples in groups.items():
            body = (ox.serialize(triples, format=ox.RdfFormat.N_TRIPLES) or b"").decode("utf-8")
            if name is None:
                parts.append(body)
            else:
                parts.append(f"GRAPH {sparql_term(URIRef(name))} {{\n{body}}}\n")
        parts.append("}")
        self._request("POST", self.endpoints.update, what="update", data={"update": "".join(parts)})

    def clear(self, graph: URIRef | None = None) -> None:
        if graph is not None:
            # DROP takes no VALUES: the IRI goes in through the checked serializer.
            self._request(
                "POST",
                self.endpoints.update,
                what="update",
                data={"update": f"DROP SILENT GRAPH {sparql_term(graph)}"},
            )
            return
        if not self.virtuoso:
            self._request("POST", self.endpoints.update, what="update", data={"update": "DROP ALL"})
            return
        for name in self.graph_sizes():
            self.clear(name)

    def close(self) -> None:
        self._client.close()
