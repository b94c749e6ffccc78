"""Capability reasoning: vehicle classes derived from the ontology's axioms, stored with the fleet
and read by the dispatch query."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from rdflib import Graph, Namespace, URIRef

from mtrr_kg import vocab
from mtrr_kg.reasoning import available_reasoner, vehicle_classes, vehicle_module
from mtrr_kg.testing import manager_rig
from tests.conftest import EXAMPLES

F = Namespace("https://example.org/trondheim/fleet/")
REASONERS = ["owlrl", *(["reasonable"] if available_reasoner() == "reasonable" else [])]


def _fleet() -> Graph:
    g = Graph()
    g.parse(EXAMPLES / "fleet.ttl")
    return g


def _types(triples: Graph, cls: URIRef) -> set[str]:
    return {str(s).rsplit("/", 1)[-1] for s in triples.subjects(vocab.RDF.type, cls)}


def test_vehicle_module_holds_the_planning_vehicle_axiom_and_little_else() -> None:
    module = vehicle_module()
    assert (vocab.PlanningVehicle, vocab.OWL.equivalentClass, None) in module
    assert (vocab.AUV, vocab.RDFS.subClassOf, vocab.Vehicle) in module
    assert (vocab.Mission, None, None) not in module
    assert len(module) < 60


@pytest.mark.parametrize("reasoner", REASONERS)
def test_planning_vehicles_are_the_ones_with_an_onboard_planner(reasoner: str) -> None:
    fleet = _fleet()
    derived = vehicle_classes(fleet, reasoner=reasoner)  # type: ignore[arg-type]
    assert _types(derived, vocab.PlanningVehicle) == {"NTNU", "MAROB"}
    assert _types(derived, vocab.Vehicle) == {"NTNU", "MAROB", "PORTO1", "PORTO2"}
    assert not any(p != vocab.RDF.type for _, p, _ in derived)
    assert not any(o == vocab.OWL.Thing for o in derived.objects())
    assert len(fleet) == len(_fleet())  # the input is not modified


@pytest.mark.parametrize("reasoner", REASONERS)
def test_a_capability_added_makes_a_planning_vehicle(reasoner: str) -> None:
    fleet = _fleet()
    fleet.add((F.PORTO1, vocab.hasCapability, vocab.OnboardPlanning))
    assert "PORTO1" in _types(vehicle_classes(fleet, reasoner=reasoner), vocab.PlanningVehicle)  # type: ignore[arg-type]


def test_a_fleets_own_subclass_axiom_is_reasoned_with() -> None:
    fleet = _fleet()
    ex = Namespace("https://example.org/classes#")
    fleet.add((ex.PlannerAUV, vocab.RDFS.subClassOf, vocab.PlanningVehicle))
    fleet.add((F.PORTO2, vocab.RDF.type, ex.PlannerAUV))
    derived = vehicle_classes(fleet)
    assert "PORTO2" in _types(derived, vocab.PlanningVehicle)


def test_reasoning_cost_is_bounded() -> None:
    fleet = _fleet()
    vehicle_classes(fleet)
    started = time.perf_counter()
    vehicle_classes(fleet)
    assert time.perf_counter() - started < 2.0  # owlrl ~0.2 s, reasonable ~5 ms on the dev machine


def test_the_manager_stores_derived_classes_and_dispatch_reads_them(tmp_path: Path) -> None:
    """PORTO2 is given no onboard-planning capability, only a class the fleet declares a subclass of
    mtrr:PlanningVehicle: only reasoning can make it receive the high-level actions."""
    fleet = _fleet()
    ex = Namespace("https://example.org/classes#")
    fleet.add((ex.PlannerAUV, vocab.RDF.type, vocab.OWL.Class))
    fleet.add((ex.PlannerAUV, vocab.RDFS.subClassOf, vocab.PlanningVehicle))
    fleet.add((F.PORTO2, vocab.RDF.type, ex.PlannerAUV))
    assert (F.PORTO2, vocab.hasCapability, vocab.OnboardPlanning) not in fleet
    with manager_rig(tmp_path) as rig:
        graph, bus, vehicles, manager = rig.graph, rig.bus, rig.fleet, rig.manager
        result = manager.start_mission(EXAMPLES / "plan-fig4.ttl", fleet)
        bus.pump()
        assert result.accepted, result.explain()
        assert graph.ask(
            "ASK { GRAPH ?g { ?v a ?c } }",
            {"g": vocab.FLEET_GRAPH, "v": F.PORTO2, "c": vocab.PlanningVehicle},
        )
        levels = {vv.codename: vv.level for vv in manager.missions["fig4"].vehicles.values()}
        assert levels == {"NTNU": "high", "PORTO1": "low", "PORTO2": "high"}
        assert vehicles["PORTO2"].tasks[0]["level"] == "high"
