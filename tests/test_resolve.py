"""Parameters as a person writes them (issue 16, item 3): codenames, mission ids and local names
resolved to IRIs through the store, with clear errors naming the candidates."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from rdflib import URIRef

from mtrr_kg import vocab
from mtrr_kg.errors import QueryError
from mtrr_kg.queries import load_query, parse_query, resolve_params, run_select
from mtrr_kg.resolve import is_written_iri, resolve_name
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.graph import open_graph_store
from tests.conftest import EXAMPLES

FLEET = "https://example.org/trondheim/fleet/"
FIG4 = "https://example.org/trondheim/mission/fig4/"


@pytest.fixture
def store() -> Iterator[GraphStore]:
    graph = open_graph_store("memory:")
    graph.load((EXAMPLES / "fleet.ttl").read_bytes(), "turtle", vocab.FLEET_GRAPH)
    graph.load((EXAMPLES / "plan-fig4.ttl").read_bytes(), "turtle", vocab.mission_graph("fig4"))
    yield graph
    graph.close()


def test_names_resolve(store: GraphStore) -> None:
    assert resolve_name(store, "vehicle", "NTNU") == URIRef(FLEET + "NTNU")
    assert resolve_name(store, "vehicle", "porto1") == URIRef(FLEET + "PORTO1")  # case differs only
    assert resolve_name(store, "mission", "fig4") == URIRef(FIG4 + "mission")
    assert resolve_name(store, "action", "porto1-h2") == URIRef(FIG4 + "porto1-h2")
    assert resolve_name(store, "action", "fig4/porto1-h2") == URIRef(FIG4 + "porto1-h2")


def test_unknown_names_suggest_candidates(store: GraphStore) -> None:
    with pytest.raises(QueryError, match="no vehicle named 'PORTO3'") as caught:
        resolve_name(store, "vehicle", "PORTO3", "vehicle")
    assert "parameter 'vehicle' (vehicle)" in str(caught.value)
    assert "PORTO1" in str(caught.value) and "PORTO2" in str(caught.value)
    with pytest.raises(QueryError, match="the store holds no mission yet"):
        resolve_name(open_graph_store("memory:"), "mission", "fig4")


def test_an_ambiguous_action_names_every_candidate(store: GraphStore) -> None:
    # The same plan stored as a second mission: every local name now names two actions.
    text = (EXAMPLES / "plan-fig4.ttl").read_text().replace('missionId "fig4"', 'missionId "again"')
    store.load(text.replace("/mission/fig4/", "/mission/again/"), "turtle", vocab.mission_graph("again"))
    with pytest.raises(QueryError, match="'porto1-h2' is ambiguous, it names 2") as caught:
        resolve_name(store, "action", "porto1-h2")
    message = str(caught.value)
    assert FIG4 + "porto1-h2" in message and "again/porto1-h2" in message
    assert "fig4/porto1-h2" in message  # the hint shows how to qualify
    assert resolve_name(store, "action", "again/porto1-h2") == URIRef(
        "https://example.org/trondheim/mission/again/porto1-h2"
    )


def test_written_iris_pass_through_unresolved(store: GraphStore) -> None:
    for value in ("https://example.org/x", "mtrr:SURVEY", "urn:x:y", "data:sv/NTNU/1"):
        assert is_written_iri(value)
    assert not is_written_iri("NTNU") and not is_written_iri("fig4/porto1-h2")
    query = load_query("analyst/vehicle-track")
    bound = resolve_params(store, query, {"vehicle": "https://example.org/not-in-the-store"})
    assert bound["vehicle"] == URIRef("https://example.org/not-in-the-store")


def test_bind_without_a_store_refuses_a_bare_name() -> None:
    with pytest.raises(QueryError, match="'NTNU' is a vehicle name, not an IRI"):
        load_query("analyst/vehicle-track").bind(vehicle="NTNU")


def test_unknown_parameter_is_named_before_any_lookup(store: GraphStore) -> None:
    with pytest.raises(QueryError, match="has no parameter 'colour'"):
        run_select(store, "analyst/vehicle-track", vehicle="NTNU", colour="red")


def test_a_header_may_declare_named_kinds() -> None:
    query = parse_query(
        "# title: T\n# description: D\n# param: who vehicle A vehicle\n# param: m mission? A mission\n"
        "SELECT ?x WHERE { ?x ?who ?m }",
        "test/kinds",
    )
    assert [(p.type, p.optional) for p in query.params] == [("vehicle", False), ("mission", True)]
