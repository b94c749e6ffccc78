"""``mtrr kg load | export | stats``: round trips through files, graph names, formats, exit codes."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pyoxigraph as ox
import pytest
from click.testing import CliRunner
from rdflib import Graph, URIRef
from rdflib.compare import isomorphic

from mtrr_kg import vocab
from mtrr_kg.cli import main
from mtrr_kg.store.graph import open_graph_store
from tests.conftest import EXAMPLES
from tests.servers import Server, oxigraph_server, virtuoso_server

__all__ = ["oxigraph_server", "virtuoso_server"]

FLEET = EXAMPLES / "fleet.ttl"
PLAN = EXAMPLES / "plan-trial.ttl"
TRIAL = str(vocab.mission_graph("trial"))


def mtrr(*args: str, env: dict[str, str] | None = None) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), env=env, catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


@pytest.fixture
def graph_url(tmp_path: Path) -> str:
    """An empty embedded store (created: the reading commands refuse one that does not exist)."""
    url = f"oxigraph:{tmp_path / 'graph'}"
    open_graph_store(url).close()
    return url


def _triples(path: Path) -> int:
    return len(Graph().parse(path, format="turtle"))


def test_load_into_named_graphs_and_stats(graph_url: str) -> None:
    code, out, _ = mtrr("kg", "load", str(FLEET), "--graph-name", "graph:fleet", "--graph", graph_url)
    assert code == 0
    assert f"{_triples(FLEET)} new quads in graph {vocab.FLEET_GRAPH}" in out
    assert mtrr("kg", "load", str(PLAN), "--graph-name", TRIAL, "--graph", graph_url)[0] == 0
    code, out, _ = mtrr("kg", "stats", "--format", "json", "--graph", graph_url)
    assert code == 0
    stats = json.loads(out)
    assert stats["graphs"] == {str(vocab.FLEET_GRAPH): _triples(FLEET), TRIAL: _triples(PLAN)}
    assert stats["total"] == _triples(FLEET) + _triples(PLAN)
    assert stats["default_graph"] == 0
    code, out, _ = mtrr("kg", "stats", "--graph", graph_url)
    assert code == 0 and "graph:fleet" in out and "total" in out


def test_loading_twice_adds_nothing(graph_url: str) -> None:
    mtrr("kg", "load", str(FLEET), "--graph-name", "graph:fleet", "--graph", graph_url)
    code, out, _ = mtrr("kg", "load", str(FLEET), "--graph-name", "graph:fleet", "--graph", graph_url)
    assert code == 0 and ": 0 new quads" in out


def test_export_round_trips_through_nquads(graph_url: str, tmp_path: Path) -> None:
    mtrr("kg", "load", str(FLEET), "--graph-name", "graph:fleet", "--graph", graph_url)
    mtrr("kg", "load", str(PLAN), "--graph-name", TRIAL, "--graph", graph_url)
    dump = tmp_path / "all.nq"
    code, _, err = mtrr("kg", "export", "--format", "nquads", "-o", str(dump), "--graph", graph_url)
    assert code == 0 and "exported" in err
    other = f"oxigraph:{tmp_path / 'other'}"
    assert mtrr("kg", "load", str(dump), "--graph", other)[0] == 0
    with open_graph_store(graph_url) as a, open_graph_store(other) as b:
        assert a.count() == b.count() == _triples(FLEET) + _triples(PLAN)
        for name in (vocab.FLEET_GRAPH, URIRef(TRIAL)):  # blank nodes are relabelled: compare graphs
            ga = Graph().parse(data=a.export("nt", name), format="nt")
            gb = Graph().parse(data=b.export("nt", name), format="nt")
            assert isomorphic(ga, gb)


@pytest.mark.parametrize("fmt", ["ttl", "nt", "jsonld", "xml"])
def test_export_one_graph_in_triple_formats(graph_url: str, fmt: str) -> None:
    mtrr("kg", "load", str(FLEET), "--graph-name", "graph:fleet", "--graph", graph_url)
    mtrr("kg", "load", str(PLAN), "--graph-name", TRIAL, "--graph", graph_url)
    code, out, _ = mtrr("kg", "export", "--format", fmt, "--graph-name", "graph:fleet", "--graph", graph_url)
    assert code == 0
    parsed = Graph().parse(
        data=out, format={"ttl": "turtle", "nt": "nt", "jsonld": "json-ld", "xml": "xml"}[fmt]
    )
    assert set(parsed) == set(Graph().parse(FLEET, format="turtle"))


def test_export_to_stdout_in_trig_holds_every_graph(graph_url: str) -> None:
    mtrr("kg", "load", str(FLEET), "--graph-name", "graph:fleet", "--graph", graph_url)
    mtrr("kg", "load", str(PLAN), "--graph-name", TRIAL, "--graph", graph_url)
    code, out, _ = mtrr("kg", "export", "--format", "trig", "--graph", graph_url)
    assert code == 0
    graphs = {q.graph_name.value for q in ox.parse(out.encode(), ox.RdfFormat.TRIG)}
    assert graphs == {str(vocab.FLEET_GRAPH), TRIAL}
    assert "@prefix mtrr:" in out


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["kg", "load", "missing.ttl"], 2, "cannot read missing.ttl"),
        (["kg", "load", "{bad}"], 2, "cannot tell the RDF format"),
        (["kg", "load", "{bad}.ttl", "--graph-name", "graph:x"], 2, "turtle data does not parse"),
        (["kg", "load", str(FLEET), "--format", "yaml"], 2, "'yaml' is not one of 'turtle', 'ntriples'"),
        (["kg", "load", str(FLEET), "--graph-name", "not an iri"], 2, "not a valid absolute IRI"),
        (["kg", "export", "--format", "turtle"], 2, "name the graph to export"),
        (["kg", "stats", "--history", "nosuchdb://x"], 2, "bad history URL"),
    ],
)
def test_errors(graph_url: str, tmp_path: Path, args: list[str], code: int, message: str) -> None:
    bad = tmp_path / "bad"
    (tmp_path / "bad.ttl").write_text("this is not turtle")
    bad.write_text("no extension")
    args = [a.replace("{bad}", str(bad)) for a in args]
    exit_code, _, err = mtrr(*args, "--graph", graph_url)
    assert exit_code == code, err
    assert err.startswith(("mtrr: error: ", "Usage: ")) and message in err and "Traceback" not in err
    with open_graph_store(graph_url) as store:
        assert store.count() == 0


def test_a_bad_file_loads_nothing(graph_url: str, tmp_path: Path) -> None:
    half = tmp_path / "half.nq"
    half.write_text(f'<urn:x:a> <urn:x:p> "ok" <{TRIAL}> .\n<urn:x:b> broken .\n')
    assert mtrr("kg", "load", str(half), "--graph", graph_url)[0] == 2
    with open_graph_store(graph_url) as store:
        assert store.count() == 0


def test_stats_counts_history_rows(graph_url: str, tmp_path: Path) -> None:
    db = tmp_path / "history.sqlite"
    with sqlite3.connect(db) as connection:
        connection.execute("CREATE TABLE reports (id INTEGER PRIMARY KEY)")
        connection.executemany("INSERT INTO reports VALUES (?)", [(i,) for i in range(7)])
    code, out, _ = mtrr(
        "kg", "stats", "--format", "json", "--history", f"sqlite:///{db}", "--graph", graph_url
    )
    assert code == 0
    assert json.loads(out)["history"] == {"reports": 7}
    code, out, _ = mtrr("kg", "stats", "--graph", graph_url, env={"MTRR_HISTORY": f"sqlite:///{db}"})
    assert code == 0 and "reports" in out and "7" in out


def test_default_store_is_in_the_data_folder(tmp_path: Path) -> None:
    code, _, _ = mtrr("kg", "load", str(FLEET), "--graph-name", "graph:fleet", "--data", str(tmp_path / "d"))
    assert code == 0
    with open_graph_store(f"oxigraph:{tmp_path / 'd' / 'graph'}") as store:
        assert store.count(URIRef(vocab.FLEET_GRAPH)) == _triples(FLEET)


@pytest.mark.real
@pytest.mark.parametrize("server_name", ["oxigraph_server", "virtuoso_server"])
def test_load_export_stats_on_real_servers(
    request: pytest.FixtureRequest, server_name: str, tmp_path: Path
) -> None:
    server: Server = request.getfixturevalue(server_name)
    with open_graph_store(server.url) as store:
        store.clear()
    try:
        assert mtrr("kg", "load", str(FLEET), "--graph-name", "graph:fleet", "--graph", server.url)[0] == 0
        assert mtrr("kg", "load", str(PLAN), "--graph-name", TRIAL, "--graph", server.url)[0] == 0
        code, out, _ = mtrr("kg", "stats", "--format", "json", "--graph", server.url)
        assert code == 0
        assert json.loads(out)["graphs"] == {str(vocab.FLEET_GRAPH): _triples(FLEET), TRIAL: _triples(PLAN)}
        code, out, _ = mtrr(
            "kg", "export", "--format", "turtle", "--graph-name", "graph:fleet", "--graph", server.url
        )
        assert code == 0
        assert set(Graph().parse(data=out, format="turtle")) == set(Graph().parse(FLEET, format="turtle"))
    finally:
        with open_graph_store(server.url) as store:
            store.clear()
