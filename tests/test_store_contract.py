"""One contract for every graph back end: memory, oxigraph on disk, a real ``oxigraph serve``, a real
Virtuoso. The same cases run on each; real-server cases are marked ``real``."""

from __future__ import annotations

import contextlib
import datetime as dt
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path

import pyoxigraph as ox
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rdflib import BNode, Graph, Literal, URIRef
from rdflib.namespace import XSD

from mtrr_kg.errors import ConfigError, QueryError, RdfSyntaxError, StoreError, StoreUnavailable
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.graph import open_graph_store, parse_graph_url
from mtrr_kg.store.oxigraph import OxigraphStore
from mtrr_kg.store.terms import from_ox
from tests.conftest import free_port
from tests.servers import Server, oxigraph_server, virtuoso_server

__all__ = ["oxigraph_server", "virtuoso_server"]  # session fixtures, re-exported for pytest

EX = "https://example.org/t/"
G1 = URIRef("https://w3id.org/mtrr/graph/test-1")
G2 = URIRef("https://w3id.org/mtrr/graph/test-2")
P = URIRef(EX + "p")
Q = URIRef(EX + "q")
A = URIRef(EX + "a")
B = URIRef(EX + "b")

BACKENDS = [
    "memory",
    "oxigraph",
    pytest.param("oxigraph-server", marks=pytest.mark.real),
    pytest.param("virtuoso", marks=pytest.mark.real),
]


@pytest.fixture(params=BACKENDS)
def store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[GraphStore]:
    kind = request.param
    if kind == "memory":
        opened = open_graph_store("memory:")
    elif kind == "oxigraph":
        opened = open_graph_store(f"oxigraph:{tmp_path / 'graph'}")
    else:
        server: Server = request.getfixturevalue(
            "oxigraph_server" if kind == "oxigraph-server" else "virtuoso_server"
        )
        opened = open_graph_store(server.url)
        opened.clear()
    assert opened.count() == 0
    try:
        yield opened
    finally:
        if not opened.embedded:
            opened.clear()
        opened.close()


def _objects(store: GraphStore, graph: URIRef = G1, subject: URIRef = A) -> list[object]:
    rows = store.select("SELECT ?o WHERE { GRAPH ?g { ?s ?p ?o } }", {"g": graph, "s": subject})
    return [row["o"] for row in rows]


# --- writes and counts
def test_add_counts_and_select(store: GraphStore) -> None:
    assert store.add([(A, P, Literal("one"), G1), (A, Q, B, G1), (B, P, Literal(2), G2)]) == 3
    assert store.count() == 3
    assert store.count(G1) == 2
    assert store.count(G2) == 1
    assert store.count(URIRef("https://w3id.org/mtrr/graph/absent")) == 0
    rows = store.select("SELECT ?s ?o WHERE { GRAPH ?g { ?s ?p ?o } }", {"g": G2})
    assert rows == [{"s": B, "o": Literal(2)}]


def test_add_nothing_is_a_no_op(store: GraphStore) -> None:
    assert store.add([]) == 0
    assert store.count() == 0


def test_load_nquads_and_turtle(store: GraphStore) -> None:
    store.load(f'<{A}> <{P}> "x" <{G1}> .\n<{B}> <{P}> "y" <{G2}> .\n')
    store.load(f"@prefix ex: <{EX}> . ex:b ex:q ex:a , ex:b .", format="turtle", graph=G1)
    assert store.count(G1) == 3
    assert store.count(G2) == 1
    assert set(_objects(store, G1, B)) == {A, B}


def test_load_bad_data_raises_and_stores_nothing(store: GraphStore) -> None:
    store.add([(A, P, Literal("kept"), G1)])
    with pytest.raises(RdfSyntaxError):
        store.load(f'<{A}> <{P}> "x" <{G1}> .\nthis is not n-quads\n')
    assert store.count() == 1


def test_load_bytes_that_are_not_utf8_is_a_syntax_error(store: GraphStore) -> None:
    with pytest.raises(RdfSyntaxError):
        store.load(f'<{A}> <{P}> "caf'.encode() + b"\xe9" + f'" <{G1}> .\n'.encode())
    assert store.count() == 0


def test_unknown_format_is_a_config_error(store: GraphStore) -> None:
    with pytest.raises(ConfigError, match="unknown RDF format 'yaml'"):
        store.load("", format="yaml")


@pytest.mark.long
def test_many_quads_over_several_graphs(store: GraphStore) -> None:
    quads = [(URIRef(f"{EX}s{i}"), P, Literal(i), G1 if i % 2 else G2) for i in range(25_000)]
    assert store.add(quads) == 25_000
    assert store.count(G1) == 12_500
    assert store.count(G2) == 12_500
    rows = store.select("SELECT ?o WHERE { GRAPH ?g { ?s ?p ?o } }", {"g": G1, "s": URIRef(f"{EX}s4999")})
    assert rows == [{"o": Literal(4999)}]


# --- reads
def test_select_unbound_variables_are_absent(store: GraphStore) -> None:
    store.add([(A, P, Literal("x"), G1), (B, P, Literal("y"), G1), (A, Q, Literal("only a"), G1)])
    rows = store.select(
        "SELECT ?s ?q WHERE { GRAPH ?g { ?s ?p ?o OPTIONAL { ?s ?qp ?q } } } ORDER BY ?s",
        {"g": G1, "p": P, "qp": Q},
    )
    assert rows == [{"s": A, "q": Literal("only a")}, {"s": B}]


def test_bound_variable_is_projected(store: GraphStore) -> None:
    store.add([(A, P, Literal("x"), G1)])
    assert store.select("SELECT * WHERE { GRAPH ?g { ?s ?p ?o } }", {"g": G1}) == [
        {"g": G1, "s": A, "p": P, "o": Literal("x")}
    ]


def test_ask(store: GraphStore) -> None:
    store.add([(A, P, Literal("x"), G1)])
    assert store.ask("ASK { GRAPH ?g { ?s ?p ?o } }", {"g": G1, "o": Literal("x")}) is True
    assert store.ask("ASK { GRAPH ?g { ?s ?p ?o } }", {"g": G1, "o": Literal("y")}) is False
    assert store.ask("ASK WHERE { GRAPH ?g { ?s ?p ?o } }", {"g": G2}) is False


def test_construct(store: GraphStore) -> None:
    store.add([(A, P, Literal("x"), G1), (B, P, Literal("y"), G2)])
    graph = store.construct("CONSTRUCT { ?s ?p ?o } WHERE { GRAPH ?g { ?s ?p ?o } }", {"g": G1})
    assert isinstance(graph, Graph)
    assert set(graph) == {(A, P, Literal("x"))}


def test_filter_sees_bound_value(store: GraphStore) -> None:
    store.add([(URIRef(f"{EX}s{i}"), P, Literal(float(i)), G1) for i in range(10)])
    rows = store.select(
        "SELECT ?s WHERE { GRAPH ?g { ?s ?p ?v } FILTER(?v > ?threshold) }",
        {"g": G1, "threshold": Literal(6.5)},
    )
    assert {row["s"] for row in rows} == {URIRef(f"{EX}s7"), URIRef(f"{EX}s8"), URIRef(f"{EX}s9")}


def test_wrong_form_on_read_path_is_refused(store: GraphStore) -> None:
    store.add([(A, P, Literal("x"), G1)])
    with pytest.raises(QueryError, match="expected a SELECT query, got ASK"):
        store.select("ASK { ?s ?p ?o }")
    for text in (
        f"DROP GRAPH <{G1}>",
        "SELECT * WHERE { ?s ?p ?o } ; DROP ALL",
        "# SELECT\nCLEAR ALL",
        f"INSERT DATA {{ GRAPH <{G1}> {{ <{A}> <{P}> 1 }} }}",
    ):
        with pytest.raises(QueryError, match="got an update"):
            store.select(text)
        with pytest.raises(QueryError):
            store.ask(text)
    assert store.count() == 1


def test_bad_query_carries_the_engines_message(store: GraphStore) -> None:
    with pytest.raises(QueryError) as caught:
        store.select("SELECT ?x WHERE { ?x ?p }")
    assert len(str(caught.value)) > 20
    with pytest.raises(QueryError):
        store.update("INSERT DATA { <a:b> <a:c> ")


# --- updates and clearing
def test_update_with_bindings(store: GraphStore) -> None:
    store.add([(A, P, Literal("old"), G1), (B, P, Literal("other"), G1)])
    store.update(
        "DELETE { GRAPH ?g { ?s ?p ?o } } INSERT { GRAPH ?g { ?s ?p ?new } } WHERE { GRAPH ?g { ?s ?p ?o } }",
        {"g": G1, "s": A, "p": P, "new": Literal("new")},
    )
    assert _objects(store, G1, A) == [Literal("new")]
    assert _objects(store, G1, B) == [Literal("other")]


def test_update_without_bindings(store: GraphStore) -> None:
    store.update(f'INSERT DATA {{ GRAPH <{G1}> {{ <{A}> <{P}> "x" }} }}')
    assert store.count(G1) == 1


def test_insert_data_cannot_take_bindings(store: GraphStore) -> None:
    with pytest.raises(QueryError, match="no WHERE clause"):
        store.update(f'INSERT DATA {{ GRAPH <{G1}> {{ ?s <{P}> "x" }} }}', {"s": A})
    assert store.count() == 0


def test_clear_one_graph_then_all(store: GraphStore) -> None:
    store.add([(A, P, Literal("x"), G1), (B, P, Literal("y"), G2)])
    store.clear(G1)
    assert store.count(G1) == 0
    assert store.count(G2) == 1
    store.clear(URIRef("https://w3id.org/mtrr/graph/never-existed"))
    store.clear()
    assert store.count() == 0


# --- export
def test_export_dataset_and_one_graph(store: GraphStore) -> None:
    store.add([(A, P, Literal("x"), G1), (B, P, Literal("y", lang="fr"), G2)])
    exported = ox.parse(store.export("nquads"), ox.RdfFormat.N_QUADS)
    assert {
        (from_ox(q.subject), from_ox(q.predicate), from_ox(q.object), from_ox(q.graph_name)) for q in exported
    } == {
        (A, P, Literal("x"), G1),
        (B, P, Literal("y", lang="fr"), G2),
    }
    graph = Graph().parse(data=store.export("ttl", graph=G2), format="turtle")
    assert set(graph) == {(B, P, Literal("y", lang="fr"))}
    jsonld = store.export("jsonld", graph=G1)
    assert b"https://example.org/t/a" in jsonld
    with pytest.raises(ConfigError, match="name the graph"):
        store.export("turtle")


# --- terms: round trips and bound parameters
LITERALS = [
    Literal('she said "hi"'),
    Literal("line one\nline two\r\nthree\ttab"),
    Literal("back\\slash \\n not a newline"),
    Literal("unicode: Ålesund 海 🐟"),
    Literal("bonjour", lang="fr"),
    Literal("hello", lang="en-GB"),
    Literal(42),
    Literal(-7),
    Literal(True),
    Literal("2026-03-01", datatype=XSD.date),
    Literal("custom value", datatype=URIRef(EX + "myType")),
    Literal('"}; DROP ALL; #'),
    Literal("> } ;"),
]


@pytest.mark.parametrize("literal", LITERALS, ids=[repr(str(lit))[:30] for lit in LITERALS])
def test_literal_round_trip_and_binding(store: GraphStore, literal: Literal) -> None:
    store.add([(A, P, literal, G1), (B, P, Literal("decoy"), G1)])
    assert _objects(store, G1, A) == [literal]
    rows = store.select("SELECT ?s WHERE { GRAPH ?g { ?s ?p ?o } }", {"g": G1, "o": literal})
    assert rows == [{"s": A}]
    assert store.count() == 2


def test_double_precision_round_trip(store: GraphStore) -> None:
    latitude = Literal(63.4417123456)
    longitude = Literal(10.4037654321)
    store.add([(A, P, latitude, G1)])
    store.load(f'<{B}> <{P}> "{longitude}"^^<{XSD.double}> <{G1}> .\n')
    (lat,) = _objects(store, G1, A)
    (lon,) = _objects(store, G1, B)
    assert isinstance(lat, Literal) and isinstance(lon, Literal)
    # Virtuoso stores doubles as decimals of the same value (it prints doubles with 6 digits).
    expected = XSD.double if getattr(store, "keeps_double_datatype", True) else XSD.decimal
    assert lat.datatype == expected and lon.datatype == expected
    assert float(lat) == 63.4417123456
    assert float(lon) == 10.4037654321
    rows = store.select(
        "SELECT ?s WHERE { GRAPH ?g { ?s ?p ?v } FILTER(?v > ?t) }", {"g": G1, "t": Literal(63.44171)}
    )
    assert rows == [{"s": A}]


def test_double_written_by_an_update_keeps_its_precision(store: GraphStore) -> None:
    store.update(
        "PREFIX xsd: <http://www.w3.org/2001/XMLSchema#> "
        f'INSERT DATA {{ GRAPH <{G1}> {{ <{A}> <{P}> "63.4417123456"^^xsd:double }} }}'
    )
    (value,) = _objects(store, G1, A)
    assert isinstance(value, Literal)
    assert value.datatype == (XSD.double if getattr(store, "keeps_double_datatype", True) else XSD.decimal)
    assert float(value) == 63.4417123456


def test_decimal_round_trip(store: GraphStore) -> None:
    latitude = Literal(Decimal("63.4417123456"))
    store.add([(A, P, latitude, G1)])
    store.load(f'<{B}> <{P}> "-10.4037654321"^^<{XSD.decimal}> <{G1}> .\n')
    assert _objects(store, G1, A) == [latitude]
    assert _objects(store, G1, B) == [Literal(Decimal("-10.4037654321"))]
    assert store.select("SELECT ?s WHERE { GRAPH ?g { ?s ?p ?o } }", {"g": G1, "o": latitude}) == [{"s": A}]


def test_datetime_round_trip(store: GraphStore) -> None:
    when = dt.datetime(2026, 3, 1, 12, 30, 15, 250000, tzinfo=dt.UTC)
    store.add([(A, P, Literal(when), G1)])
    (value,) = _objects(store, G1, A)
    assert isinstance(value, Literal) and value.datatype == XSD.dateTime
    assert value.toPython() == when
    rows = store.select(
        "SELECT ?s WHERE { GRAPH ?g { ?s ?p ?t } FILTER(?t >= ?start && ?t < ?end) }",
        {
            "g": G1,
            "start": Literal(when - dt.timedelta(seconds=1)),
            "end": Literal(when + dt.timedelta(seconds=1)),
        },
    )
    assert rows == [{"s": A}]


def test_injection_through_a_literal_binding_changes_nothing(store: GraphStore) -> None:
    store.add([(A, P, Literal("x"), G1), (B, P, Literal("y"), G2)])
    hostile = Literal('"}; DROP ALL; #')
    assert store.select("SELECT ?s WHERE { GRAPH ?g { ?s ?p ?o } }", {"o": hostile}) == []
    store.update("DELETE { GRAPH ?g { ?s ?p ?o } } WHERE { GRAPH ?g { ?s ?p ?o } }", {"o": hostile})
    hostile_long = Literal('""" } } ; DROP ALL ; INSERT DATA { <a:b> <a:c> 1 } #')
    store.update("DELETE { GRAPH ?g { ?s ?p ?o } } WHERE { GRAPH ?g { ?s ?p ?o } }", {"o": hostile_long})
    assert store.count() == 2


@pytest.mark.parametrize(
    "iri",
    [
        f"{EX}x> }} ; DROP ALL ; #",
        f"{EX}with space",
        f'{EX}quote"',
        f"{EX}brace{{",
        "relative/iri",
        "",
    ],
)
def test_hostile_iri_binding_is_refused(store: GraphStore, iri: str) -> None:
    store.add([(A, P, Literal("x"), G1)])
    with pytest.raises(QueryError):
        store.select("SELECT ?o WHERE { GRAPH ?g { ?s ?p ?o } }", {"s": URIRef(iri)})
    with pytest.raises(QueryError):
        store.update("DELETE { GRAPH ?g { ?s ?p ?o } } WHERE { GRAPH ?g { ?s ?p ?o } }", {"s": URIRef(iri)})
    assert store.count() == 1


def test_bad_bindings_are_refused(store: GraphStore) -> None:
    with pytest.raises(QueryError, match="only IRIs and literals"):
        store.select("SELECT ?o WHERE { ?s ?p ?o }", {"s": BNode()})
    with pytest.raises(QueryError, match="not a valid parameter name"):
        store.select("SELECT ?o WHERE { ?s ?p ?o }", {"s) } DROP ALL #": A})
    hostile_type = Literal("x", datatype=URIRef(EX + "t> } ; DROP ALL #"))
    with pytest.raises(QueryError, match="not a valid absolute IRI"):
        store.select("SELECT ?s WHERE { ?s ?p ?o }", {"o": hostile_type})


# --- URLs and failures
@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("", "empty"),
        ("nonsense", "no scheme"),
        ("http://127.0.0.1:7878", "unknown scheme 'http'"),
        ("postgres://x", "unknown scheme 'postgres'"),
        ("oxigraph:", "needs a folder"),
        ("memory:extra", "takes nothing"),
        ("fuseki+http://127.0.0.1:3030", "needs the dataset"),
        ("oxigraph+http://127.0.0.1:port", "port is not a number"),
        ("virtuoso+http://127.0.0.1:8890?timeout=soon", "timeout must be a number"),
        ("sparql+http://127.0.0.1/q?update=ftp://x", "update= must be an http"),
        ("sparql+http://127.0.0.1/q?colour=blue", "unknown parameter"),
    ],
)
def test_bad_urls_name_the_url(url: str, message: str) -> None:
    with pytest.raises(ConfigError) as caught:
        open_graph_store(url)
    assert message in str(caught.value)
    assert repr(url) in str(caught.value)


def test_url_schemes_map_to_endpoints() -> None:
    fuseki = parse_graph_url("fuseki+https://db.example:3030/mtrr/")
    assert not isinstance(fuseki, Path) and fuseki is not None
    assert (fuseki.query, fuseki.update, fuseki.store) == (
        "https://db.example:3030/mtrr/query",
        "https://db.example:3030/mtrr/update",
        "https://db.example:3030/mtrr/data",
    )
    virtuoso = parse_graph_url("virtuoso+http://127.0.0.1:8890?timeout=2.5")
    assert not isinstance(virtuoso, Path) and virtuoso is not None
    assert virtuoso.store == "http://127.0.0.1:8890/sparql-graph-crud"
    assert virtuoso.timeout == 2.5
    graphdb = parse_graph_url("graphdb+http://127.0.0.1:7200/repositories/mtrr")
    assert not isinstance(graphdb, Path) and graphdb is not None
    assert graphdb.update == "http://127.0.0.1:7200/repositories/mtrr/statements"
    generic = parse_graph_url("sparql+http://127.0.0.1:9/sparql?update=http://127.0.0.1:9/up")
    assert not isinstance(generic, Path) and generic is not None
    assert (generic.query, generic.update, generic.store) == (
        "http://127.0.0.1:9/sparql",
        "http://127.0.0.1:9/up",
        None,
    )
    assert parse_graph_url("memory:") is None
    assert parse_graph_url("oxigraph:/tmp/g") == Path("/tmp/g")


@pytest.mark.parametrize("scheme", ["oxigraph+http", "virtuoso+http", "fuseki+http", "sparql+http"])
def test_unreachable_server_is_store_unavailable(scheme: str) -> None:
    port = free_port()  # nothing listens there
    url = f"{scheme}://127.0.0.1:{port}/ds?timeout=2"
    with open_graph_store(url) as store:
        with pytest.raises(StoreUnavailable, match="cannot reach"):
            store.select("SELECT * WHERE { ?s ?p ?o }")
        with pytest.raises(StoreUnavailable):
            store.add([(A, P, Literal("x"), G1)])
        with pytest.raises(StoreUnavailable):
            store.update("CLEAR ALL")


# --- embedded specifics
def test_embedded_store_persists_after_close(tmp_path: Path) -> None:
    url = f"oxigraph:{tmp_path / 'graph'}"
    with open_graph_store(url) as store:
        store.add([(A, P, Literal(63.4417123456), G1)])
        store.flush()
    with open_graph_store(url) as store:
        assert store.count(G1) == 1
        assert _objects(store, G1, A) == [Literal(63.4417123456)]


def test_embedded_folder_held_open_is_unavailable(tmp_path: Path) -> None:
    first = OxigraphStore(tmp_path / "graph")
    try:
        with pytest.raises(StoreUnavailable, match="cannot open the graph store folder") as caught:
            OxigraphStore(tmp_path / "graph")
        assert "another process holds it open" in str(caught.value)
    finally:
        first.close()


def test_embedded_store_creates_missing_parent_folders(tmp_path: Path) -> None:
    with open_graph_store(f"oxigraph:{tmp_path / 'data' / 'deeper' / 'graph'}") as store:
        store.add([(A, P, Literal("x"), G1)])
    assert (tmp_path / "data" / "deeper" / "graph").is_dir()


def test_embedded_folder_that_cannot_be_made_is_unavailable(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(StoreUnavailable, match="cannot open the graph store folder"):
        open_graph_store(f"oxigraph:{blocker / 'graph'}")


def test_closed_store_refuses_use() -> None:
    store = open_graph_store("memory:")
    store.close()
    with pytest.raises(Exception, match="closed"):
        store.count()


def test_a_server_that_never_answers_times_out_as_unavailable() -> None:
    import socket

    with socket.socket() as listener:  # accepts connections (kernel backlog) but never replies
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        port = listener.getsockname()[1]
        url = f"oxigraph+http://127.0.0.1:{port}?timeout=0.5"
        with (
            open_graph_store(url) as store,
            pytest.raises(StoreUnavailable, match=r"no answer to query within 0\.5 s"),
        ):
            store.ask("ASK {}")


# --- HTTP outcomes mapped at the boundary (no network: httpx.MockTransport)
def _mock_store(flavor: str, status: int, body: str, content_type: str = "text/plain") -> GraphStore:
    import httpx

    from mtrr_kg.store.remote import RemoteStore

    def handler(request: httpx.Request) -> httpx.Response:
        return httpx.Response(status, text=body, headers={"Content-Type": content_type})

    url = f"{flavor}+http://127.0.0.1:9"
    endpoints = parse_graph_url(url)
    assert endpoints is not None and not isinstance(endpoints, Path)
    return RemoteStore(url, endpoints, transport=httpx.MockTransport(handler))


@pytest.mark.parametrize(
    ("flavor", "status", "body", "error", "message"),
    [
        (
            "oxigraph",
            400,
            "error at 1:5: expected WHERE",
            QueryError,
            "oxigraph refused the query: error at 1:5",
        ),
        ("virtuoso", 500, "Virtuoso 37000 Error SP030: syntax error", QueryError, "SP030"),
        ("virtuoso", 401, "Unauthorized", StoreError, 'GRANT SPARQL_UPDATE TO "SPARQL"'),
        ("oxigraph", 503, "busy", StoreUnavailable, "unavailable (HTTP 503)"),
        ("oxigraph", 500, "disk full", StoreError, "failed the query (HTTP 500): disk full"),
        ("oxigraph", 200, "<html>not json</html>", StoreError, "not JSON"),
    ],
)
def test_http_outcomes_are_mapped(
    flavor: str, status: int, body: str, error: type[Exception], message: str
) -> None:
    with _mock_store(flavor, status, body) as store, pytest.raises(error) as caught:
        store.select("SELECT * WHERE { ?s ?p ?o }")
    assert message in str(caught.value)


def test_ask_without_a_boolean_is_a_store_error() -> None:
    store = _mock_store("oxigraph", 200, '{"head": {}}', "application/sparql-results+json")
    with store, pytest.raises(StoreError, match="without a boolean"):
        store.ask("ASK {}")


# --- any value, bound, stays a value (property tests on the embedded engine)
_TEXT = st.text(alphabet=st.characters(exclude_categories=["Cs"]), max_size=40)


@settings(max_examples=150, deadline=None)
@given(value=_TEXT)
def test_any_literal_binds_as_one_value(value: str) -> None:
    with open_graph_store("memory:") as store:
        store.add([(A, P, Literal(value), G1), (B, P, Literal(value + "-other"), G1)])
        rows = store.select("SELECT ?s WHERE { GRAPH ?g { ?s ?p ?o } }", {"g": G1, "o": Literal(value)})
        assert rows == [{"s": A}]
        store.update(
            "DELETE { GRAPH ?g { ?s ?p ?o } } WHERE { GRAPH ?g { ?s ?p ?o } }", {"o": Literal(value)}
        )
        assert _objects(store, G1, B) == [Literal(value + "-other")]
        assert store.count() == 1


@settings(max_examples=150, deadline=None)
@given(suffix=_TEXT)
def test_any_iri_binds_harmlessly_or_is_refused(suffix: str) -> None:
    with open_graph_store("memory:") as store:
        store.add([(A, P, Literal("x"), G1)])
        try:
            rows = store.select("SELECT ?o WHERE { GRAPH ?g { ?s ?p ?o } }", {"s": URIRef(EX + suffix)})
        except QueryError:
            rows = None
        assert rows in (None, [], [{"o": Literal("x")}])
        if rows:
            assert suffix == "a"
        with contextlib.suppress(QueryError):
            store.update(
                "DELETE { GRAPH ?g { ?s ?p ?o } } WHERE { GRAPH ?g { ?s ?p ?o } }", {"s": URIRef(EX + suffix)}
            )
        assert store.count() == (0 if suffix == "a" else 1)


def test_an_embedded_store_closed_after_a_bound_query_can_be_reopened_in_the_same_process(
    tmp_path: Path,
) -> None:
    # A bound count (the binder parses the text with rdflib, whose caught parse errors leave frames in
    # reference cycles) used to keep the folder locked after close() until the next garbage collection.
    from rdflib import URIRef

    from mtrr_kg.store.graph import open_graph_store

    url = f"oxigraph:{tmp_path / 'graph'}"
    store = open_graph_store(url)
    assert store.count(URIRef("https://w3id.org/mtrr/graph/fleet")) == 0
    store.close()
    open_graph_store(url).close()  # StoreUnavailable ("lock hold by current process") before the fix
