"""The SPARQL endpoint of ``mtrr serve`` (issue 16, items 1–3): the SPARQL 1.1 Protocol's query cases
that apply to a read-only service (written from the spec, one row per case), real clients
(SPARQLWrapper, rdflib's SPARQLStore, httpx as curl), the Graph Store read, named queries with names
as parameters, the limits, and the refusals (updates, SERVICE)."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest
from rdflib import Graph, URIRef

from mtrr_kg import vocab
from mtrr_kg.station import Station
from mtrr_kg.testing import ScriptedFleet
from mtrr_kg.transport import InProcessBus
from mtrr_kg.web.access import OperatorTokens
from mtrr_kg.web.server import WebContext, WebServer, WebSettings, create_app
from tests.conftest import EXAMPLES

D1 = "http://example.org/protocol/data1"
D2 = "http://example.org/protocol/data2"
TOKEN = "0123456789abcdef-operator"
WHERE = (EXAMPLES.parent / "queries" / "analyst" / "where-is-everyone.rq").read_text()


@dataclass
class Live:
    station: Station
    url: str
    servers: list[WebServer] = field(default_factory=list)

    def serve(self, **options: object) -> str:
        """Another server on the same station, with other endpoint options."""
        settings = WebSettings(tokens=OperatorTokens({"alice": TOKEN}))
        settings.options.update(options)
        server = WebServer(create_app(WebContext(self.station, settings)), "127.0.0.1", 0)
        server.start()
        self.servers.append(server)
        _wait(server.url)
        return server.url


def _wait(url: str) -> None:
    for _ in range(100):
        try:
            httpx.get(url + "/queries", timeout=1)
            return
        except httpx.TransportError:
            time.sleep(0.05)
    raise AssertionError(f"{url} does not answer")


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    """A station running the fig4 mission, with a few state vectors, served over HTTP."""
    bus = InProcessBus()
    fleet = ScriptedFleet(bus)
    station = Station.open(bus, data=tmp_path_factory.mktemp("live"), threaded_writer=False)
    assert station.manager.start_mission(EXAMPLES / "plan-fig4.ttl", EXAMPLES / "fleet.ttl").accepted
    bus.pump()
    for i in range(5):
        fleet.state("NTNU", lat=63.44 + i * 0.001)
        fleet.state("PORTO1", lat=63.43)
    station.manager.flush_intake()
    station.writer.flush()
    # Two small graphs for the protocol's dataset cases.
    station.graph.load('<http://example.org/a> <http://example.org/p> "1" .', "ntriples", URIRef(D1))
    station.graph.load('<http://example.org/b> <http://example.org/p> "2" .', "ntriples", URIRef(D2))
    holder = Live(station, "")
    holder.url = holder.serve()
    yield holder
    for server in holder.servers:
        server.stop()
    station.close()


# --- The SPARQL 1.1 Protocol's query cases (https://www.w3.org/TR/sparql11-protocol/ and its test
# suite, protocol/manifest.ttl), for a read-only service. Columns: name, method, URL parameters, headers,
# body, expected status, expected content type (prefix) or None, a check of the body or None.
ASK_D1 = "ASK { <http://example.org/a> ?p ?o }"
COUNT = "SELECT (COUNT(*) AS ?n) WHERE { ?s ?p ?o }"
NAMED = "SELECT DISTINCT ?g WHERE { GRAPH ?g { ?s ?p ?o } } ORDER BY ?g"
FORM = {"Content-Type": "application/x-www-form-urlencoded"}
DIRECT = {"Content-Type": "application/sparql-query"}
JSON_RESULTS = "application/sparql-results+json"


def _true(body: bytes) -> bool:
    return json.loads(body)["boolean"] is True


def _count(n: int):  # type: ignore[no-untyped-def]
    return lambda body: int(json.loads(body)["results"]["bindings"][0]["n"]["value"]) == n


def _graphs(*names: str):  # type: ignore[no-untyped-def]
    return lambda body: [b["g"]["value"] for b in json.loads(body)["results"]["bindings"]] == list(names)


PROTOCOL_CASES = [
    ("query-get", "GET", {"query": ASK_D1, "default-graph-uri": D1}, {}, None, 200, JSON_RESULTS, _true),
    (
        "query-post-form",
        "POST",
        {},
        FORM,
        {"query": ASK_D1, "default-graph-uri": D1},
        200,
        JSON_RESULTS,
        _true,
    ),
    ("query-post-direct", "POST", {"default-graph-uri": D1}, DIRECT, ASK_D1, 200, JSON_RESULTS, _true),
    (
        "query-dataset-default-graph",
        "GET",
        {"query": COUNT, "default-graph-uri": D1},
        {},
        None,
        200,
        None,
        _count(1),
    ),
    (
        "query-dataset-default-graphs-get",
        "GET",
        {"query": COUNT, "default-graph-uri": [D1, D2]},
        {},
        None,
        200,
        None,
        _count(2),
    ),
    (
        "query-dataset-default-graphs-post",
        "POST",
        {},
        FORM,
        {"query": COUNT, "default-graph-uri": [D1, D2]},
        200,
        None,
        _count(2),
    ),
    (
        "query-dataset-named-graphs-get",
        "GET",
        {"query": NAMED, "named-graph-uri": [D1, D2]},
        {},
        None,
        200,
        None,
        _graphs(D1, D2),
    ),
    (
        "query-dataset-named-graphs-post",
        "POST",
        {},
        FORM,
        {"query": NAMED, "named-graph-uri": [D2]},
        200,
        None,
        _graphs(D2),
    ),
    (
        "query-dataset-full",
        "GET",
        {
            "query": NAMED.replace("DISTINCT ?g", "DISTINCT ?g ?s"),
            "default-graph-uri": D1,
            "named-graph-uri": D2,
        },
        {},
        None,
        200,
        None,
        _graphs(D2),
    ),
    (
        # The protocol's dataset overrides FROM in the query text (§2.1.4).
        "query-multiple-dataset",
        "GET",
        {"query": f"ASK FROM <{D2}> {{ <http://example.org/a> ?p ?o }}", "default-graph-uri": D1},
        {},
        None,
        200,
        None,
        _true,
    ),
    (
        "query-content-type-select",
        "GET",
        {"query": "SELECT ?s WHERE { GRAPH ?g { ?s ?p ?o } } LIMIT 1"},
        {"Accept": "application/sparql-results+xml"},
        None,
        200,
        "application/sparql-results+xml",
        lambda body: b"<sparql" in body,
    ),
    (
        "query-content-type-ask",
        "GET",
        {"query": "ASK {}"},
        {"Accept": "application/sparql-results+json"},
        None,
        200,
        JSON_RESULTS,
        _true,
    ),
    (
        "query-content-type-describe",
        "GET",
        {"query": "DESCRIBE <http://example.org/a>", "default-graph-uri": D1},
        {"Accept": "application/n-triples"},
        None,
        200,
        "application/n-triples",
        lambda body: b"<http://example.org/a> <http://example.org/p>" in body,
    ),
    (
        "query-content-type-construct",
        "GET",
        {"query": f"CONSTRUCT {{ ?s ?p ?o }} WHERE {{ GRAPH <{D1}> {{ ?s ?p ?o }} }}"},
        {"Accept": "text/turtle"},
        None,
        200,
        "text/turtle",
        lambda body: len(Graph().parse(data=body, format="turtle")) == 1,
    ),
    ("bad-query-method", "PUT", {"query": ASK_D1}, {}, None, 405, None, None),
    ("bad-multiple-queries", "GET", {"query": [ASK_D1, ASK_D1]}, {}, None, 400, None, None),
    ("bad-query-wrong-media-type", "POST", {}, {"Content-Type": "text/plain"}, ASK_D1, 415, None, None),
    ("bad-query-missing-form-type", "POST", {}, {}, "query=ASK%20%7B%7D", 415, None, None),
    ("bad-query-missing-direct-type", "POST", {}, {}, ASK_D1, 415, None, None),
    (
        "bad-query-non-utf8",
        "POST",
        {},
        {"Content-Type": "application/sparql-query; charset=UTF-16"},
        ASK_D1.encode("utf-16"),
        415,
        None,
        None,
    ),
    ("bad-query-syntax", "GET", {"query": "ASK {"}, {}, None, 400, "text/plain", lambda b: b"syntax" in b),
    ("bad-update-get", "GET", {"update": "CLEAR ALL"}, {}, None, 405, None, None),
    ("bad-update-as-query", "POST", {}, FORM, {"query": "CLEAR ALL"}, 400, None, lambda b: b"Update" in b),
    ("bad-query-and-update", "POST", {}, FORM, {"query": ASK_D1, "update": "CLEAR ALL"}, 400, None, None),
]


@pytest.mark.parametrize(
    ("name", "method", "params", "headers", "body", "status", "media", "check"),
    PROTOCOL_CASES,
    ids=[case[0] for case in PROTOCOL_CASES],
)
def test_protocol_query_case(
    live: Live,
    name: str,
    method: str,
    params: dict[str, object],
    headers: dict[str, str],
    body: object,
    status: int,
    media: str | None,
    check: object,
) -> None:
    kwargs: dict[str, object] = {"params": params, "headers": headers, "timeout": 10}
    if isinstance(body, dict):
        kwargs["data"] = body
    elif body is not None:
        kwargs["content"] = body
    if headers == {} and isinstance(body, (str, bytes)):
        # httpx would add a type; the case is a POST without one.
        kwargs["headers"] = {"Content-Type": ""}
    response = httpx.request(method, live.url + "/sparql", **kwargs)  # type: ignore[arg-type]
    assert response.status_code == status, response.text
    if media is not None:
        assert response.headers["content-type"].startswith(media)
    if callable(check):
        assert check(response.content), response.text
    assert "Traceback" not in response.text


# --- real clients
def test_sparqlwrapper_select_ask_construct_and_a_bad_query(live: Live) -> None:
    from SPARQLWrapper import CSV, JSON, POST, TURTLE, SPARQLWrapper
    from SPARQLWrapper.SPARQLExceptions import QueryBadFormed

    client = SPARQLWrapper(live.url + "/sparql")
    client.setQuery(WHERE)
    client.setReturnFormat(JSON)
    selected = client.queryAndConvert()
    assert isinstance(selected, dict)
    rows = selected["results"]["bindings"]
    assert {r["codename"]["value"] for r in rows} == {"NTNU", "PORTO1"}
    ntnu = next(r for r in rows if r["codename"]["value"] == "NTNU")
    assert float(ntnu["latitude"]["value"]) == pytest.approx(63.444)
    client.setReturnFormat(CSV)
    client.setMethod(POST)
    csv = client.queryAndConvert()
    assert isinstance(csv, bytes) and csv.splitlines()[0].startswith(b"vehicle,codename,time")
    client.setReturnFormat(JSON)
    client.setQuery(
        "ASK { GRAPH <https://w3id.org/mtrr/graph/fleet> { ?v <https://w3id.org/mtrr#codename> 'MAROB' } }"
    )
    asked = client.queryAndConvert()
    assert isinstance(asked, dict) and asked["boolean"] is True
    client.setQuery(
        f"CONSTRUCT {{ ?v <https://w3id.org/mtrr#codename> ?c }} "
        f"WHERE {{ GRAPH <{vocab.FLEET_GRAPH}> {{ ?v <https://w3id.org/mtrr#codename> ?c }} }}"
    )
    client.setReturnFormat(TURTLE)
    graph = Graph().parse(data=client.queryAndConvert(), format="turtle")  # type: ignore[arg-type]
    assert len(graph) == 4
    client.setReturnFormat(JSON)  # a CONSTRUCT asked for JSON (format=json) comes back as JSON-LD
    as_json = client.queryAndConvert()
    assert isinstance(as_json, Graph) and len(as_json) == 4
    client.setQuery("SELECT ?x WHERE { ?x")
    client.setReturnFormat(JSON)
    with pytest.raises(QueryBadFormed, match="syntax"):
        client.queryAndConvert()


def test_rdflib_sparqlstore_reads_the_live_graph(live: Live) -> None:
    from rdflib.plugins.stores.sparqlstore import SPARQLStore

    store = SPARQLStore(live.url + "/sparql", returnFormat="json")
    graph = Graph(store=store)
    rows = list(
        graph.query(
            "SELECT ?c WHERE { GRAPH <https://w3id.org/mtrr/graph/fleet> "
            "{ ?v <https://w3id.org/mtrr#codename> ?c } } ORDER BY ?c"
        )
    )
    assert [str(r[0]) for r in rows] == ["MAROB", "NTNU", "PORTO1", "PORTO2"]  # type: ignore[index]
    xml = SPARQLStore(live.url + "/sparql")  # rdflib's default: SPARQL XML results, GET
    assert bool(Graph(store=xml).query("ASK { GRAPH ?g { ?s ?p ?o } }"))
    constructed = Graph(store=xml).query(f"CONSTRUCT {{ ?s ?p ?o }} WHERE {{ GRAPH <{D1}> {{ ?s ?p ?o }} }}")
    assert len(constructed.graph) == 1  # type: ignore[arg-type]


def test_curl_style_csv_over_a_form_post(live: Live, tmp_path: Path) -> None:
    # curl -H 'Accept: text/csv' --data-urlencode query@q.rq http://…/sparql
    response = httpx.post(
        live.url + "/sparql", data={"query": WHERE}, headers={"Accept": "text/csv"}, timeout=10
    )
    assert response.status_code == 200
    assert response.headers["content-type"] == "text/csv; charset=utf-8"
    lines = response.text.splitlines()
    assert lines[0].startswith("vehicle,codename,time,latitude") and len(lines) == 3


@pytest.mark.parametrize(
    ("accept", "expected"),
    [
        ("text/tab-separated-values", "text/tab-separated-values"),
        ("application/sparql-results+xml;q=0.5, text/csv;q=0.9", "text/csv"),
        ("text/html,application/xhtml+xml,*/*;q=0.8", JSON_RESULTS),
        ("application/json", "application/json"),
    ],
)
def test_content_negotiation(live: Live, accept: str, expected: str) -> None:
    response = httpx.get(live.url + "/sparql", params={"query": "ASK {}"}, headers={"Accept": accept})
    assert response.status_code == 200
    assert response.headers["content-type"].split(";")[0] == expected


def test_unacceptable_type_is_406_naming_what_is_offered(live: Live) -> None:
    response = httpx.get(live.url + "/sparql", params={"query": "ASK {}"}, headers={"Accept": "image/png"})
    assert response.status_code == 406 and "application/sparql-results+json" in response.text


# --- service description, CORS, graph reads
def test_service_description(live: Live) -> None:
    response = httpx.get(live.url + "/sparql", headers={"Accept": "text/turtle"})
    assert response.status_code == 200
    sd = Graph().parse(data=response.text, format="turtle")
    SD = "http://www.w3.org/ns/sparql-service-description#"
    assert (None, URIRef(SD + "endpoint"), URIRef(live.url + "/sparql")) in sd
    assert (None, URIRef(SD + "supportedLanguage"), URIRef(SD + "SPARQL11Query")) in sd
    assert (None, URIRef(SD + "supportedLanguage"), URIRef(SD + "SPARQL11Update")) not in sd
    names = set(sd.objects(None, URIRef(SD + "name")))
    assert {vocab.FLEET_GRAPH, vocab.ONTOLOGY_GRAPH, vocab.mission_graph("fig4")} <= names


def test_cors_preflight_and_headers(live: Live) -> None:
    preflight = httpx.options(
        live.url + "/sparql",
        headers={"Origin": "https://yasgui.example", "Access-Control-Request-Method": "POST"},
    )
    assert preflight.status_code == 204
    assert preflight.headers["access-control-allow-origin"] == "*"
    assert "POST" in preflight.headers["access-control-allow-methods"]
    answer = httpx.get(live.url + "/sparql", params={"query": "ASK {}"})
    assert answer.headers["access-control-allow-origin"] == "*"
    assert answer.headers["cache-control"] == "no-store"


def test_graph_store_reads(live: Live) -> None:
    fleet = httpx.get(live.url + "/sparql/graph", params={"graph": str(vocab.FLEET_GRAPH)})
    assert fleet.status_code == 200 and fleet.headers["content-type"].startswith("text/turtle")
    parsed = Graph().parse(data=fleet.text, format="turtle")
    assert len(set(parsed.objects(None, vocab.codename))) == 4
    jsonld = httpx.get(
        live.url + "/sparql/graph", params={"graph": D1}, headers={"Accept": "application/ld+json"}
    )
    assert jsonld.status_code == 200 and "http://example.org/a" in jsonld.text
    assert httpx.get(live.url + "/sparql/graph?default").status_code == 200
    missing = httpx.get(live.url + "/sparql/graph", params={"graph": "http://example.org/none"})
    assert missing.status_code == 404 and "no graph http://example.org/none" in missing.text
    assert httpx.get(live.url + "/sparql/graph").status_code == 400


# --- named queries, names as parameters
def test_named_query_takes_a_codename(live: Live) -> None:
    response = httpx.get(
        live.url + "/queries/analyst/vehicle-track", params={"vehicle": "NTNU", "format": "csv"}
    )
    assert response.status_code == 200, response.text
    lines = response.text.splitlines()
    assert lines[0] == "time,latitude,longitude,depth,vector" and len(lines) == 6
    by_iri = httpx.get(
        live.url + "/queries/analyst/vehicle-track",
        params={"vehicle": "https://example.org/trondheim/fleet/NTNU", "format": "csv"},
    )
    assert by_iri.text == response.text
    lower = httpx.get(
        live.url + "/queries/analyst/vehicle-track", params={"vehicle": "ntnu", "format": "csv"}
    )
    assert lower.text == response.text


def test_named_query_errors_name_candidates(live: Live) -> None:
    unknown = httpx.get(live.url + "/queries/analyst/vehicle-track", params={"vehicle": "NTNX"})
    assert unknown.status_code == 400
    assert "no vehicle named 'NTNX'" in unknown.text and "did you mean NTNU" in unknown.text
    assert httpx.get(live.url + "/queries/analyst/nope").status_code == 404
    bad = httpx.get(live.url + "/queries/analyst/vehicle-track", params={"vehicle": "NTNU", "colour": "red"})
    assert bad.status_code == 400 and "has no parameter 'colour'" in bad.text
    missing = httpx.get(live.url + "/queries/analyst/vehicle-track")
    assert missing.status_code == 400 and "needs parameter(s) vehicle" in missing.text
    update = httpx.get(live.url + "/queries/store/remove-values")
    assert update.status_code == 403


def test_query_list(live: Live) -> None:
    listed = httpx.get(live.url + "/queries").json()
    track = next(q for q in listed if q["name"] == "analyst/vehicle-track")
    assert track["params"][0] == {
        "name": "vehicle",
        "type": "vehicle",
        "optional": False,
        "description": "The vehicle: its codename (NTNU) or IRI",
    }
    assert not any(q["form"] == "UPDATE" for q in listed)


# --- limits and refusals
def test_too_many_rows_is_refused_with_the_limit_named(live: Live) -> None:
    url = live.serve(sparql_max_rows=3)
    response = httpx.get(url + "/sparql", params={"query": "SELECT * WHERE { GRAPH ?g { ?s ?p ?o } }"})
    assert response.status_code == 400
    assert "more than 3 rows" in response.text and "--sparql-max-rows" in response.text
    assert httpx.get(
        url + "/sparql", params={"query": "SELECT * { GRAPH ?g { ?s ?p ?o } } LIMIT 3"}
    ).is_success


def test_a_long_query_is_stopped_at_the_timeout(live: Live) -> None:
    url = live.serve(sparql_timeout=0.3)
    heavy = "SELECT * WHERE { GRAPH ?g { ?a ?b ?c . ?d ?e ?f . ?h ?i ?j } }"
    t0 = time.monotonic()
    response = httpx.get(url + "/sparql", params={"query": heavy}, timeout=30)
    assert response.status_code == 503 and "limit of 0.3 s" in response.text
    assert time.monotonic() - t0 < 5


@pytest.mark.long
def test_a_running_query_does_not_block_other_requests(live: Live) -> None:
    url = live.serve(sparql_timeout=3)
    heavy = "SELECT (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?a ?b ?c . ?d ?e ?f . ?h ?i ?j } }"
    worker = threading.Thread(target=lambda: httpx.get(url + "/sparql", params={"query": heavy}, timeout=30))
    worker.start()
    time.sleep(0.2)
    t0 = time.monotonic()
    quick = httpx.get(url + "/sparql", params={"query": WHERE}, timeout=10)
    elapsed = time.monotonic() - t0
    worker.join()
    assert quick.status_code == 200 and elapsed < 1.0


def test_service_is_refused_and_no_connection_is_made(live: Live) -> None:
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(1)
        listener.settimeout(0.5)
        port = listener.getsockname()[1]
        query = f"SELECT * WHERE {{ SERVICE <http://127.0.0.1:{port}/sparql> {{ ?s ?p ?o }} }}"
        response = httpx.get(live.url + "/sparql", params={"query": query})
        assert response.status_code == 400 and "SERVICE is not allowed" in response.text
        with pytest.raises(TimeoutError):
            listener.accept()
    # A SERVICE inside a literal or a comment is no SERVICE.
    harmless = "SELECT ?x WHERE { BIND ('SERVICE <http://x/>' AS ?x) } # SERVICE"
    assert httpx.get(live.url + "/sparql", params={"query": harmless}).status_code == 200


def test_updates_are_refused_unless_enabled_and_then_need_an_operator_token(live: Live) -> None:
    update = f"INSERT DATA {{ GRAPH <{D1}> {{ <http://example.org/c> <http://example.org/p> '3' }} }}"
    refused = httpx.post(live.url + "/sparql", data={"update": update})
    assert refused.status_code == 403 and "--sparql-update" in refused.text
    url = live.serve(sparql_update=True)
    anonymous = httpx.post(url + "/sparql", data={"update": update})
    assert anonymous.status_code == 401 and anonymous.headers["www-authenticate"] == "Bearer"
    wrong = httpx.post(url + "/sparql", data={"update": update}, headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 401
    assert live.station.graph.count(URIRef(D1)) == 1
    applied = httpx.post(
        url + "/sparql",
        content=update,
        headers={"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/sparql-update"},
    )
    assert applied.status_code == 204
    assert live.station.graph.count(URIRef(D1)) == 2
    load = httpx.post(
        url + "/sparql",
        data={"update": "LOAD <http://127.0.0.1:1/x>"},
        headers={"Authorization": f"Bearer {TOKEN}"},
    )
    assert load.status_code == 400 and "LOAD is not allowed" in load.text
    sd = httpx.get(url + "/sparql", headers={"Accept": "application/n-triples"}).text
    assert "SPARQL11Update" in sd


@pytest.mark.parametrize(
    ("form", "return_format", "method"),
    [
        ("SELECT", "xml", "GET"),
        ("SELECT", "tsv", "POST"),
        ("SELECT", "csv", "GET"),
        ("CONSTRUCT", "rdf+xml", "GET"),
        ("CONSTRUCT", "json-ld", "POST"),
        ("CONSTRUCT", "n3", "GET"),
        ("ASK", "xml", "POST"),
    ],
)
def test_sparqlwrapper_return_formats(live: Live, form: str, return_format: str, method: str) -> None:
    """Every return format SPARQLWrapper offers for a query form comes back in that format (it sends
    both an Accept header and format=NAME)."""
    from SPARQLWrapper import SPARQLWrapper

    texts = {
        "SELECT": f"SELECT ?s ?o WHERE {{ GRAPH <{D1}> {{ ?s ?p ?o }} }}",
        "CONSTRUCT": f"CONSTRUCT {{ ?s ?p ?o }} WHERE {{ GRAPH <{D1}> {{ ?s ?p ?o }} }}",
        "ASK": f"ASK {{ GRAPH <{D1}> {{ ?s ?p ?o }} }}",
    }
    client = SPARQLWrapper(live.url + "/sparql")
    client.setQuery(texts[form])
    client.setReturnFormat(return_format)
    client.setMethod(method)
    result = client.query()
    body = result.response.read()
    assert result.response.status == 200
    if form == "CONSTRUCT":
        kind = {"rdf+xml": "xml", "json-ld": "json-ld", "n3": "turtle"}[return_format]
        graph = Graph().parse(data=body, format=kind)
        assert (URIRef("http://example.org/a"), URIRef("http://example.org/p"), None) in graph
    elif form == "ASK":
        assert b"<boolean>true</boolean>" in body
    else:
        assert b"http://example.org/a" in body
