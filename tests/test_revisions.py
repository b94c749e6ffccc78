"""mtrr_kg.revisions (the PROV chain walker) and the dependency-order check that uses it."""

from __future__ import annotations

from rdflib import Graph, Literal, URIRef

from mtrr_kg import vocab as V
from mtrr_kg.model import Action
from mtrr_kg.revisions import MAX_CHAIN, standing_versions
from mtrr_kg.validation import cross_vehicle_dependencies
from mtrr_kg.validation.order import dependency_order_checks

EX = "https://example.org/t/"
P = V.PROV


def n(name: str) -> URIRef:
    return URIRef(EX + name)


def test_an_unchanged_action_stands_for_itself() -> None:
    assert standing_versions(Graph(), n("a")) == {n("a")}


def test_an_edited_action_stands_as_its_revisions_transitively() -> None:
    g = Graph()
    g.add((n("a"), P.wasInvalidatedBy, n("change1")))
    g.add((n("b"), P.wasRevisionOf, n("a")))
    g.add((n("c"), P.wasRevisionOf, n("a")))
    g.add((n("b"), P.wasInvalidatedBy, n("change2")))
    g.add((n("b2"), P.wasRevisionOf, n("b")))
    assert standing_versions(g, n("a")) == {n("b2"), n("c")}


def test_a_skipped_action_stands_for_nothing() -> None:
    g = Graph()
    g.add((n("a"), P.wasInvalidatedBy, n("change1")))
    assert standing_versions(g, n("a")) == set()


def test_a_reassigned_action_stands_as_its_copies_not_itself() -> None:
    g = Graph()
    g.add((n("a-copy1"), P.wasDerivedFrom, n("a")))
    g.add((n("a-copy2"), P.wasDerivedFrom, n("a")))
    g.add((n("a-copy2-rev"), P.wasRevisionOf, n("a-copy2")))  # not withdrawn: the copy still stands
    assert standing_versions(g, n("a")) == {n("a-copy1"), n("a-copy2")}


def test_an_overlong_chain_is_cut_not_recursed_forever() -> None:
    g = Graph()
    for i in range(MAX_CHAIN + 5):
        g.add((n(f"v{i + 1}"), P.wasDerivedFrom, n(f"v{i}")))
    assert standing_versions(g, n("v0")) == set()
    short = Graph()
    for i in range(MAX_CHAIN):
        short.add((n(f"v{i + 1}"), P.wasDerivedFrom, n(f"v{i}")))
    assert standing_versions(short, n("v0")) == {n(f"v{MAX_CHAIN}")}


def _high(g: Graph, name: str, vehicle: str, seq: int) -> None:
    g.add((n(name), V.RDF.type, V.HighLevelAction))
    g.add((n(name), V.assignedTo, n(vehicle)))
    g.add((n(name), V.sequence, Literal(seq)))


def _crossed_plan() -> Graph:
    """v1 does A then B, v2 does C then D; A waits for D and C for B: nobody can start."""
    g = Graph()
    _high(g, "A", "v1", 1)
    _high(g, "B", "v1", 2)
    _high(g, "C", "v2", 1)
    _high(g, "D", "v2", 2)
    g.add((n("A"), V.dependsOn, n("D")))
    g.add((n("C"), V.dependsOn, n("B")))
    return g


def test_dependencies_crossing_the_vehicles_order_are_a_deadlock() -> None:
    [result] = dependency_order_checks(_crossed_plan())
    assert str(result.shape).endswith("DependencyOrderAcyclic")
    assert "would wait forever" in result.message
    for name in "ABCD":
        assert f"<{EX}{name}>" in result.message


def test_no_deadlock_when_the_order_allows_it() -> None:
    g = _crossed_plan()
    g.remove((n("C"), V.dependsOn, n("B")))
    assert dependency_order_checks(g) == []


def test_a_cycle_of_depends_on_alone_is_left_to_the_shapes() -> None:
    g = _crossed_plan()
    g.add((n("D"), V.dependsOn, n("A")))
    assert dependency_order_checks(g) == []


def test_a_dependency_on_a_revised_action_waits_for_its_revision() -> None:
    # D was edited into D2, which v2 runs first: A waits for D2, which waits for B after A.
    g = _crossed_plan()
    g.remove((n("C"), V.dependsOn, n("B")))
    g.add((n("D"), P.wasInvalidatedBy, n("change1")))
    g.add((n("D2"), P.wasRevisionOf, n("D")))
    _high(g, "D2", "v2", 0)
    g.add((n("D2"), V.dependsOn, n("B")))
    [result] = dependency_order_checks(g)
    assert f"<{EX}D2>" in result.message
    g.remove((n("D2"), V.dependsOn, n("B")))
    assert dependency_order_checks(g) == []


def _action(iri: str, vehicle: str, *deps: str) -> Action:
    return Action(iri=iri, level="high", task_type="SURVEY", vehicle=vehicle, sequence=1, depends_on=deps)


def test_cross_vehicle_dependencies_are_those_on_another_vehicles_actions() -> None:
    a = _action("a", "v1", "b", "c", "unknown")
    owner = {"a": "v1", "b": "v1", "c": "v2"}
    assert cross_vehicle_dependencies([a, _action("b", "v1")], owner) == [(a, "c")]
