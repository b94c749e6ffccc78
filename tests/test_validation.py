"""validate_plan / validate_fleet as the manager calls them: preconditions, explanations, renderers,
and the time budget."""

from __future__ import annotations

import json

import pytest
from rdflib import Graph, Literal, Namespace, URIRef
from rdflib.compare import isomorphic

from benchmarks.bench_validation import build_plan
from mtrr_kg import vocab as V
from mtrr_kg.plan import read_rdf
from mtrr_kg.validation import MTRRSH, PreconditionState, Problem, validate_plan
from tests.conftest import DATA, EXAMPLES, REPO

NTNU = "https://example.org/trondheim/fleet/NTNU"
PORTO1 = "https://example.org/trondheim/fleet/PORTO1"


@pytest.fixture(scope="module")
def fleet() -> Graph:
    return read_rdf(EXAMPLES / "fleet.ttl")


@pytest.fixture(scope="module")
def fig4() -> Graph:
    return read_rdf(EXAMPLES / "plan-fig4.ttl")


def test_used_mission_id_is_reported(fig4: Graph, fleet: Graph) -> None:
    report = validate_plan(
        fig4, fleet, state=PreconditionState(used_mission_ids=frozenset({"fig4", "other"}))
    )
    assert not report.conforms
    [problem] = report.problems
    assert problem.message == "mission id 'fig4' is already used"
    assert problem.kind == "mission" and problem.mission_id == "fig4"
    assert problem.constraint == MTRRSH + "MissionIdUnused"


def test_busy_vehicle_is_reported(fig4: Graph, fleet: Graph) -> None:
    state = PreconditionState(busy_vehicles={PORTO1: "x", "https://example.org/elsewhere": "y"})
    report = validate_plan(fig4, fleet, state=state)
    [problem] = report.problems
    assert problem.message == "vehicle PORTO1 is busy in active mission 'x'"
    assert problem.focus == PORTO1 and problem.vehicle == "PORTO1"


def test_free_state_conforms(fig4: Graph, fleet: Graph) -> None:
    state = PreconditionState(used_mission_ids=frozenset({"relay"}), busy_vehicles={"urn:other": "relay"})
    assert validate_plan(fig4, fleet, state=state).conforms


def test_precondition_results_are_in_the_shacl_graph(fig4: Graph, fleet: Graph) -> None:
    report = validate_plan(fig4, fleet, state=PreconditionState(busy_vehicles={NTNU: "x"}))
    results = list(report.graph.subjects(V.RDF.type, V.SH.ValidationResult))
    assert len(results) == 1
    assert report.graph.value(results[0], V.SH.focusNode) == URIRef(NTNU)
    assert report.graph.value(results[0], V.SH.resultSeverity) == V.SH.Violation
    [conforms] = report.graph.objects(None, V.SH.conforms)
    assert conforms == Literal(False)


def test_validation_does_not_modify_its_inputs(fig4: Graph, fleet: Graph) -> None:
    before_plan, before_fleet = Graph(), Graph()
    before_plan += fig4
    before_fleet += fleet
    validate_plan(fig4, fleet, state=PreconditionState(busy_vehicles={NTNU: "x"}))
    assert isomorphic(before_plan, fig4) and isomorphic(before_fleet, fleet)


def test_without_a_fleet_undescribed_vehicles_are_reported(fig4: Graph) -> None:
    report = validate_plan(fig4)
    assert not report.conforms
    assert all("described in the fleet" in p.message for p in report.problems)
    # one per assigned vehicle of the mission, one per action
    assert len(report.problems) == 3 + 33


def test_a_plan_that_describes_its_own_fleet_validates_alone(fleet: Graph) -> None:
    combined = Graph()
    combined += fleet
    combined += read_rdf(EXAMPLES / "plan-relay.ttl")
    assert validate_plan(combined).conforms


def test_text_renderer(fleet: Graph) -> None:
    report = validate_plan(read_rdf(DATA / "plans" / "too-deep.ttl"), fleet)
    assert report.text() == (
        "conforms: no (1 problem)\n"
        "- action https://example.org/test/mission/too-deep/a1 (TRANSIT, NTNU): "
        "requested depth 120 m exceeds the maximum depth of NTNU, 100 m"
    )
    assert validate_plan(read_rdf(EXAMPLES / "plan-relay.ttl"), fleet).text() == "conforms: yes"


def test_core_results_name_the_property_and_value(fleet: Graph) -> None:
    report = validate_plan(read_rdf(DATA / "plans" / "unknown-task-type.ttl"), fleet)
    [problem] = report.problems
    assert problem.path == V.MTRR_NS + "taskType"
    assert problem.value == V.MTRR_NS + "DANCE"
    assert problem.text().endswith("[value https://w3id.org/mtrr#DANCE]")
    assert problem.task_type == "DANCE" and problem.vehicle == "NTNU"


def test_json_renderer(fleet: Graph) -> None:
    report = validate_plan(read_rdf(EXAMPLES / "plan-invalid-legacy.ttl"), fleet)
    data = json.loads(report.to_json())
    assert data["conforms"] is False
    [problem] = data["problems"]
    assert problem["action"] == "https://example.org/trondheim/mission/bad-legacy/a1"
    assert problem["vehicle"] == "PORTO1" and problem["task_type"] == "SURVEY"
    assert problem["constraint"] == MTRRSH + "LegacyDecomposed"
    assert problem["text"].startswith(
        "action https://example.org/trondheim/mission/bad-legacy/a1 (SURVEY, PORTO1)"
    )


def test_turtle_renderer_is_a_shacl_report(fleet: Graph) -> None:
    report = validate_plan(read_rdf(DATA / "plans" / "duplicate-sequence.ttl"), fleet)
    g = Graph().parse(data=report.to_turtle(), format="turtle")
    assert len(list(g.subjects(V.RDF.type, V.SH.ValidationReport))) == 1
    # Two actions share a sequence: the second is reported against the first (one result per clash).
    assert len(list(g.subjects(V.RDF.type, V.SH.ValidationResult))) == len(report.problems) == 1
    assert set(g.objects(None, V.SH.sourceConstraint)) == {URIRef(MTRRSH + "SequenceUnique")}


def test_problems_are_sorted_and_stable(fleet: Graph) -> None:
    plan = read_rdf(DATA / "plans" / "dependency-cycle.ttl")
    first = validate_plan(plan, fleet).problems
    assert first == validate_plan(plan, fleet).problems
    assert [p.focus for p in first] == sorted(p.focus for p in first)


def test_problem_subject_forms() -> None:
    p = Problem(focus="urn:v", message="x", constraint="c", kind="vehicle", vehicle="V1")
    assert p.text() == "vehicle V1 (urn:v): x"
    m = Problem(focus="urn:m", message="x", constraint="c", kind="mission", mission_id="m1")
    assert m.text() == "mission urn:m ('m1'): x"


def test_62_action_plan_validates_and_sparql_constraints_run_once_per_mission(fleet: Graph) -> None:
    # Speed is measured by benchmarks/bench_validation.py, never asserted here. What keeps it is
    # structural: SPARQL constraints re-parse their query per focus node in pySHACL, so every one must
    # hang on a shape whose only target is the mission node (one focus), never on the actions.
    plan = build_plan(62)
    assert len(set(plan.objects(None, V.hasAction))) == 62
    assert validate_plan(plan, fleet).conforms
    shapes = Graph().parse(REPO / "shapes" / "plan.ttl")
    sh = Namespace("http://www.w3.org/ns/shacl#")
    holders = set(shapes.subjects(sh.sparql, None))
    assert holders, "the plan shapes are expected to use SPARQL constraints"
    for shape in holders:
        assert set(shapes.objects(shape, sh.targetClass)) == {V.Mission}, shape
