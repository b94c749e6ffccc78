"""The shapes, case by case: every plan under tests/data/plans/ fails for exactly the constraints its
``# expect:`` header names (with the message fragment given), the example plans behave as documented,
and the fast path of mtrr_kg.validation finds exactly what a standard SHACL engine (pySHACL, SPARQL
constraints included) finds."""

from __future__ import annotations

from pathlib import Path

import pyshacl
import pytest
from rdflib import BNode, Graph, URIRef
from rdflib.namespace import RDFS

from mtrr_kg.plan import local_name, read_rdf
from mtrr_kg.validation import MTRRSH, plan_data_graph, validate_fleet, validate_plan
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
