"""Conformance of the ontology: it parses, HermiT finds it consistent, every mtrr: term the code,
shapes, queries and examples use is declared and documented, and the competency questions answer
as expected on the example data."""

from __future__ import annotations

import json
import re
import tempfile
from datetime import UTC, datetime
from decimal import Decimal
from pathlib import Path
from typing import cast

import pytest
from owlready2 import OwlReadyInconsistentOntologyError, World, sync_reasoner_hermit
from rdflib import BNode, Dataset, Graph, Literal, URIRef
from rdflib.collection import Collection
from rdflib.namespace import OWL, RDF, RDFS
from rdflib.query import ResultRow

from mtrr_kg import vocab
from mtrr_kg.model import (
    EventReport,
    MissionState,
    StateVector,
    Task,
    TaskState,
    TaskStatus,
    TaskStatusReport,
)
from mtrr_kg.store import rdfmap
from tests.conftest import EXAMPLES, REPO

ONTOLOGY = REPO / "ontology"
MTRR_NS = vocab.MTRR_NS
DECLARATIONS = {
    OWL.Class: "class",
    OWL.ObjectProperty: "property",
    OWL.DatatypeProperty: "property",
    OWL.AnnotationProperty: "property",
    OWL.NamedIndividual: "individual",
}


def ontology() -> Graph:
    g = Graph()
    for name in ("mtrr.ttl", "imports.ttl"):
        g.parse(ONTOLOGY / name, format="turtle")
    return g


def declared(g: Graph) -> dict[URIRef, set[str]]:
    out: dict[URIRef, set[str]] = {}
    for cls, kind in DECLARATIONS.items():
        for s in g.subjects(RDF.type, cls):
            if isinstance(s, URIRef):
                out.setdefault(s, set()).add(kind)
    return out


def mtrr_terms_in_text(text: str) -> set[str]:
    """Local names of mtrr: terms in Turtle or SPARQL text, written as CURIEs or full IRIs."""
    curies = re.findall(r"(?<![\w/#:])mtrr:([A-Za-z_][\w-]*)", text)
    full = re.findall(re.escape(MTRR_NS) + r"([A-Za-z_][\w-]*)", text)
    return set(curies) | set(full)


def test_ontology_parses_and_is_one_owl_ontology() -> None:
    g = ontology()
    assert (URIRef("https://w3id.org/mtrr"), RDF.type, OWL.Ontology) in g
    assert len(g) > 500


def _hermit(*extra: Graph) -> World:
    g = ontology()
    for e in extra:
        g += e
    g.remove((None, OWL.imports, None))  # imports.ttl is merged in: nothing to fetch
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mtrr.nt"
        path.write_bytes(g.serialize(format="nt", encoding="utf-8"))
        world = World()
        onto = world.get_ontology(path.as_uri()).load()
        with onto:
            # geo:wktLiteral is not in the OWL 2 datatype map; HermiT must treat it as opaque.
            sync_reasoner_hermit(
                world, infer_property_values=False, debug=0, ignore_unsupported_datatypes=True
            )
    return world


@pytest.mark.long
def test_ontology_with_example_fleet_is_consistent_under_hermit() -> None:
    fleet = Graph().parse(EXAMPLES / "fleet.ttl")
    world = _hermit(fleet)
    assert list(world.inconsistent_classes()) == []
    ntnu = world["https://example.org/trondheim/fleet/NTNU"]
    planning = world[MTRR_NS + "PlanningVehicle"]
    # The defined class is inferred from the capability, not asserted anywhere.
    assert planning in ntnu.INDIRECT_is_a
    assert planning not in world["https://example.org/trondheim/fleet/PORTO1"].INDIRECT_is_a


def _written_by_the_store() -> Graph:
    """Reports and a dispatch as mtrr_kg.store.rdfmap encodes them (the manager's hot path)."""
    t = datetime(2026, 5, 4, 10, 0, tzinfo=UTC)
    vehicle = "https://example.org/trondheim/fleet/NTNU"
    mission = "https://example.org/trondheim/mission/fig4/mission"
    action = "https://example.org/trondheim/mission/fig4/ntnu-h1"
    graph = vocab.mission_graph("fig4")
    sv = StateVector(
        "NTNU", t, 63.44, 10.35, 12.0, 30.0, 1.5, 90.0, "m1", battery=80.0, salinity=34.5, temperature=7.5
    )
    nquads = "".join(
        [
            rdfmap.state_vector_nquads(sv, vehicle, mission, graph),
            rdfmap.status_nquads(
                TaskStatusReport("NTNU", "fig4", action, TaskStatus.RUNNING, t, "m2", 40.0),
                vehicle,
                mission,
                graph,
            ),
            rdfmap.event_nquads(
                EventReport("NTNU", t, "leak", "critical", "water in hull", "m3"), vehicle, mission, graph
            ),
            rdfmap.dispatch_nquads(
                vocab.data_iri("dispatch", "fig4", "1"),
                Task("fig4", action, "TRANSIT", "high", 1),
                vehicle,
                mission,
                t,
                graph,
            ),
        ]
    )
    written = Graph()
    for s, p, o, _ in Dataset().parse(data=nquads, format="nquads").quads():
        written.add((s, p, o))
    # A finished mission's outcome (mtrr_kg/outcome.py), with both ends of the mission.
    from mtrr_kg.outcome import MissionOutcome, VehicleOutcome

    outcome = MissionOutcome.judge(
        "fig4",
        [
            VehicleOutcome("NTNU", vehicle, "COMPLETED", 3, 3),
            VehicleOutcome("MAROB", vehicle[:-4] + "MAROB", "ABORTED", 0, 2),
        ],
    )
    for s, p, o, _ in outcome.quads(mission):
        written.add((s, p, o))
    written.add((URIRef(mission), vocab.missionState, vocab.MISSION_STATES[outcome.state.value]))
    return written


@pytest.mark.long
def test_what_the_manager_writes_is_consistent_with_the_ontology() -> None:
    # The store's encoding of reports and dispatches, an example plan and the fleet together: no node
    # may fall in two disjoint classes (e.g. a dispatch inferred to be an action through a domain).
    written = _written_by_the_store()
    assert len(written) > 30
    world = _hermit(written, Graph().parse(EXAMPLES / "fleet.ttl"), Graph().parse(EXAMPLES / "plan-fig4.ttl"))
    assert list(world.inconsistent_classes()) == []
    node = world[rdfmap.report_node("sv", "NTNU", "m1")]
    assert world["http://www.w3.org/ns/sosa/Observation"] in node.INDIRECT_is_a  # alignment by axiom


def _allowed_datatypes(g: Graph, prop: URIRef) -> set[URIRef] | None:
    rng = g.value(prop, RDFS.range)
    if rng is None:
        return None
    members = g.value(rng, OWL.unionOf)
    if members is None:
        return {URIRef(str(rng))}
    return {URIRef(str(m)) for m in Collection(g, members)}


def test_what_the_manager_writes_fits_the_declared_datatypes() -> None:
    # HermiT, as owlready2 drives it, does not check literals against data ranges, so this is checked
    # here directly: every literal the store writes has a datatype its property's rdfs:range allows.
    g = ontology()
    written = _written_by_the_store()
    checked = 0
    for _, p, o in written:
        if isinstance(o, Literal) and (allowed := _allowed_datatypes(g, URIRef(str(p)))) is not None:
            datatype = o.datatype or vocab.XSD.string
            assert datatype in allowed, f"{p} is written as {datatype}, the ontology allows {allowed}"
            checked += 1
    assert checked > 15


@pytest.mark.long
def test_hermit_detects_a_contradiction() -> None:
    # Guards the test above: with a node both AUV and USV (disjoint), HermiT must say inconsistent.
    bad = Graph()
    node = URIRef("https://example.org/bad/vehicle")
    bad.add((node, RDF.type, vocab.AUV))
    bad.add((node, RDF.type, vocab.USV))
    with pytest.raises(OwlReadyInconsistentOntologyError):
        _hermit(bad)


@pytest.mark.long
def test_legacy_vehicle_is_inferred_when_planning_is_excluded() -> None:
    # LegacyVehicle is the complement of PlanningVehicle within vehicles: a vehicle stated to have
    # exactly its listed capabilities (closed by a cardinality axiom) without a planner is legacy.
    g = Graph()
    node = URIRef("https://example.org/closed/vehicle")
    g.add((node, RDF.type, vocab.AUV))
    g.add((node, vocab.hasCapability, vocab.SideScanSonar))
    restriction = BNode()
    g.add((restriction, RDF.type, OWL.Restriction))
    g.add((restriction, OWL.onProperty, vocab.hasCapability))
    g.add((restriction, OWL.maxCardinality, Literal(1)))
    g.add((node, RDF.type, restriction))
    world = _hermit(g)
    assert world[MTRR_NS + "LegacyVehicle"] in world[str(node)].INDIRECT_is_a


def _used_terms() -> dict[str, set[str]]:
    used: dict[str, set[str]] = {}

    def add(where: str, names: set[str]) -> None:
        for n in names:
            used.setdefault(n, set()).add(where)

    add(
        "mtrr_kg/vocab.py",
        {
            str(v)[len(MTRR_NS) :]
            for v in vars(vocab).values()
            if isinstance(v, URIRef) and str(v).startswith(MTRR_NS)
        },
    )
    for folder in ("shapes", "examples"):
        for path in sorted((REPO / folder).glob("*.ttl")):
            add(f"{folder}/{path.name}", mtrr_terms_in_text(path.read_text()))
    for path in sorted((REPO / "queries").glob("**/*.rq")):
        add(str(path.relative_to(REPO)), mtrr_terms_in_text(path.read_text()))
    # and the library itself: MTRR.term / MTRR["term"] in code, mtrr:term in docstrings
    for path in sorted((REPO / "mtrr_kg").glob("**/*.py")):
        text = path.read_text()
        names = set(re.findall(r"MTRR\.([A-Za-z_]\w*)", text)) | set(
            re.findall(r'MTRR\["([A-Za-z_]\w*)"\]', text)
        )
        add(str(path.relative_to(REPO)), (names | mtrr_terms_in_text(text)) - {"Namespace"})
    return used


def test_every_used_mtrr_term_is_declared() -> None:
    names = {str(t)[len(MTRR_NS) :] for t in declared(ontology()) if str(t).startswith(MTRR_NS)}
    used = _used_terms()
    assert "SURVEY" in used and "OnboardPlanning" in used  # the scan does find terms
    missing = {name: sorted(where) for name, where in used.items() if name not in names}
    assert missing == {}, f"mtrr: terms used but not declared in ontology/mtrr.ttl: {missing}"


def test_every_term_is_declared_once_as_one_kind_and_documented() -> None:
    g = ontology()
    for term, kinds in declared(g).items():
        assert len(kinds) == 1, f"{term} is declared as {kinds}: punning keeps nothing DL here"
        assert g.value(term, RDFS.label) is not None, f"{term} has no rdfs:label"
        assert g.value(term, RDFS.comment) is not None, f"{term} has no rdfs:comment"


def test_every_external_term_the_ontology_uses_is_declared_locally() -> None:
    # No network at run time: every SOSA / PROV / GeoSPARQL / WGS84 term mtrr.ttl relies on is
    # declared in imports.ttl (rdfs:isDefinedBy values are documentation links, not terms).
    main = Graph().parse(ONTOLOGY / "mtrr.ttl")
    imports = Graph().parse(ONTOLOGY / "imports.ttl")
    builtin = (str(OWL), str(RDF), str(RDFS), "http://www.w3.org/2001/XMLSchema#", "https://w3id.org/mtrr")
    used = {
        t
        for s, p, o in main
        if p != RDFS.isDefinedBy
        for t in (s, p, o)
        if isinstance(t, URIRef) and not str(t).startswith(builtin)
    }
    assert used, "the ontology aligns to external terms"
    locally = set(declared(imports)) | set(imports.subjects(RDF.type, RDFS.Datatype))
    assert used - locally == set()


@pytest.mark.parametrize(
    ("child", "parent"),
    [
        (vocab.Vehicle, vocab.SOSA.Platform),
        (vocab.StateVector, vocab.SOSA.Observation),
        (vocab.Report, vocab.PROV.Entity),
        (vocab.MissionRun, vocab.PROV.Activity),
        (vocab.MissionPlan, vocab.PROV.Plan),
        (vocab.InferredEvent, vocab.PROV.Entity),
    ],
)
def test_alignment_is_by_subclass_axiom(child: URIRef, parent: URIRef) -> None:
    assert (child, RDFS.subClassOf, parent) in ontology()


def test_alignment_subproperties() -> None:
    g = ontology()
    assert (vocab.time, RDFS.subPropertyOf, vocab.SOSA.resultTime) in g
    assert (vocab.reportedBy, RDFS.subPropertyOf, vocab.PROV.wasAttributedTo) in g
    assert (vocab.GEO.asWKT, RDFS.range, vocab.GEO.wktLiteral) in g


def test_state_vector_properties_are_direct_datatype_properties() -> None:
    # A state vector stays one node with direct properties (DESIGN.md: about 12-15 triples).
    g = ontology()
    for prop in (
        vocab.latitude,
        vocab.longitude,
        vocab.depth,
        vocab.altitude,
        vocab.speed,
        vocab.heading,
        vocab.battery,
        vocab.salinity,
        vocab.temperature,
        vocab.time,
        vocab.msgId,
    ):
        assert (prop, RDF.type, OWL.DatatypeProperty) in g, prop


def test_lifecycle_individuals_match_the_model_enums() -> None:
    g = ontology()
    assert {str(s)[len(MTRR_NS) :] for s in g.subjects(RDF.type, vocab.TaskStatus)} == {
        s.value for s in TaskStatus
    }
    assert set(vocab.MISSION_STATES) == {s.value for s in MissionState}
    assert set(vocab.TASK_STATES) == {s.value for s in TaskState}
    assert set(g.subjects(RDF.type, vocab.MissionState)) == set(vocab.MISSION_STATES.values())
    assert set(g.subjects(RDF.type, vocab.TaskState)) == set(vocab.TASK_STATES.values())


def test_task_type_requirements_are_data() -> None:
    g = ontology()
    assert (vocab.SURVEY, vocab.requiresCapability, vocab.SideScanSonar) in g
    assert (vocab.HOVER, vocab.requiresVehicleClass, vocab.USV) in g
    types = set(g.subjects(RDF.type, vocab.TaskType))
    assert {vocab.TRANSIT, vocab.SURVEY, vocab.HOVER, vocab.GOTO_WAYPOINT, vocab.FOLLOW_ROW} <= types


# --- Competency questions --------------------------------------------------------------------

COMPETENCY = sorted((REPO / "queries" / "competency").glob("*.rq"))


def _header(text: str) -> dict[str, list[str]]:
    header: dict[str, list[str]] = {}
    key = None
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        m = re.match(r"#\s*(\w+):\s*(.*)", line)
        if m:
            key = m.group(1)
            header.setdefault(key, []).append(m.group(2).strip())
        elif key is not None:
            header[key][-1] += " " + line.lstrip("# ").strip()
    return header


def _py(term: object) -> object:
    if term is None:
        return None
    if isinstance(term, Literal):
        value = term.toPython()
        return float(value) if isinstance(value, Decimal) else value
    return str(term)


def test_there_are_competency_questions() -> None:
    assert len(COMPETENCY) >= 5


@pytest.mark.parametrize("path", COMPETENCY, ids=lambda p: p.stem)
def test_competency_question(path: Path) -> None:
    text = path.read_text()
    header = _header(text)
    for key in ("title", "description", "data", "expect"):
        assert header.get(key), f"{path.name}: header lacks '# {key}:'"
    # The data sits in the named graphs a manager's store keeps it in (docs/queries.md): the
    # ontology graph, the fleet graph, one graph per mission.
    data = Dataset()
    for item in header["data"][0].split():
        if item == "ontology":
            target = data.graph(vocab.ONTOLOGY_GRAPH)
            for triple in ontology():
                target.add(triple)
        elif Path(item).stem == "fleet":
            data.graph(vocab.FLEET_GRAPH).parse(REPO / item)
        else:
            data.graph(vocab.mission_graph(Path(item).stem)).parse(REPO / item)
    bindings = {}
    for bind in header.get("bind", []):
        name, iri = bind.split()
        bindings[name] = URIRef(iri)
    declared_params = {p.split()[0] for p in header.get("param", [])}
    assert set(bindings) <= declared_params, f"{path.name}: binds an undeclared parameter"
    rows = [[_py(v) for v in cast(ResultRow, row)] for row in data.query(text, initBindings=bindings)]
    assert rows == json.loads(header["expect"][0])


def test_docs_list_every_term() -> None:
    text = (REPO / "docs" / "ontology.md").read_text()
    missing = [
        str(t)
        for t in declared(ontology())
        if str(t).startswith(MTRR_NS)
        and f"mtrr:{str(t)[len(MTRR_NS) :]}" not in text
        and f"`{str(t)[len(MTRR_NS) :]}`" not in text
    ]
    assert missing == []
