"""Named queries: the header format, loading by name, binding by declared type, the read-only
guard, and the analyst library run on a small mission (on memory and on the real servers)."""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path

import pyoxigraph as ox
import pytest
from rdflib import Graph, Literal, URIRef
from rdflib.namespace import XSD

from mtrr_kg import vocab
from mtrr_kg.errors import QueryError
from mtrr_kg.model import EventReport, StateVector
from mtrr_kg.queries import (
    NamedQuery,
    list_queries,
    load_query,
    parse_query,
    run_query,
    run_select,
    run_update,
)
from mtrr_kg.store import rdfmap
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.graph import open_graph_store
from tests.conftest import EXAMPLES
from tests.servers import Server, oxigraph_server, virtuoso_server

__all__ = ["oxigraph_server", "virtuoso_server"]

HEADER = """\
# title: Things of a kind
# description: Every thing of a kind,
#   described over two lines.
# param: kind iri The kind
# param: limit integer? At most this many
PREFIX ex: <https://example.org/>
SELECT ?thing WHERE { ?thing a ?kind FILTER(!BOUND(?limit) || ?limit > 0) }
"""


# --- the header
def test_header_is_parsed() -> None:
    query = parse_query(HEADER, "test/things")
    assert query.title == "Things of a kind"
    assert query.description == "Every thing of a kind, described over two lines."
    assert [(p.name, p.type, p.optional) for p in query.params] == [
        ("kind", "iri", False),
        ("limit", "integer", True),
    ]
    assert query.params[0].description == "The kind"
    assert not query.is_update
    assert query.form == "SELECT"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("SELECT * { ?s ?p ?o }", "needs '# title:' and '# description:'"),
        ("# title: T\nSELECT * { ?s ?p ?o }", "needs '# title:' and '# description:'"),
        ("# title: T\n# description: D\n# param: x colour An x\nSELECT ?x {}", "unknown type 'colour'"),
        ("# title: T\n# description: D\n# param: 9x iri An x\nSELECT ?x {}", "bad '# param: 9x iri An x'"),
        ("# title: T\n# description: D\n# param: y iri A y\nSELECT ?x { ?x ?p ?o }", "never uses ?y"),
        ("# title: T\n# description: D\n# param: x iri\n# param: x iri\nSELECT ?x {}", "twice"),
        ("# title: T\n# description: D\nDELETE WHERE { ?s ?p ?o }", "is a SPARQL Update"),
        ("# title: T\n# description: D\n# kind: update\nSELECT * {}", "declared '# kind: update'"),
        ("# title: T\n# description: D\n# kind: maybe\nSELECT * {}", "kind must be"),
    ],
)
def test_bad_headers_name_the_query(text: str, message: str) -> None:
    with pytest.raises(QueryError, match="'test/bad'") as caught:
        parse_query(text, "test/bad")
    assert message in str(caught.value)


def test_a_parameter_mentioned_only_in_a_comment_is_unused() -> None:
    text = "# title: T\n# description: D\n# param: x iri An x\n# uses ?x\nSELECT ?s { ?s ?p ?o }"
    with pytest.raises(QueryError, match="never uses"):
        parse_query(text, "test/bad")


def test_file_without_header_is_accepted_when_not_required() -> None:
    query = parse_query("SELECT * { ?s ?p ?o }", "my.rq", require_header=False)
    assert query.title == "my.rq"
    assert query.params == ()


# --- loading by name
def test_load_query_by_name_is_cached() -> None:
    first = load_query("analyst/where-is-everyone")
    assert first is load_query("analyst/where-is-everyone")
    assert load_query("analyst/where-is-everyone.rq") == first
    assert first.source is not None and first.source.name == "where-is-everyone.rq"


def test_unknown_query_suggests_close_names() -> None:
    with pytest.raises(QueryError, match="no query named 'analyst/where-is-every'") as caught:
        load_query("analyst/where-is-every")
    assert "analyst/where-is-everyone" in str(caught.value)


@pytest.mark.parametrize("name", ["../secret", "/etc/passwd", "analyst/../../x", "", "a b"])
def test_bad_query_names_are_refused(name: str) -> None:
    with pytest.raises(QueryError, match="not a query name"):
        load_query(name)


def test_every_shipped_query_parses_and_compiles() -> None:
    queries = list_queries()
    names = [q.name for q in queries]
    assert names == sorted(names)
    assert {
        "analyst/vehicles",
        "analyst/mission-progress",
        "analyst/where-is-everyone",
        "analyst/vehicle-track",
        "analyst/vehicle-track-10min",
        "analyst/mission-events",
        "analyst/salinity-above",
        "analyst/tasks-by-status",
        "analyst/graph-sizes",
    } <= set(names)
    engine = ox.Store()
    for query in queries:
        assert query.title and query.description, query.name
        assert all(p.description for p in query.params), query.name
        if query.is_update:
            engine.update(query.text)  # compiles; runs on an empty store
        else:
            engine.query(query.text)


def test_where_is_everyone_never_aggregates_history() -> None:
    text = load_query("analyst/where-is-everyone").text.upper()
    assert "MTRR:CURRENTSTATE" in text
    assert "GROUP BY" not in text and "MAX(" not in text


# --- binding by declared type
ALL_TYPES = parse_query(
    "# title: T\n# description: D\n"
    + "".join(
        f"# param: {t} {t}? A {t}\n"
        for t in ("iri", "string", "integer", "decimal", "double", "dateTime", "boolean")
    )
    + "SELECT * { ?iri ?string ?integer . ?decimal ?double ?dateTime . ?boolean ?x ?y }",
    "test/all",
)


@pytest.mark.parametrize(
    ("name", "value", "expected"),
    [
        ("iri", "https://example.org/v/1", URIRef("https://example.org/v/1")),
        ("iri", "mtrr:CTDSensor", vocab.CTDSensor),
        ("iri", URIRef("urn:x:1"), URIRef("urn:x:1")),
        ("string", 'quote " and\nnewline', Literal('quote " and\nnewline')),
        ("integer", "42", Literal(42)),
        ("integer", -3, Literal(-3)),
        ("decimal", "63.4417123456", Literal(Decimal("63.4417123456"))),
        ("decimal", 2.5, Literal(Decimal("2.5"))),
        ("double", "35.5", Literal(35.5)),
        ("double", 7, Literal(7.0)),
        ("dateTime", "2026-03-01T12:00:00Z", Literal(dt.datetime(2026, 3, 1, 12, tzinfo=dt.UTC))),
        (
            "dateTime",
            dt.datetime(2026, 3, 1, 14, tzinfo=dt.timezone(dt.timedelta(hours=2))),
            Literal(dt.datetime(2026, 3, 1, 12, tzinfo=dt.UTC)),
        ),
        ("boolean", "yes", Literal(True)),
        ("boolean", False, Literal(False)),
        ("boolean", "FALSE", Literal(False)),
    ],
)
def test_values_convert_by_declared_type(name: str, value: object, expected: Literal) -> None:
    term = ALL_TYPES.bind(**{name: value})[name]
    assert term == expected
    assert type(term) is type(expected)


def test_datetimes_are_bound_in_utc() -> None:
    term = ALL_TYPES.bind(dateTime="2026-03-01T14:05:00+02:00")["dateTime"]
    assert str(term).startswith("2026-03-01T12:05:00")


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("iri", "not an iri", "not a valid absolute IRI"),
        ("iri", "https://example.org/x> } ; DROP ALL #", "not a valid absolute IRI"),
        ("iri", 42, "is not a valid iri"),
        ("string", 5, "is not a valid string"),
        ("integer", "4.2", "'4.2' is not a valid integer"),
        ("integer", True, "is not a valid integer"),
        ("integer", Literal("x", datatype=XSD.string), "is not an integer literal"),
        ("decimal", "many", "is not a valid decimal"),
        ("decimal", "NaN", "is not a valid decimal"),
        ("double", "high", "is not a valid double"),
        ("dateTime", "yesterday", "is not a valid dateTime"),
        ("dateTime", "2026-03-01T12:00:00", "has no time zone"),
        ("boolean", "maybe", "is not a valid boolean"),
    ],
)
def test_ill_typed_values_name_the_parameter(name: str, value: object, message: str) -> None:
    with pytest.raises(QueryError, match=f"parameter '{name}' \\({name}\\)") as caught:
        ALL_TYPES.bind(**{name: value})
    assert message in str(caught.value)


def test_missing_and_unknown_parameters_are_named() -> None:
    query = load_query("analyst/vehicle-track-10min")
    with pytest.raises(QueryError, match="needs parameter\\(s\\) start, end"):
        query.bind(firstBucket="https://example.org/b", lastBucket="https://example.org/b")
    query = load_query("analyst/vehicle-track")
    with pytest.raises(QueryError, match="has no parameter 'colour' \\(declared: vehicle, start, end\\)"):
        query.bind(colour="red")


def test_optional_parameters_may_be_left_out() -> None:
    assert load_query("analyst/tasks-by-status").bind() == {}
    assert load_query("analyst/tasks-by-status").bind(state=None) == {}


# --- read-only unless allowed
UPDATE = parse_query(
    "# title: Drop one graph\n# description: D\n# kind: update\n# param: g iri The graph\n"
    "DELETE { GRAPH ?g { ?s ?p ?o } } WHERE { GRAPH ?g { ?s ?p ?o } }",
    "test/drop",
)
G = URIRef("https://w3id.org/mtrr/graph/test")
S = URIRef("https://example.org/s")
P = URIRef("https://example.org/p")


def test_update_runs_only_on_the_update_path() -> None:
    with open_graph_store("memory:") as store:
        store.add([(S, P, Literal("x"), G)])
        with pytest.raises(QueryError, match="is an update, not a SELECT"):
            run_select(store, UPDATE, g=G)
        with pytest.raises(QueryError, match="read-only"):
            run_query(store, UPDATE, g=G)
        assert store.count() == 1
        with pytest.raises(QueryError, match="is not an update"):
            run_update(store, "analyst/graph-sizes")
        run_update(store, UPDATE, g=G)
        assert store.count() == 0
        store.add([(S, P, Literal("x"), G)])
        assert run_query(store, UPDATE, allow_update=True, g=G) is None
        assert store.count() == 0


def test_run_query_returns_by_form() -> None:
    ask = parse_query("# title: T\n# description: D\nASK { ?s ?p ?o }", "test/ask")
    construct = parse_query(
        "# title: T\n# description: D\nCONSTRUCT { ?s ?p ?o } WHERE { GRAPH ?g { ?s ?p ?o } }", "t/c"
    )
    with open_graph_store("memory:") as store:
        store.add([(S, P, Literal("x"), G)])
        assert run_query(store, ask) is False  # the default graph is empty
        graph = run_query(store, construct)
        assert isinstance(graph, Graph) and len(graph) == 1
        assert run_query(store, "analyst/graph-sizes") == [{"graph": G, "quads": Literal(1)}]


# --- the analyst library on a small mission
FLEET = "https://example.org/trondheim/fleet/"
MISSION = URIRef("https://example.org/trondheim/mission/trial/mission")
M = "https://example.org/trondheim/mission/trial/"
MISSION_GRAPH = vocab.mission_graph("trial")
T0 = dt.datetime(2026, 3, 1, 12, 0, tzinfo=dt.UTC)


def _vector(codename: str, second: int, salinity: float | None = None) -> StateVector:
    return StateVector(
        vehicle=codename,
        time=T0 + dt.timedelta(seconds=second),
        lat=63.4417123456 + second * 1e-6,
        lon=10.35 + second * 1e-6,
        depth=12.0,
        altitude=3.0,
        speed=1.5,
        heading=90.0,
        msg_id=f"{codename}-{second}",
        battery=80.0 - second / 100,
        salinity=salinity,
    )


def _fill(store: GraphStore) -> None:
    store.load((EXAMPLES / "fleet.ttl").read_text(), format="turtle", graph=vocab.FLEET_GRAPH)
    store.load((EXAMPLES / "plan-trial.ttl").read_text(), format="turtle", graph=MISSION_GRAPH)
    vectors = []
    for second in range(0, 1500, 30):  # 25 minutes: three 10-minute buckets
        vectors.append(
            rdfmap.state_vector_nquads(
                _vector("NTNU", second, 34.0 + second / 1000), FLEET + "NTNU", str(MISSION), MISSION_GRAPH
            )
        )
        vectors.append(
            rdfmap.state_vector_nquads(
                _vector("PORTO1", second + 5), FLEET + "PORTO1", str(MISSION), MISSION_GRAPH
            )
        )
    event = EventReport("PORTO1", T0 + dt.timedelta(minutes=3), "leak", "critical", 'water "inside"', "ev-1")
    vectors.append(rdfmap.event_nquads(event, FLEET + "PORTO1", str(MISSION), MISSION_GRAPH))
    store.load("".join(vectors))
    fleet_graph = vocab.FLEET_GRAPH
    ntnu, porto1 = URIRef(FLEET + "NTNU"), URIRef(FLEET + "PORTO1")
    inferred = vocab.data_iri("inferred", "trial", "1")
    store.add(
        [
            (ntnu, vocab.currentState, vocab.data_iri("sv", "NTNU", "NTNU-1470"), fleet_graph),
            (porto1, vocab.currentState, vocab.data_iri("sv", "PORTO1", "PORTO1-1475"), fleet_graph),
            (URIRef(M + "ntnu-h1"), vocab.taskState, Literal("COMPLETED"), MISSION_GRAPH),
            (URIRef(M + "ntnu-h2"), vocab.taskState, vocab.TaskRunning, MISSION_GRAPH),
            (URIRef(M + "porto1-l1"), vocab.taskState, Literal("RUNNING"), MISSION_GRAPH),
            (inferred, vocab.RDF.type, vocab.MTRR.LowBattery, MISSION_GRAPH),
            (inferred, vocab.aboutVehicle, ntnu, MISSION_GRAPH),
            (inferred, vocab.inMission, MISSION, MISSION_GRAPH),
            (inferred, vocab.time, Literal(T0 + dt.timedelta(minutes=5)), MISSION_GRAPH),
        ]
    )


@pytest.fixture(
    scope="module",
    params=[
        "memory",
        pytest.param("oxigraph-server", marks=pytest.mark.real),
        pytest.param("virtuoso", marks=pytest.mark.real),
    ],
)
def mission_store(request: pytest.FixtureRequest) -> Iterator[GraphStore]:
    if request.param == "memory":
        store = open_graph_store("memory:")
    else:
        server: Server = request.getfixturevalue(
            "oxigraph_server" if request.param == "oxigraph-server" else "virtuoso_server"
        )
        store = open_graph_store(server.url)
        store.clear()
    _fill(store)
    try:
        yield store
    finally:
        store.clear()
        store.close()


def test_vehicles_and_capabilities(mission_store: GraphStore) -> None:
    rows = run_select(mission_store, "analyst/vehicles")
    by_name = {str(r["codename"]): r for r in rows}
    assert set(by_name) == {"NTNU", "PORTO1", "PORTO2", "MAROB"}
    assert set(str(by_name["NTNU"]["capabilities"]).split()) == {
        "OnboardPlanning",
        "SideScanSonar",
        "CTDSensor",
    }
    assert by_name["MAROB"]["class"] == vocab.USV
    relays = run_select(mission_store, "analyst/vehicles", capability="mtrr:AcousticRelay")
    assert [str(r["codename"]) for r in relays] == ["MAROB"]


def test_where_is_everyone(mission_store: GraphStore) -> None:
    rows = run_select(mission_store, "analyst/where-is-everyone")
    assert [str(r["codename"]) for r in rows] == ["NTNU", "PORTO1"]
    ntnu = rows[0]
    assert isinstance(ntnu["time"], Literal)
    assert ntnu["time"].toPython() == T0 + dt.timedelta(seconds=1470)
    assert float(ntnu["latitude"]) == 63.4417123456 + 1470 * 1e-6  # type: ignore[arg-type]
    assert ntnu["mission"] == MISSION
    assert "battery" in ntnu


@pytest.mark.parametrize(("start", "minutes"), [(0, 10), (7 * 60, 10), (605, 4), (1200, 10)])
def test_track_queries_agree(mission_store: GraphStore, start: int, minutes: int) -> None:
    begin = T0 + dt.timedelta(seconds=start)
    end = begin + dt.timedelta(minutes=minutes)
    plain = run_select(mission_store, "analyst/vehicle-track", vehicle=FLEET + "PORTO1", start=begin, end=end)
    buckets = rdfmap.track_buckets("PORTO1", begin, end)
    assert 1 <= len(buckets) <= 2
    fast = run_select(
        mission_store,
        "analyst/vehicle-track-10min",
        firstBucket=buckets[0],
        lastBucket=buckets[-1],
        start=begin.isoformat(),
        end=end.isoformat(),
    )
    assert fast == plain
    times = [r["time"].toPython() for r in plain if isinstance(r["time"], Literal)]
    assert len(times) == len(plain)
    expected = [
        T0 + dt.timedelta(seconds=s + 5)
        for s in range(0, 1500, 30)
        if begin <= T0 + dt.timedelta(seconds=s + 5) <= end
    ]
    assert times == expected and times


def test_mission_progress(mission_store: GraphStore) -> None:
    rows = run_select(mission_store, "analyst/mission-progress", missionId="trial")
    counts = {(str(r["codename"]), str(r["level"]), str(r["state"])): int(r["tasks"]) for r in rows}  # type: ignore[call-overload]
    assert counts[("NTNU", "high", "COMPLETED")] == 1
    assert counts[("NTNU", "high", "RUNNING")] == 1
    assert counts[("NTNU", "high", "PENDING")] == 1
    assert counts[("NTNU", "low", "PENDING")] == 8
    assert counts[("PORTO1", "low", "RUNNING")] == 1
    assert counts[("MAROB", "high", "PENDING")] == 3
    assert sum(counts.values()) == 36
    assert run_select(mission_store, "analyst/mission-progress", missionId="no-such-mission") == []


def test_tasks_by_status(mission_store: GraphStore) -> None:
    running = run_select(mission_store, "analyst/tasks-by-status", state="running")
    assert {r["action"] for r in running} == {URIRef(M + "ntnu-h2"), URIRef(M + "porto1-l1")}
    assert len(run_select(mission_store, "analyst/tasks-by-status")) == 36
    assert len(run_select(mission_store, "analyst/tasks-by-status", missionId="trial", state="PENDING")) == 33
    assert run_select(mission_store, "analyst/tasks-by-status", missionId="other") == []


def test_salinity_above(mission_store: GraphStore) -> None:
    rows = run_select(mission_store, "analyst/salinity-above", threshold=35.4)
    salinities = [float(r["salinity"]) for r in rows]  # type: ignore[arg-type]
    assert salinities == sorted(salinities, reverse=True)
    assert salinities and min(salinities) > 35.4
    assert len(rows) == len([s for s in range(0, 1500, 30) if 34.0 + s / 1000 > 35.4])
    assert {r["vehicle"] for r in rows} == {URIRef(FLEET + "NTNU")}
    assert len(
        run_select(mission_store, "analyst/salinity-above", threshold="35.4", missionId="trial")
    ) == len(rows)
    assert run_select(mission_store, "analyst/salinity-above", threshold=35.4, missionId="other") == []


def test_mission_events(mission_store: GraphStore) -> None:
    rows = run_select(mission_store, "analyst/mission-events", missionId="trial")
    assert [(str(r["source"]), str(r["kind"])) for r in rows] == [
        ("vehicle", "leak"),
        ("inferred", "LowBattery"),
    ]
    assert str(rows[0]["description"]) == 'water "inside"'
    assert str(rows[0]["severity"]) == "critical"
    assert rows[1]["vehicle"] == URIRef(FLEET + "NTNU")


def test_graph_sizes(mission_store: GraphStore) -> None:
    rows = run_select(mission_store, "analyst/graph-sizes")
    sizes = {r["graph"]: int(r["quads"]) for r in rows}  # type: ignore[call-overload]
    assert sizes[MISSION_GRAPH] == mission_store.count(MISSION_GRAPH)
    assert sizes[vocab.FLEET_GRAPH] == mission_store.count(vocab.FLEET_GRAPH)


def test_named_query_objects_are_values(tmp_path: Path) -> None:
    path = tmp_path / "q.rq"
    path.write_text(HEADER)
    a = parse_query(path.read_text(), "test/things", path)
    b = parse_query(HEADER, "test/things")
    assert isinstance(a, NamedQuery) and a == b
