"""The competency questions on the store of a running manager (issue 16, item 4).

A station is opened as ``mtrr serve`` opens one (embedded store on disk, the ontology graph loaded at
start), the fleet is registered and each plan the question's header names is started as a mission;
every ``queries/competency/*.rq`` then returns, on that live store, the answer its header expects
on the examples (the same header ``tests/test_ontology.py`` checks on the example files)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from rdflib import Graph, URIRef

from mtrr_kg import vocab
from mtrr_kg.ontology_graph import ensure_ontology_graph
from mtrr_kg.queries import load_query, run_select
from mtrr_kg.station import Station
from mtrr_kg.transport import InProcessBus
from tests.conftest import REPO
from tests.test_ontology import COMPETENCY, _header, _py


@pytest.fixture
def station(tmp_path: Path) -> Iterator[Station]:
    bus = InProcessBus()
    opened = Station.open(bus, data=tmp_path, threaded_writer=False)
    yield opened
    opened.close()


def _bindings(header: dict[str, list[str]]) -> dict[str, object]:
    return {name: URIRef(iri) for name, iri in (b.split() for b in header.get("bind", []))}


@pytest.mark.parametrize("path", COMPETENCY, ids=lambda p: p.stem)
def test_competency_question_on_a_running_managers_store(station: Station, path: Path) -> None:
    header = _header(path.read_text())
    items = header["data"][0].split()
    fleet = Graph().parse(REPO / "examples" / "fleet.ttl")
    station.manager.load_fleet(fleet)
    for item in items:
        if item not in ("ontology", "examples/fleet.ttl"):
            result = station.manager.start_mission(REPO / item)
            assert result.accepted, result.explain()
    station.transport.pump()  # type: ignore[attr-defined]
    station.writer.flush()
    rows = run_select(station.graph, load_query(f"competency/{path.stem}"), **_bindings(header))
    variables = load_query(f"competency/{path.stem}").variables
    assert variables is not None
    got = [[_py(row.get(v)) for v in variables] for row in rows]
    assert got == json.loads(header["expect"][0])


def test_the_ontology_graph_is_loaded_at_start_and_only_reloaded_when_it_changed(station: Station) -> None:
    count = station.graph.count(vocab.ONTOLOGY_GRAPH)
    assert count > 500
    assert ensure_ontology_graph(station.graph) is False  # same files: left alone
    station.graph.clear(vocab.ONTOLOGY_GRAPH)
    assert ensure_ontology_graph(station.graph) is True
    assert station.graph.count(vocab.ONTOLOGY_GRAPH) == count


def test_decomposition_takes_the_actions_local_name(station: Station) -> None:
    station.manager.load_fleet(Graph().parse(REPO / "examples" / "fleet.ttl"))
    assert station.manager.start_mission(REPO / "examples" / "plan-fig4.ttl").accepted
    station.writer.flush()
    by_iri = run_select(
        station.graph,
        "competency/decomposition",
        action=URIRef("https://example.org/trondheim/mission/fig4/porto1-h2"),
    )
    assert run_select(station.graph, "competency/decomposition", action="porto1-h2") == by_iri
    assert run_select(station.graph, "competency/decomposition", action="fig4/porto1-h2") == by_iri
    assert len(by_iri) == 6
