"""Incremental event rules (mtrr_kg.rule_changes): over random sequences of state vectors, reports,
dispatches, completions and clock steps, an engine that reads only what changed raises and clears
exactly the events a full evaluation does, at the same evaluations."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from rdflib import Literal, URIRef

from mtrr_kg import vocab
from mtrr_kg.errors import QueryError
from mtrr_kg.fleet import VirtualVehicle, build_virtual_vehicles
from mtrr_kg.inference import EventChange, InferenceConfig, InferenceEngine, MissionScope
from mtrr_kg.model import Action, Mission, Vehicle
from mtrr_kg.queries import load_query
from mtrr_kg.rule_changes import ChangeTracker, bound_rule, restricted
from mtrr_kg.store.base import GraphStore, Quad
from mtrr_kg.store.graph import open_graph_store

T0 = datetime(2026, 3, 1, 8, 0, tzinfo=UTC)
MID = "rules-delta"
F = "https://example.org/test/delta/fleet/"
P = "https://example.org/test/delta/plan/"
AREA = "POLYGON((10.30 63.40, 10.45 63.40, 10.45 63.48, 10.30 63.48, 10.30 63.40))"
N = 4
MG = vocab.mission_graph(MID)
FG = vocab.FLEET_GRAPH
_MOVE = """PREFIX mtrr: <https://w3id.org/mtrr#>
DELETE { GRAPH ?fg { ?v mtrr:currentState ?old } } INSERT { GRAPH ?fg { ?v mtrr:currentState ?new } }
WHERE { OPTIONAL { GRAPH ?fg { ?v mtrr:currentState ?old } } }"""
_STATE = """PREFIX mtrr: <https://w3id.org/mtrr#>
DELETE { GRAPH ?g { ?a mtrr:taskState ?old } } INSERT { GRAPH ?g { ?a mtrr:taskState ?new } }
WHERE { OPTIONAL { GRAPH ?g { ?a mtrr:taskState ?old } } }"""


def _wkt(text: str) -> Literal:
    return Literal(text, datatype=vocab.GEO.wktLiteral)


def _setup(graph: GraphStore) -> tuple[Mission, dict[str, VirtualVehicle]]:
    m, plan = URIRef(P + "mission"), URIRef(P + "plan")
    quads: list[Quad] = [
        (m, vocab.RDF.type, vocab.Mission, MG),
        (m, vocab.missionId, Literal(MID), MG),
        (m, vocab.hasPlan, plan, MG),
        (m, vocab.operatingArea, URIRef(P + "area"), MG),
        (URIRef(P + "area"), vocab.GEO.asWKT, _wkt(AREA), MG),
        (plan, vocab.RDF.type, vocab.MissionPlan, MG),
    ]
    vehicles: dict[str, Vehicle] = {}
    actions = []
    for i in range(N):
        code = f"D{i}"
        v = URIRef(F + code)
        vehicles[str(v)] = Vehicle(str(v), code, "AUV")
        quads += [
            (v, vocab.RDF.type, vocab.AUV, FG),
            (v, vocab.RDF.type, vocab.PlanningVehicle, FG),
            (v, vocab.codename, Literal(code), FG),
            (v, vocab.maxDepth, Literal("50", datatype=vocab.XSD.decimal), FG),
            (v, vocab.hasCapability, vocab.OnboardPlanning, FG),
            (m, vocab.assignedVehicle, v, MG),
        ]
        if i % 2:  # own thresholds for half the fleet: the rules read them from the fleet graph
            quads += [
                (v, vocab.batteryThreshold, Literal(40.0), FG),
                (v, vocab.contactTimeout, Literal(30.0), FG),
            ]
        for seq in (1, 2, 3):
            a, target = URIRef(f"{P}{code}-t{seq}"), URIRef(f"{P}{code}-t{seq}-target")
            point = f"POINT(10.3{seq} 63.44)"
            quads += [
                (plan, vocab.hasAction, a, MG),
                (a, vocab.RDF.type, vocab.HighLevelAction, MG),
                (a, vocab.taskType, vocab.TRANSIT, MG),
                (a, vocab.assignedTo, v, MG),
                (a, vocab.sequence, Literal(seq), MG),
                (a, vocab.speed, Literal("2.0", datatype=vocab.XSD.decimal), MG),
                (a, vocab.target, target, MG),
                (target, vocab.GEO.asWKT, _wkt(point), MG),
            ]
            actions.append(Action(str(a), "high", "TRANSIT", str(v), seq, target_wkt=point, speed=2.0))
    graph.add(quads)
    mission = Mission(str(m), MID, str(plan), tuple(vehicles), tuple(actions), "POINT(10.35 63.44)", AREA)
    return mission, build_virtual_vehicles(graph, MID, vehicles)


vector = st.tuples(
    st.just("vector"),
    st.integers(0, N - 1),
    st.floats(5, 100),  # battery
    st.floats(0, 80),  # depth (max 50)
    st.floats(30, 36),  # salinity (background 33 ± 1)
    st.floats(63.38, 63.50),  # latitude (area 63.40–63.48)
    st.booleans(),  # written to the graph one evaluation late (the writer lags the intake)
)
step = st.one_of(
    vector,
    st.tuples(st.just("advance"), st.integers(0, 400)),
    st.tuples(st.just("dispatch"), st.integers(0, N - 1)),
    st.tuples(st.just("complete"), st.integers(0, N - 1)),
    st.tuples(st.just("fail"), st.integers(0, N - 1)),
    st.tuples(st.just("critical"), st.integers(0, N - 1)),
    st.tuples(st.just("silent-vector"), st.integers(0, N - 1)),
    st.just(("evaluate",)),
)


def _key(change: EventChange) -> tuple[object, ...]:
    e = change.event
    return (change.kind, e.cls, e.vehicle, e.time, e.cleared, e.description, e.evidence, change.reason)


class World:
    """One mission, its vehicles' arrival times and graph, driven step by step."""

    def __init__(self) -> None:
        self.graph = open_graph_store("memory:")
        self.mission, self.vvs = _setup(self.graph)
        self.iris = list(self.vvs)
        self.now = T0
        self.heard: dict[str, datetime] = {}
        self.late: list[tuple[str, tuple[float, float, float, float]]] = []
        self.n = 0
        cfg = InferenceConfig(contact_timeout=120.0)
        self.full = InferenceEngine(self.graph, cfg, incremental=False)
        self.fast = InferenceEngine(self.graph, cfg)
        self.full.load()
        self.fast.load()

    def _write_vector(self, iri: str, values: tuple[float, float, float, float]) -> None:
        self.n += 1
        sv = URIRef(f"{P}sv{self.n}")
        battery, depth, salinity, lat = values
        self.graph.add(
            [
                (sv, vocab.RDF.type, vocab.StateVector, MG),
                (sv, vocab.time, Literal(self.now), MG),
                (sv, vocab.battery, Literal(battery), MG),
                (sv, vocab.depth, Literal(depth), MG),
                (sv, vocab.salinity, Literal(salinity), MG),
                (sv, vocab.latitude, Literal(lat), MG),
                (sv, vocab.longitude, Literal(10.35), MG),
            ]
        )
        self.graph.update(_MOVE, {"fg": FG, "v": URIRef(iri), "new": sv})

    def _set_state(self, action: str, state: URIRef) -> None:
        self.graph.update(_STATE, {"g": MG, "a": URIRef(action), "new": state})

    def apply(self, op: tuple[object, ...]) -> list[list[tuple[object, ...]]] | None:
        kind = op[0]
        if kind in ("vector", "silent-vector"):
            iri = self.iris[int(op[1])]  # type: ignore[call-overload]
            values = (
                tuple(float(x) for x in op[2:6])  # type: ignore[arg-type]
                if kind == "vector"
                else (90.0, 10.0, 33.0, 63.44)
            )
            self.heard[iri] = self.now
            if kind == "vector" and op[6]:
                self.late.append((iri, values))  # type: ignore[arg-type]
            else:
                self._write_vector(iri, values)  # type: ignore[arg-type]
        elif kind == "advance":
            # The writer catches up before the clock moves on (within the settle time of an arrival);
            # an evaluation at the arrival's own time may still have missed the vector.
            self._catch_up()
            self.now += timedelta(seconds=int(op[1]))  # type: ignore[call-overload]
        elif kind in ("dispatch", "complete", "fail"):
            iri = self.iris[int(op[1])]  # type: ignore[call-overload]
            vv = self.vvs[iri]
            if kind == "dispatch" and vv.pending_dispatch() is not None:
                task = vv.mark_dispatched()
                self.n += 1
                d = URIRef(f"{P}dispatch{self.n}")
                self.graph.add(
                    [
                        (d, vocab.dispatchedAction, URIRef(task.task), MG),
                        (d, vocab.dispatchedTo, URIRef(iri), MG),
                        (d, vocab.time, Literal(self.now), MG),
                    ]
                )
                self._set_state(task.task, vocab.TaskDispatched)
            elif kind == "complete" and vv.dispatched:
                cur = vv.current()
                assert cur is not None
                vv.complete_current()
                self.heard[iri] = self.now
                self._set_state(cur.task, vocab.TaskCompleted)
            elif kind == "fail" and vv.dispatched:
                cur = vv.current()
                assert cur is not None
                self.n += 1
                r = URIRef(f"{P}report{self.n}")
                self.graph.add(
                    [
                        (r, vocab.RDF.type, vocab.TaskStatusReport, MG),
                        (r, vocab.status, vocab.FAILED, MG),
                        (r, vocab.reportedBy, URIRef(iri), MG),
                        (r, vocab.aboutAction, URIRef(cur.task), MG),
                    ]
                )
                self.heard[iri] = self.now
        elif kind == "critical":  # a vehicle's event report: no task moves, only the arrival tells
            iri = self.iris[int(op[1])]  # type: ignore[call-overload]
            self.n += 1
            r = URIRef(f"{P}event{self.n}")
            self.graph.add(
                [
                    (r, vocab.RDF.type, vocab.VehicleEventReport, MG),
                    (r, vocab.severity, Literal("critical"), MG),
                    (r, vocab.reportedBy, URIRef(iri), MG),
                    (r, vocab.eventType, Literal("LEAK"), MG),
                ]
            )
            self.heard[iri] = self.now
        else:
            scope = MissionScope(self.mission, dict(self.vvs), heard=dict(self.heard))
            full = [_key(c) for c in self.full.evaluate([scope], self.now)]
            fast = [_key(c) for c in self.fast.evaluate([scope], self.now)]
            self._catch_up()
            return [full, fast]
        return None

    def _catch_up(self) -> None:
        for iri, values in self.late:
            self._write_vector(iri, values)
        self.late.clear()


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(step, min_size=1, max_size=30))
def test_incremental_rules_give_the_events_of_a_full_evaluation(steps: list[tuple[object, ...]]) -> None:
    world = World()
    raised = 0
    for op in [*steps, ("evaluate",), ("advance", 1), ("evaluate",)]:
        result = world.apply(op)
        if result is not None:
            full, fast = result
            assert fast == full
            raised += sum(1 for k in full if k[0] == "raised")
    assert world.fast.open == world.full.open
    event(f"events raised: {min(raised, 3)}{'+' if raised >= 3 else ''}")  # --hypothesis-show-statistics


def test_an_unchanged_fleet_is_not_read_again() -> None:
    """Between two evaluations with no arrival, the state rules read no vehicle (only the clock rules
    run, on what was kept), and a vector arriving later is read: its condition is raised."""
    world = World()
    iri = world.iris[0]
    for i in world.iris:
        world.apply(("silent-vector", world.iris.index(i)))
    world.apply(("advance", 10))
    world.apply(("evaluate",))
    tracker = world.fast._changes
    scope = MissionScope(world.mission, dict(world.vvs), heard=dict(world.heard))
    assert tracker.dirty(MID, scope.vehicles, scope.heard, world.now).vehicles == frozenset()
    world.apply(("advance", 1))
    world.apply(("vector", 0, 10.0, 10.0, 33.0, 63.44, False))  # battery 10 % < 20 %
    result = world.apply(("evaluate",))
    assert result is not None
    assert [(k[0], k[1], k[2]) for k in result[1]] == [("raised", "LowBattery", "D0")]
    assert world.fast.timing.per_rule.keys() >= {"low-battery", "positions"}
    assert iri in world.heard


def test_without_arrival_times_every_vehicle_is_read() -> None:
    tracker = ChangeTracker()
    world = World()
    first = tracker.dirty(MID, world.vvs, None, T0)
    again = tracker.dirty(MID, world.vvs, None, T0 + timedelta(seconds=60))
    assert first.vehicles == again.vehicles == frozenset(world.vvs)


def test_a_recent_arrival_is_read_again_until_it_settles() -> None:
    tracker = ChangeTracker(settle=5.0)
    world = World()
    iri = world.iris[0]
    heard = {iri: T0}
    assert iri in tracker.dirty(MID, world.vvs, heard, T0).vehicles
    assert iri in tracker.dirty(MID, world.vvs, heard, T0 + timedelta(seconds=4)).vehicles
    # Read once more at the first evaluation past the settle time (the writer has caught up), then no more.
    assert iri in tracker.dirty(MID, world.vvs, heard, T0 + timedelta(seconds=6)).vehicles
    assert iri not in tracker.dirty(MID, world.vvs, heard, T0 + timedelta(seconds=7)).vehicles
    assert iri in tracker.dirty(MID, world.vvs, heard, T0 + timedelta(seconds=8), changed=[iri]).vehicles
    heard[iri] = T0 + timedelta(seconds=9)
    assert iri in tracker.dirty(MID, world.vvs, heard, T0 + timedelta(seconds=20)).vehicles


def test_restricted_binds_checked_terms_only() -> None:
    query = load_query("rules/low-battery")
    text = restricted(query.text, "vehicle", [F + "D1", F + "D0"])
    assert f"VALUES ?vehicle {{ <{F}D0> <{F}D1> }}" in text
    with pytest.raises(QueryError):
        restricted(query.text, "vehicle", ["https://example.org/a> } ; DROP ALL ; <x"])
    with pytest.raises(QueryError):
        restricted(query.text, "vehicle name", [F + "D0"])
    bound = bound_rule("low-battery", (("fleetGraph", FG), ("missionGraph", MG), ("threshold", 20.0)))
    assert f"GRAPH <{MG}>" in bound and f"GRAPH <{FG}>" in bound  # substituted, as the stores bind
    with pytest.raises(QueryError):
        bound_rule("low-battery", (("fleetGraph", FG), ("missionGraph", MG), ("threshold", "low")))


def test_a_mission_is_read_whole_every_refresh_period() -> None:
    """A vector that reached the graph only after its settle time (the writer was behind) is read at
    the next refresh at the latest."""
    tracker = ChangeTracker(settle=5.0, refresh=60.0)
    world = World()
    heard = dict.fromkeys(world.vvs, T0)
    assert tracker.dirty(MID, world.vvs, heard, T0).vehicles == frozenset(world.vvs)
    assert tracker.dirty(MID, world.vvs, heard, T0 + timedelta(seconds=10)).vehicles == frozenset(world.vvs)
    quiet = tracker.dirty(MID, world.vvs, heard, T0 + timedelta(seconds=30))
    assert quiet.vehicles == frozenset() and quiet.tasks == frozenset()
    again = tracker.dirty(MID, world.vvs, heard, T0 + timedelta(seconds=61))
    assert again.vehicles == again.tasks == frozenset(world.vvs)


@pytest.mark.parametrize(
    ("area", "lat", "lon", "outside"),
    [
        # A triangle: (63.47, 10.31) is inside its bounding box but outside the triangle.
        ("POLYGON((10.30 63.40, 10.45 63.40, 10.45 63.48, 10.30 63.40))", 63.47, 10.31, True),
        ("POLYGON((10.30 63.40, 10.45 63.40, 10.45 63.48, 10.30 63.40))", 63.41, 10.44, False),
        (AREA, 63.40, 10.30, False),  # on the rectangle's corner: covered, left out by the box
        (AREA, 63.39, 10.35, True),
    ],
)
def test_the_positions_box_never_hides_a_vehicle_outside_the_area(
    monkeypatch: pytest.MonkeyPatch, area: str, lat: float, lon: float, outside: bool
) -> None:
    monkeypatch.setitem(globals(), "AREA", area)  # the mission graph's operating area (_setup)
    world = World()
    iri = world.iris[0]
    world.heard[iri] = world.now
    world._write_vector(iri, (90.0, 10.0, 33.0, lat))
    world.graph.update(
        """PREFIX mtrr: <https://w3id.org/mtrr#>
        DELETE { GRAPH ?g { ?sv mtrr:longitude ?old } } INSERT { GRAPH ?g { ?sv mtrr:longitude ?lon } }
        WHERE { GRAPH ?fg { ?v mtrr:currentState ?sv } OPTIONAL { GRAPH ?g { ?sv mtrr:longitude ?old } } }""",
        {"g": MG, "fg": FG, "v": URIRef(iri), "lon": Literal(lon)},
    )
    result = world.apply(("evaluate",))
    assert result is not None
    full, fast = result
    assert fast == full
    assert any(k[1] == "OutOfOperatingArea" and k[2] == "D0" for k in fast) == outside
