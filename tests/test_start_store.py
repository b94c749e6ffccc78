"""How a start stores its plan (issue 20 item 4): a large plan through the graph store's bulk loader,
its mission graph emptied first and after a failure; a small one in one transaction."""

from __future__ import annotations

from pathlib import Path

import pytest
from rdflib import RDF, URIRef

from mtrr_kg import vocab
from mtrr_kg.errors import StoreError
from mtrr_kg.manager import MissionManager
from mtrr_kg.mission import start
from mtrr_kg.plan import read_rdf
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.oxigraph import OxigraphStore
from mtrr_kg.transport.inprocess import InProcessBus
from tests.conftest import DATA, EXAMPLES

FLEET = EXAMPLES / "fleet.ttl"
RELAY = EXAMPLES / "plan-relay.ttl"
FIG4 = EXAMPLES / "plan-fig4.ttl"
MAROB_ONLY = DATA / "manager" / "plan-marob.ttl"


def _manager(folder: Path) -> tuple[MissionManager, OxigraphStore, History]:
    folder.mkdir(parents=True, exist_ok=True)
    graph = open_graph_store(f"oxigraph:{folder / 'graph'}")
    assert isinstance(graph, OxigraphStore)
    history = History(f"sqlite:///{folder / 'history.sqlite'}")
    manager = MissionManager(graph, history, InProcessBus())
    manager.load_fleet(read_rdf(FLEET))
    return manager, graph, history


def _mission_graph(graph: OxigraphStore) -> set[str]:
    return set(graph.export("ntriples", graph=vocab.mission_graph("relay")).decode().splitlines())


def test_a_large_plan_goes_through_the_bulk_loader_and_reads_back_as_a_transactional_load(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    plan = read_rdf(RELAY)  # one parse: the same blank nodes, so the same node names, in both starts
    small, small_graph, small_history = _manager(tmp_path / "transaction")
    assert small.start_mission(plan).accepted
    expected = _mission_graph(small_graph)
    small.close()
    small_history.close()
    small_graph.close()

    monkeypatch.setattr(start, "BULK_PLAN_TRIPLES", 10)  # the relay plan counts as large
    manager, graph, history = _manager(tmp_path / "bulk")
    loads: list[int] = []
    bulk = graph.bulk_load

    def spy(nquads: str) -> None:
        loads.append(len(nquads.splitlines()))
        bulk(nquads)

    monkeypatch.setattr(graph, "bulk_load", spy)
    # What a crashed start of the same mission id left in its graph is not kept.
    graph.add(
        [
            (
                vocab.data_iri("node", "relay", "999"),
                vocab.RDF.type,
                vocab.Mission,
                vocab.mission_graph("relay"),
            )
        ]
    )
    try:
        assert manager.start_mission(plan).accepted
        assert len(loads) == 1 and loads[0] > 10
        assert _mission_graph(graph) == expected
    finally:
        manager.close()
        history.close()
        graph.close()


def test_a_failed_bulk_load_refuses_the_start_and_leaves_no_part_of_the_plan(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(start, "BULK_PLAN_TRIPLES", 10)
    manager, graph, history = _manager(tmp_path)

    def half(nquads: str) -> None:
        lines = nquads.splitlines(keepends=True)
        graph.bulk_load_real("".join(lines[: len(lines) // 2]))  # type: ignore[attr-defined]
        raise StoreError("disk full")

    graph.bulk_load_real = graph.bulk_load  # type: ignore[attr-defined]
    monkeypatch.setattr(graph, "bulk_load", half)
    try:
        result = manager.start_mission(RELAY)
        assert not result.accepted
        assert "disk full" in result.explain()
        assert _mission_graph(graph) == set()
        assert history.mission("relay") is None
    finally:
        manager.close()
        history.close()
        graph.close()


class Crash(BaseException):
    """The process dying in the middle of the bulk load (nothing after it runs)."""


def test_a_crash_in_a_large_plans_bulk_load_leaves_no_mission_graph_after_the_restart(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(start, "BULK_PLAN_TRIPLES", 10)  # every plan here counts as large
    manager, graph, history = _manager(tmp_path)
    assert manager.start_mission(MAROB_ONLY).accepted  # recorded: its graph stays

    def crash(nquads: str) -> None:
        lines = nquads.splitlines(keepends=True)
        graph.bulk_load_real("".join(lines[: len(lines) // 2]))  # type: ignore[attr-defined]
        raise Crash

    graph.bulk_load_real = graph.bulk_load  # type: ignore[attr-defined]
    monkeypatch.setattr(graph, "bulk_load", crash)
    with pytest.raises(Crash):
        manager.start_mission(FIG4)
    fig4 = vocab.mission_graph("fig4")
    assert graph.count(fig4) > 0 and history.mission("fig4") is None  # the ghost
    # A graph named as a mission's, not in this history, that holds a vector: not a start's leftover.
    kept = vocab.mission_graph("elsewhere")
    sv = URIRef(vocab.data_iri("sv", "X", "1"))
    graph.add([(sv, RDF.type, vocab.StateVector, kept)])
    manager.writer.flush()
    graph.close()
    history.close()

    graph = open_graph_store(f"oxigraph:{tmp_path / 'graph'}")  # type: ignore[assignment]
    history = History(f"sqlite:///{tmp_path / 'history.sqlite'}")
    again = MissionManager(graph, history, InProcessBus())
    try:
        assert again.restore() == ["marob-only"]
        assert graph.count(fig4) == 0, "no ghost mission for analysts"
        assert graph.count(vocab.mission_graph("marob-only")) > 0
        assert graph.count(kept) == 1
        assert again.start_mission(FIG4).accepted  # the id was never taken
    finally:
        again.close()
        history.close()
        graph.close()
