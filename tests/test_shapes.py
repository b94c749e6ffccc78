"""The shapes, case by case: every plan under tests/data/plans/ fails for exactly the constraints its
``# expect:`` header names (with the message fragment given), the example plans behave as documented,
and the fast path of mtrr_kg.validation finds exactly what a standard SHACL engine (pySHACL, SPARQL
constraints included) finds."""

from __future__ import annotations

from pathlib import Path

import pyshacl
import pytest
from rdflib import BNode, Graph, Literal, URIRef
from rdflib.namespace import RDFS

from mtrr_kg import vocab as V
from mtrr_kg.plan import local_name, read_rdf
from mtrr_kg.validation import MTRRSH, plan_data_graph, validate_fleet, validate_plan
from mtrr_kg.validation.core import run_checks
from mtrr_kg.validation.data import DataGraph
from mtrr_kg.validation.report import Result
from mtrr_kg.validation.shacl import ontology_extract, shapes_of
from mtrr_kg.vocab import SH
from tests.conftest import DATA, EXAMPLES, REPO

PLANS = DATA / "plans"
INVALID = sorted(PLANS.glob("*.ttl"))
VALID = sorted((PLANS / "valid").glob("*.ttl"))


@pytest.fixture(scope="module")
def fleet() -> Graph:
    return read_rdf(EXAMPLES / "fleet.ttl")


def expectations(path: Path) -> list[tuple[str, str]]:
    """``# expect: Constraint | message fragment`` lines of a test plan."""
    out = []
    for line in path.read_text().splitlines():
        if line.startswith("# expect:"):
            constraint, _, fragment = line[len("# expect:") :].partition("|")
            out.append((constraint.strip(), fragment.strip()))
    return out


def test_there_are_invalid_cases() -> None:
    assert len(INVALID) >= 25
    for path in INVALID:
        assert expectations(path), f"{path.name} has no '# expect:' line"


@pytest.mark.parametrize("path", INVALID, ids=lambda p: p.stem)
def test_invalid_plan_fails_for_exactly_the_expected_reasons(path: Path, fleet: Graph) -> None:
    report = validate_plan(read_rdf(path), fleet)
    assert not report.conforms
    expected = expectations(path)
    assert {local_name(p.constraint) for p in report.problems} == {c for c, _ in expected}, report.text()
    for constraint, fragment in expected:
        assert any(
            local_name(p.constraint) == constraint and fragment in p.message for p in report.problems
        ), f"no {constraint} problem says {fragment!r}:\n{report.text()}"


@pytest.mark.parametrize("path", VALID, ids=lambda p: p.stem)
def test_valid_plan_conforms(path: Path, fleet: Graph) -> None:
    report = validate_plan(read_rdf(path), fleet)
    assert report.conforms, report.text()


@pytest.mark.parametrize("name", ["plan-fig4", "plan-relay"])
def test_example_plans_conform_with_the_example_fleet(name: str, fleet: Graph) -> None:
    report = validate_plan(read_rdf(EXAMPLES / f"{name}.ttl"), fleet)
    assert report.conforms, report.text()
    assert report.problems == []


def test_invalid_legacy_example_fails_for_exactly_the_missing_decomposition(fleet: Graph) -> None:
    report = validate_plan(read_rdf(EXAMPLES / "plan-invalid-legacy.ttl"), fleet)
    assert not report.conforms
    assert len(report.problems) == 1
    problem = report.problems[0]
    assert problem.constraint == MTRRSH + "LegacyDecomposed"
    assert problem.action == "https://example.org/trondheim/mission/bad-legacy/a1"
    assert problem.text() == (
        "action https://example.org/trondheim/mission/bad-legacy/a1 (SURVEY, PORTO1): "
        "PORTO1 has no onboard planner and this action has no low-level actions"
    )


def test_the_example_fleet_conforms(fleet: Graph) -> None:
    assert validate_fleet(fleet).conforms


def test_the_mixed_example_fleet_with_a_mavlink_vehicle_conforms() -> None:
    assert validate_fleet(read_rdf(EXAMPLES / "fleet-mixed.ttl")).conforms


FLEET_HEAD = """@prefix mtrr: <https://w3id.org/mtrr#> .
@prefix f: <https://example.org/f/> .
@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .
"""

BAD_FLEETS = {
    "duplicate-codename": (
        'f:a a mtrr:AUV ; mtrr:codename "X" ; mtrr:maxDepth 10.0 .\n'
        'f:b a mtrr:USV ; mtrr:codename "X" ; mtrr:maxDepth 0.0 .',
        "CodenameUnique",
        "codename 'X' is also used by",
    ),
    "two-codenames": (
        'f:a a mtrr:AUV ; mtrr:codename "X", "Y" ; mtrr:maxDepth 10.0 .',
        "VehicleCodename",
        "exactly one mtrr:codename",
    ),
    "no-codename": ("f:a a mtrr:AUV ; mtrr:maxDepth 10.0 .", "VehicleCodename", "exactly one mtrr:codename"),
    "codename-not-string": (
        "f:a a mtrr:AUV ; mtrr:codename 7 ; mtrr:maxDepth 10.0 .",
        "VehicleCodename",
        "a non-empty string",
    ),
    "negative-max-depth": (
        'f:a a mtrr:AUV ; mtrr:codename "X" ; mtrr:maxDepth -1.0 .',
        "VehicleMaxDepth",
        "≥ 0",
    ),
    "max-depth-not-decimal": (
        'f:a a mtrr:AUV ; mtrr:codename "X" ; mtrr:maxDepth "deep" .',
        "VehicleMaxDepth",
        "an xsd:decimal",
    ),
    "mavlink-system-id-out-of-range": (
        'f:a a mtrr:USV ; mtrr:codename "X" ; mtrr:maxDepth 0.0 ; mtrr:mavlinkSystemId 256 .',
        "VehicleMavlinkSystemId",
        "from 1 to 255",
    ),
    "mavlink-system-id-not-integer": (
        'f:a a mtrr:USV ; mtrr:codename "X" ; mtrr:maxDepth 0.0 ; mtrr:mavlinkSystemId "one" .',
        "VehicleMavlinkSystemId",
        "xsd:integer from 1 to 255",
    ),
    "two-mavlink-system-ids": (
        'f:a a mtrr:USV ; mtrr:codename "X" ; mtrr:maxDepth 0.0 ; mtrr:mavlinkSystemId 1, 2 .',
        "VehicleMavlinkSystemId",
        "at most one",
    ),
    "unknown-capability": (
        'f:a a mtrr:AUV ; mtrr:codename "X" ; mtrr:maxDepth 10.0 ; mtrr:hasCapability mtrr:Teleportation .',
        "VehicleCapability",
        "mtrr:Capability individual",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_FLEETS))
def test_invalid_fleet(case: str) -> None:
    body, constraint, fragment = BAD_FLEETS[case]
    report = validate_fleet(read_rdf(FLEET_HEAD + body, name=case))
    assert not report.conforms
    assert {local_name(p.constraint) for p in report.problems} == {constraint}, report.text()
    assert all(fragment in p.message for p in report.problems), report.text()
    assert all(p.kind == "vehicle" for p in report.problems)


# --- The fast path agrees with a standard engine --------------------------------------------


def _full_shapes() -> Graph:
    g = Graph()
    for name in ("plan.ttl", "fleet.ttl"):
        g.parse(REPO / "shapes" / name)
    return g


def _result_keys(report: Graph) -> set[tuple[str, str, str]]:
    keys = set()
    for r in report.subjects(None, SH.ValidationResult):
        source = report.value(r, SH.sourceConstraint) or report.value(r, SH.sourceShape)
        value = report.value(r, SH.value)
        # Blank nodes (geometries) are relabelled between graphs: compare them as "a blank node".
        shown = "bnode" if isinstance(value, BNode) else str(value)
        keys.add((str(report.value(r, SH.focusNode)), str(source), shown))
    return keys


@pytest.mark.long
@pytest.mark.parametrize(
    "path",
    [*INVALID, *VALID, EXAMPLES / "plan-invalid-legacy.ttl", EXAMPLES / "plan-relay.ttl"],
    ids=lambda p: p.stem,
)
def test_fast_path_matches_pyshacl(path: Path, fleet: Graph) -> None:
    plan = read_rdf(path)
    ours = validate_plan(plan, fleet)
    code_checks = {
        str(r)
        for r in ours.graph.objects(None, SH.sourceShape)
        if str(r).startswith(MTRRSH)
        and local_name(str(r)) in {"WktParses", "TargetInOperatingArea", "PlanHasMission"}
    }
    _, reference, _ = pyshacl.validate(
        plan_data_graph(plan, fleet), shacl_graph=_full_shapes(), inference="none"
    )
    mine = {k for k in _result_keys(ours.graph) if k[1] not in code_checks}
    assert mine == _result_keys(reference)


def test_sparql_constraints_fit_the_fast_path() -> None:
    # mtrr_kg.validation runs sh:sparql constraints itself; it supports named constraints with one
    # sh:select that projects $this and one sh:message, on shapes targeted by class.
    shapes = _full_shapes()
    constraints = list(shapes.subject_objects(SH.sparql))
    assert len(constraints) >= 10
    for shape, constraint in constraints:
        assert isinstance(constraint, URIRef), f"{shape}: anonymous SPARQL constraint"
        assert list(shapes.objects(shape, SH.targetClass)), f"{shape}: not targeted by class"
        [select] = shapes.objects(constraint, SH.select)
        projection = str(select).split("WHERE")[0]
        assert "$this" in projection, f"{constraint}: does not project $this"
        assert len(list(shapes.objects(constraint, SH.message))) == 1, f"{constraint}: needs one sh:message"
        assert shapes.value(constraint, RDFS.comment) is not None, f"{constraint}: undocumented"


# --- The compiled property shapes (mtrr_kg/validation/core.py) -----------------------------------


def test_every_plan_property_shape_is_compiled() -> None:
    # What keeps a start fast and a large one linear: no property shape is left to pySHACL's
    # per-focus-node evaluation (and its fixed cost of a few milliseconds per run).
    shapes = shapes_of(("plan.ttl", "fleet.ttl"))
    compiled = {local_name(str(c.shape)) for c in shapes.compiled}
    shipped = _full_shapes()
    assert {local_name(str(p)) for p in shipped.objects(None, SH.property)} == compiled
    assert shapes.core is None


def _keys(results: list[Result]) -> set[tuple[str, ...]]:
    return {
        (str(r.focus), str(r.shape), str(r.component), str(r.path), str(r.value), r.message, str(r.severity))
        for r in results
    }


@pytest.mark.long
@pytest.mark.parametrize("path", [*INVALID, *VALID], ids=lambda p: p.stem)
def test_compiled_shapes_give_exactly_pyshacls_results(path: Path, fleet: Graph) -> None:
    # Every field of every result, not only focus and source: component, path, value, message.
    plan = read_rdf(path)
    shapes = shapes_of(("plan.ttl", "fleet.ttl"))
    ours = run_checks(DataGraph([plan, fleet], ontology_extract()), shapes.compiled)
    only = _full_shapes()
    only.remove((None, SH.sparql, None))
    compiled = {c.shape for c in shapes.compiled}
    for node_shape, prop in list(only.subject_objects(SH.property)):
        if prop not in compiled:
            only.remove((node_shape, SH.property, prop))
    assert _same_as_pyshacl(ours, plan_data_graph(plan, fleet), only)


@pytest.mark.long
@pytest.mark.parametrize("case", sorted(BAD_FLEETS))
def test_compiled_fleet_shapes_give_exactly_pyshacls_results(case: str) -> None:
    # The fleet's ranges (minInclusive, maxExclusive "INF"), pattern, lengths and node kinds.
    bad = read_rdf(FLEET_HEAD + BAD_FLEETS[case][0], name=case)
    shapes = shapes_of(("fleet.ttl",))
    ours = run_checks(DataGraph([bad], ontology_extract()), shapes.compiled)
    only = Graph().parse(REPO / "shapes" / "fleet.ttl")
    only.remove((None, SH.sparql, None))
    data = Graph()
    data += ontology_extract()
    data += bad
    assert _same_as_pyshacl(ours, data, only)


def _same_as_pyshacl(ours: list[Result], data: Graph, shapes: Graph) -> bool:
    _, report, _ = pyshacl.validate(data, shacl_graph=shapes, inference="none")
    reference = [
        Result(
            focus=report.value(r, SH.focusNode),
            message=str(report.value(r, SH.resultMessage)),
            shape=report.value(r, SH.sourceShape),
            constraint=None,
            component=report.value(r, SH.sourceConstraintComponent),
            severity=report.value(r, SH.resultSeverity),
            path=report.value(r, SH.resultPath),
            value=report.value(r, SH.value),
        )
        for r in report.subjects(None, SH.ValidationResult)
    ]
    return _keys(ours) == _keys(reference) and len(ours) == len(reference)


def test_a_wrong_datatype_and_an_empty_id_are_found_by_the_compiled_shapes(fleet: Graph) -> None:
    plan = read_rdf(EXAMPLES / "plan-fig4.ttl")
    mission = next(plan.subjects(V.RDF.type, V.Mission))
    action = next(plan.subjects(V.RDF.type, V.HighLevelAction))
    plan.set((mission, V.missionId, Literal("")))
    plan.set(
        (action, V.sequence, Literal("1.5", datatype=URIRef("http://www.w3.org/2001/XMLSchema#integer")))
    )  # ill-typed
    found = {
        (local_name(str(r.shape)), local_name(str(r.component)))
        for r in run_checks(
            DataGraph([plan, fleet], ontology_extract()), shapes_of(("plan.ttl", "fleet.ttl")).compiled
        )
    }
    assert found == {
        ("MissionId", "MinLengthConstraintComponent"),
        ("ActionSequence", "DatatypeConstraintComponent"),
    }


def test_the_union_view_holds_each_triple_once_and_is_read_only(fleet: Graph) -> None:
    plan = read_rdf(EXAMPLES / "plan-fig4.ttl")
    view = DataGraph([plan, fleet, fleet], ontology_extract()).graph
    copy = plan_data_graph(plan, fleet)
    assert len(view) == len(copy) == len(set(view))
    assert set(view) == set(copy)
    vehicle = next(fleet.subjects(V.RDF.type, None))
    assert set(view.objects(vehicle, None)) == set(copy.objects(vehicle, None))
    with pytest.raises(TypeError):
        view.add((vehicle, V.codename, Literal("X")))
