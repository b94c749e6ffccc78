"""Fuzzing plans that *pass validation* (issue 14, item 17): hypothesis varies literals (mission ids,
labels, numbers in every lexical form the datatypes allow), codenames, RDF list shapes and sizes,
and the number of actions; each plan that the shapes accept is started on a fresh station, which must
survive the start (accepted, first task sent, still storing reports) and a restart (the mission
restored active, reports still stored).

``make test`` runs a few examples; ``make reliability`` (MTRR_RELIABILITY=long) runs many more.
"""

from __future__ import annotations

import json
import tempfile
from decimal import Decimal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from rdflib import BNode, Graph, Literal, Namespace
from rdflib.collection import Collection
from rdflib.term import Node

from mtrr_kg import protocol
from mtrr_kg import vocab as V
from mtrr_kg.model import MissionState
from mtrr_kg.station import Station
from mtrr_kg.testing import state_vector
from mtrr_kg.transport import InProcessBus
from mtrr_kg.validation import validate_plan
from tests.reliability import figure, size

STARTS = size(6, 150)
STARTED: list[str] = []

M = Namespace("https://example.org/fuzz/mission/")
F = Namespace("https://example.org/fuzz/fleet/")
AREA = "POLYGON((10.33 63.43, 10.40 63.43, 10.40 63.46, 10.33 63.46, 10.33 63.43))"

# Text MQTT topics and our identifiers allow: no topic separators or wildcards, no NUL or controls,
# no lone surrogates (not UTF-8).
_TEXT = st.characters(exclude_categories=("Cs", "Cc"), exclude_characters="/+#")
codenames = st.text(_TEXT, min_size=1, max_size=24).filter(lambda s: s.strip() == s and s != "")
mission_ids = st.text(_TEXT, min_size=1, max_size=40).filter(lambda s: s.strip() == s and s != "")
labels = st.text(st.characters(exclude_categories=["Cs"]), max_size=60)


@st.composite
def decimals(draw: st.DrawFn, low: float, high: float, *, decimal_only: bool = False) -> Literal:
    """A number in [low, high] as xsd:decimal, xsd:double or xsd:integer (``low`` ≥ 1), in varied
    lexical forms; only xsd:decimal forms with ``decimal_only``."""
    value = draw(st.floats(min_value=low, max_value=high, allow_nan=False, allow_infinity=False))
    forms = (
        ["decimal", "padded"] if decimal_only else ["decimal", "double", "double-exp", "integer", "padded"]
    )
    form = draw(st.sampled_from(forms))
    if form == "double":
        return Literal(value, datatype=V.XSD.double)
    if form == "double-exp":
        return Literal(f"{value:.6E}", datatype=V.XSD.double)
    if form == "integer":
        return Literal(str(int(value)), datatype=V.XSD.integer)
    if form == "padded":
        return Literal(f"+00{Decimal(repr(value)):f}0", datatype=V.XSD.decimal)
    return Literal(Decimal(repr(value)), datatype=V.XSD.decimal)


@st.composite
def list_items(draw: st.DrawFn, depth: int = 0) -> list[Node]:
    """An RDF list's items: literals of several kinds, IRIs, and (one level deep) nested lists."""
    kinds = [
        st.integers(-(10**12), 10**12).map(Literal),
        labels.map(Literal),
        st.booleans().map(Literal),
        st.sampled_from([V.TRANSIT, V.SURVEY, F.nowhere]),
    ]
    items: list[Node] = draw(st.lists(st.one_of(kinds), max_size=draw(st.sampled_from([0, 1, 3, 40]))))
    if depth == 0 and draw(st.booleans()):
        items.append(NestedList(draw(list_items(depth=1))))
    return items


class NestedList(BNode):
    """A marker: a list item that is itself a list (written as one by :func:`add_list`)."""

    items: list[Node]

    def __new__(cls, items: list[Node]) -> NestedList:
        node: NestedList = super().__new__(cls)
        node.items = items
        return node


def add_list(g: Graph, items: list[Node]) -> Node:
    head = BNode()
    Collection(g, head, [add_list(g, i.items) if isinstance(i, NestedList) else i for i in items])
    return head if items else V.RDF.nil


@st.composite
def started_plans(draw: st.DrawFn) -> tuple[str, str, str, str]:
    """(mission id, codename, plan Turtle, fleet Turtle) for a one-vehicle mission."""
    codename = draw(codenames)
    mission_id = draw(mission_ids)
    vehicle = F[f"v{abs(hash(codename)) % 10**8}"]
    fleet = Graph()
    fleet.add((vehicle, V.RDF.type, V.AUV))
    fleet.add((vehicle, V.codename, Literal(codename)))
    fleet.add((vehicle, V.RDFS.label, Literal(draw(labels))))
    fleet.add((vehicle, V.hasCapability, V.OnboardPlanning))
    fleet.add((vehicle, V.hasCapability, V.SideScanSonar))
    fleet.add((vehicle, V.maxDepth, draw(decimals(50, 200, decimal_only=True))))

    g = Graph()
    mission, plan = M["mission"], M["plan"]
    g.add((mission, V.RDF.type, V.Mission))
    g.add((mission, V.missionId, Literal(mission_id)))
    g.add((mission, V.hasPlan, plan))
    g.add((mission, V.assignedVehicle, vehicle))
    area = BNode()
    g.add((mission, V.operatingArea, area))
    g.add((area, V.RDF.type, V.GEO.Geometry))
    g.add((area, V.GEO.asWKT, Literal(AREA, datatype=V.GEO.wktLiteral)))
    if draw(st.booleans()):
        g.add((mission, V.MTRR.note, add_list(g, draw(list_items()))))
    g.add((plan, V.RDF.type, V.MissionPlan))
    n = draw(st.integers(1, 6))
    for i in range(n):
        a = M[f"a{i}"]
        g.add((plan, V.hasAction, a))
        g.add((a, V.RDF.type, V.HighLevelAction))
        g.add((a, V.taskType, draw(st.sampled_from([V.TRANSIT, V.SURVEY]))))
        g.add((a, V.assignedTo, vehicle))
        g.add((a, V.sequence, Literal(i + 1)))
        target = BNode()
        lon = draw(st.floats(10.34, 10.39))
        lat = draw(st.floats(63.44, 63.45))
        g.add((a, V.target, target))
        g.add((target, V.RDF.type, V.GEO.Geometry))
        g.add((target, V.GEO.asWKT, Literal(f"POINT({lon:.5f} {lat:.5f})", datatype=V.GEO.wktLiteral)))
        g.add((a, V.speed, draw(decimals(1, 3))))
        g.add((a, V.depth, draw(decimals(1, 40))))
        if draw(st.booleans()):
            g.add((a, V.RDFS.label, Literal(draw(labels), lang=draw(st.sampled_from(["en", "nb-NO", "pt"])))))
        if i and draw(st.booleans()):
            g.add((a, V.dependsOn, M[f"a{i - 1}"]))
        if draw(st.booleans()):
            g.add((a, V.MTRR.note, add_list(g, draw(list_items()))))
    return mission_id, codename, g.serialize(format="turtle"), fleet.serialize(format="turtle")


def vector(codename: str, n: int) -> dict[str, object]:
    return state_vector(codename, time=f"2026-12-12T10:00:{n:02d}Z", msg_id=f"fuzz-{n}")


def stores_a_vector(station: Station, bus: InProcessBus, codename: str, n: int) -> bool:
    before = station.history.count("state_vectors")
    bus.publish(protocol.state_topic(codename), vector(codename, n), qos=0)
    bus.pump()
    station.manager.flush_intake()
    return station.history.count("state_vectors") == before + 1


@pytest.mark.slow
@settings(
    max_examples=STARTS,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(case=started_plans())
def test_plans_that_pass_validation_start_and_survive_a_restart(case: tuple[str, str, str, str]) -> None:
    mission_id, codename, plan, fleet = case
    report = validate_plan(
        Graph().parse(data=plan, format="turtle"), Graph().parse(data=fleet, format="turtle")
    )
    assume(report.conforms)
    with tempfile.TemporaryDirectory() as tmp:
        bus = InProcessBus()
        tasks: list[bytes] = []
        bus.subscribe(protocol.tasks_topic(codename), lambda _t, p: tasks.append(p), qos=1)
        station = Station.open(bus, data=Path(tmp), threaded_writer=False)
        try:
            result = station.manager.start_mission(plan, fleet)
            assert result.accepted, result.reasons
            bus.pump()
            assert len(tasks) == 1 and json.loads(tasks[0])["mission"] == mission_id
            assert stores_a_vector(station, bus, codename, 1)
        finally:
            station.close()
        # The restart: a new station on the same folder restores the mission and goes on serving.
        station = Station.open(bus, data=Path(tmp), threaded_writer=False)
        try:
            assert station.restored == [mission_id]
            assert station.manager.missions[mission_id].state is MissionState.ACTIVE
            assert stores_a_vector(station, bus, codename, 2)
            [status] = station.manager.status(mission_id)
            assert status["vehicles"][codename]["tasks"] >= 1
        finally:
            station.close()
    STARTED.append(mission_id)


@pytest.mark.slow
def test_figures() -> None:
    # Recorded for `make reliability` (how many fuzzed plans were started and restarted).
    figure("fuzz.started_and_restarted", len(STARTED))
