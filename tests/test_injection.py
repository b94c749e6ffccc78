"""SPARQL injection: hostile text in query parameters (library and ``mtrr query --param``), in mission
ids, vehicle codenames and plan literals. None succeeds: the store is unchanged (quad count and a hash
of its sorted export before/after), and the analyst path refuses updates unless explicitly allowed."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner

from mtrr_kg import protocol, vocab
from mtrr_kg.cli import main as cli_main
from mtrr_kg.errors import MtrrError, QueryError
from mtrr_kg.manager import MissionManager
from mtrr_kg.queries import load_query, run_query, run_select
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock
from mtrr_kg.transport import InProcessBus
from tests.reliability import FLEET, LONG, figure, plan_text, store_digest

HOSTILE = [
    "'",
    '"',
    "'''",
    '"""',
    ">",
    "}",
    ";",
    "#",
    "\\",
    "DROP ALL",
    '" } ; DROP ALL ; #',
    "' } ; DROP ALL ; #",
    '"} DROP ALL {"',
    'x" . } } INSERT DATA { <urn:a> <urn:b> <urn:c> } #',
    "http://x> } DROP ALL ; INSERT DATA { <urn:a> <urn:b> <urn:c> } #",
    "<urn:a> <urn:b> <urn:c>",
    'RUNNING" || true || "',
    "COMPLETED') } UNION { ?s ?p ?o } #",
    "\n}\nDROP ALL\n#",
    "\u0000DROP ALL",
    "\u202e}LLA PORD",
    '😈"}\U0010ffff',
    "' OR 1=1 --",
    "$(rm -rf /)",
    "x" * 5000 + '"}DROP ALL#',
]

#: The long run (make reliability) also tries every pair of the short fragments joined.
TRIED = HOSTILE + ([a + b for a in HOSTILE[:24] for b in HOSTILE[:24]] if LONG else [])

STRING_PARAMS = [
    ("analyst/tasks-by-status", "state"),
    ("analyst/tasks-by-status", "missionId"),
    ("analyst/mission-events", "missionId"),
    ("analyst/salinity-above", "missionId"),
]
OTHER_PARAMS = [("analyst/salinity-above", "threshold"), ("analyst/vehicle-track", "vehicle")]


def build_store(folder: Path) -> str:
    """An embedded store with one mission, some reports; returns its URL (closed)."""
    url = f"oxigraph:{folder / 'graph'}"
    graph = open_graph_store(url)
    history = History(f"sqlite:///{folder / 'h.sqlite'}")
    try:
        bus = InProcessBus()
        manager = MissionManager(graph, history, bus, clock=FakeClock())
        manager.attach()
        assert manager.start_mission(plan_text("inj"), FLEET).accepted
        for n in range(5):
            vector = {"vehicle": "NTNU", "time": f"2026-12-12T10:00:0{n}Z", "lat": 63.44, "lon": 10.35,
                      "depth": 5.0, "altitude": 20.0, "speed": 1.5, "heading": 90.0, "salinity": 36.0,
                      "msg_id": f"v{n}"}  # fmt: skip
            bus.publish(protocol.state_topic("NTNU"), vector, qos=0)
        bus.pump()
        manager.close()
    finally:
        history.close()
        graph.close()
    return url


@pytest.fixture(scope="module")
def store_url(tmp_path_factory: pytest.TempPathFactory) -> str:
    return build_store(tmp_path_factory.mktemp("injection"))


@pytest.fixture
def store(store_url: str) -> Iterator[GraphStore]:
    graph = open_graph_store(store_url)
    yield graph
    graph.close()


@pytest.mark.slow
def test_hostile_query_parameters_are_bound_as_values_never_as_syntax(store: GraphStore) -> None:
    before = store_digest(store)
    assert before[0] > 100
    tried = 0
    for name, param in STRING_PARAMS + OTHER_PARAMS:
        for value in TRIED:
            tried += 1
            try:
                rows = run_select(store, name, **{param: value})
            except MtrrError:
                continue  # refused with a clear error (a non-number threshold, a bad IRI)
            assert rows == [], f"{name} {param}={value!r} matched something"
    assert store_digest(store) == before
    figure("injection.library_parameters_tried", tried)


@pytest.mark.slow
def test_hostile_parameters_through_mtrr_query(store_url: str, store: GraphStore) -> None:
    before = store_digest(store)
    store.close()
    runner = CliRunner()
    tried = 0
    for value in HOSTILE[:6]:
        for name, param in STRING_PARAMS[:2] + OTHER_PARAMS:
            tried += 1
            result = runner.invoke(
                cli_main,
                ["query", name, "--graph", store_url, "--param", f"{param}={value}", "--format", "json"],
            )
            assert result.exit_code in (0, 1, 2), result.output
            assert "Traceback" not in result.output
            if result.exit_code == 0:
                assert json.loads(result.output) == []
    after = open_graph_store(store_url)
    try:
        assert store_digest(after) == before
    finally:
        after.close()
    figure("injection.cli_parameters_tried", tried)


def test_the_analyst_path_refuses_updates_unless_allowed(tmp_path: Path, store_url: str) -> None:
    graph = open_graph_store(store_url)
    try:
        before = store_digest(graph)
        with pytest.raises(QueryError, match="read-only"):
            run_query(graph, load_query("store/delete-vehicle"), fleetGraph=vocab.FLEET_GRAPH,
                      vehicle=vocab.data_iri("x", "y", "z"))  # fmt: skip
        assert store_digest(graph) == before
    finally:
        graph.close()
    drop = tmp_path / "drop.rq"
    drop.write_text("DROP ALL\n")
    result = CliRunner().invoke(cli_main, ["query", "--file", str(drop), "--graph", store_url])
    assert result.exit_code != 0 and "--allow-update" in result.output
    graph = open_graph_store(store_url)
    try:
        assert store_digest(graph) == before
    finally:
        graph.close()


def turtle_string(value: str) -> str:
    """``value`` as a Turtle long string literal, escaped (so the plan itself parses)."""
    escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\r", "\\r")
    return '"' + escaped.replace("\u0000", "\\u0000") + '"'


@pytest.mark.slow
def test_hostile_mission_ids_codenames_and_literals_store_as_data(tmp_path: Path) -> None:
    graph = open_graph_store(f"oxigraph:{tmp_path / 'graph'}")
    history = History(f"sqlite:///{tmp_path / 'h.sqlite'}")
    try:
        bus = InProcessBus()
        manager = MissionManager(graph, history, bus, clock=FakeClock())
        manager.attach()
        assert manager.start_mission(plan_text("base"), FLEET).accepted
        manager.writer.flush()
        base_graph = vocab.mission_graph("base")
        base = store_digest_of(graph, base_graph)
        tried = 0
        for n, value in enumerate(HOSTILE):
            tried += 1
            mission_id = f"{value}-{n}"
            plan = plan_text("X").replace('"X"', turtle_string(mission_id))
            plan = plan.replace(
                "mtrr:missionId", f"<https://w3id.org/mtrr#note> {turtle_string(value)} ; mtrr:missionId", 1
            )
            try:
                manager.start_mission(plan, None)
            except MtrrError:
                continue
            # Refused (busy vehicles, a bad id) or accepted: either way the other mission is intact.
            assert store_digest_of(graph, base_graph) == base, (
                f"mission id {mission_id!r} changed another graph"
            )
        for n, value in enumerate(HOSTILE[:-1]):
            tried += 1
            codename = value.replace("/", "_").replace("+", "_").replace("#", "_") or "_"
            msg = {"vehicle": codename, "time": "2026-12-12T10:00:00Z", "lat": 1.0, "lon": 2.0, "depth": 0.0,
                   "altitude": 0.0, "speed": 0.0, "heading": 0.0, "msg_id": f"{value}-{n}"}  # fmt: skip
            try:
                topic = protocol.state_topic(codename)
            except MtrrError:
                continue
            bus.publish(topic, json.dumps(msg).encode(), qos=0)
            bus.pump()
        manager.flush_intake()
        manager.writer.flush()
        assert store_digest_of(graph, base_graph) == base
        stored = history.count("state_vectors")
        [row] = graph.select(
            f"SELECT (COUNT(?s) AS ?n) WHERE {{ GRAPH ?g {{ ?s a <{vocab.StateVector}> }} }}"
        )
        assert int(str(row["n"])) == stored, "every hostile vector is one node, none more"
        assert len(graph.select("SELECT ?s WHERE { GRAPH ?g { <urn:a> <urn:b> <urn:c> } }")) == 0
    finally:
        history.close()
        graph.close()
    figure("injection.ids_and_literals_tried", tried)


def store_digest_of(graph: GraphStore, name: object) -> tuple[int, str]:
    import hashlib

    lines = sorted(graph.export("nquads", graph=name).decode().splitlines())  # type: ignore[arg-type]
    return len(lines), hashlib.sha256("\n".join(lines).encode()).hexdigest()
