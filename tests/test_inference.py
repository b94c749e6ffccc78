"""Inferred events, driven step by step: scripted reports, then ``manager.infer()``, then exactly one
event while the condition holds and exactly one clearing when it stops."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
from rdflib import Graph, Literal, URIRef

from mtrr_kg import protocol, vocab
from mtrr_kg.inference import InferenceConfig
from mtrr_kg.manager import MissionManager
from mtrr_kg.model import Notification
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock, ScriptedFleet, manager_rig
from mtrr_kg.transport import InProcessBus
from tests.conftest import DATA, EXAMPLES

PLAN = DATA / "inference" / "plan-ntnu.ttl"
FLEET = EXAMPLES / "fleet.ttl"
NTNU = URIRef("https://example.org/trondheim/fleet/NTNU")
M = "https://example.org/test/mission/infer/"

_EVENT_ROWS = """
PREFIX mtrr: <https://w3id.org/mtrr#>
PREFIX prov: <http://www.w3.org/ns/prov#>
SELECT ?event ?class ?time ?cleared ?severity WHERE {
  GRAPH ?g { ?event mtrr:aboutVehicle ?v ; a ?class ; mtrr:time ?time ; mtrr:severity ?severity .
             OPTIONAL { ?event mtrr:clearedAt ?cleared } }
}"""
_EVIDENCE = """
PREFIX prov: <http://www.w3.org/ns/prov#>
SELECT ?evidence WHERE { GRAPH ?g { ?event prov:wasDerivedFrom ?evidence } }"""


@dataclass
class Rig:
    graph: GraphStore
    history: History
    bus: InProcessBus
    clock: FakeClock
    manager: MissionManager
    fleet: ScriptedFleet
    notes: list[Notification]
    config: InferenceConfig

    def events(self, cls: str | None = None) -> list[Notification]:
        return [
            n
            for n in self.notes
            if n.kind in ("event_inferred", "event_cleared") and (cls is None or n.detail["class"] == cls)
        ]

    def kinds(self, cls: str) -> list[str]:
        return [n.kind for n in self.events(cls)]

    def state(self, **values: Any) -> str:
        """A state vector from NTNU at the manager's clock; returns its node IRI."""
        msg_id = f"sv-{len(self.notes)}-{self.clock.now.timestamp()}"
        payload = {"time": protocol.format_time(self.clock.now), "msg_id": msg_id, **values}
        self.fleet.state("NTNU", **payload)
        return str(vocab.data_iri("sv", "NTNU", msg_id))

    def wait(self, seconds: float) -> None:
        self.clock.now += timedelta(seconds=seconds)

    def graph_events(self) -> list[dict[str, Any]]:
        rows = self.graph.select(_EVENT_ROWS, {"g": vocab.mission_graph("infer"), "v": NTNU})
        return [{k: v for k, v in row.items()} for row in rows]

    def restart(self) -> MissionManager:
        self.manager.detach()
        m = MissionManager(self.graph, self.history, self.bus, clock=self.clock, inference=self.config)
        m.observe(self.notes.append)
        m.attach()
        m.restore()
        self.manager = m
        return m


def _rig(tmp_path: Path, fleet: Graph | Path = FLEET, config: InferenceConfig | None = None) -> Rig:
    graph = open_graph_store("memory:")
    history = History(f"sqlite:///{tmp_path / 'history.sqlite'}")
    bus = InProcessBus()
    scripted = ScriptedFleet(bus)
    clock = FakeClock()
    cfg = config or InferenceConfig()
    manager = MissionManager(graph, history, bus, clock=clock, inference=cfg)
    notes: list[Notification] = []
    manager.observe(notes.append)
    manager.attach()
    result = manager.start_mission(PLAN, fleet)
    bus.pump()
    assert result.accepted, result.explain()
    return Rig(graph, history, bus, clock, manager, scripted, notes, cfg)


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = _rig(tmp_path)
    yield r
    r.history.close()
    r.graph.close()


def test_low_battery_raises_once_while_it_lasts_and_clears_once(rig: Rig) -> None:
    rig.state(battery=80.0)
    assert rig.manager.infer() == []
    low = rig.state(battery=15.0)
    changes = rig.manager.infer()
    assert [(c.kind, c.event.cls) for c in changes] == [("raised", "LowBattery")]
    for level in (14.0, 12.5, 11.0):
        rig.state(battery=level)
        assert rig.manager.infer() == []
    rig.state(battery=70.0)
    assert rig.kinds("LowBattery") == ["event_inferred"]  # no clearing until the rules run
    rig.manager.infer()
    rig.manager.infer()
    assert rig.kinds("LowBattery") == ["event_inferred", "event_cleared"]
    raised, cleared = rig.events("LowBattery")
    assert raised.mission == "infer" and raised.vehicle == "NTNU"
    assert raised.detail["severity"] == "warning" and raised.detail["evidence"] == [low]
    assert cleared.detail["event"] == raised.detail["event"]
    # In the mission graph: one node, of the class, derived from the vector, cleared.
    rows = rig.graph_events()
    assert len(rows) == 1
    assert rows[0]["class"] == vocab.LowBattery and "cleared" in rows[0]
    evidence = rig.graph.select(
        _EVIDENCE, {"g": vocab.mission_graph("infer"), "event": URIRef(raised.detail["event"])}
    )
    assert [str(r["evidence"]) for r in evidence] == [low]
    # And in history, as notifications (what `mtrr events --from history` lists).
    kinds = [n.kind for n in rig.history.notifications("infer") if n.kind.startswith("event_")]
    assert kinds == ["event_inferred", "event_cleared"]


def test_a_vehicles_own_battery_threshold_wins(tmp_path: Path) -> None:
    fleet = Graph().parse(FLEET)
    fleet.add((NTNU, vocab.batteryThreshold, Literal(30.0)))
    rig = _rig(tmp_path, fleet)
    rig.state(battery=25.0)  # above the configured 20 %, below NTNU's 30 %
    rig.manager.infer()
    assert rig.kinds("LowBattery") == ["event_inferred"]
    assert "30.0 %" in rig.events("LowBattery")[0].detail["description"]


def test_leaving_the_operating_area_raises_and_returning_clears(rig: Rig) -> None:
    rig.state(lat=63.44, lon=10.35)
    rig.manager.infer()
    rig.state(lat=63.44, lon=10.38)  # east of the polygon
    rig.manager.infer()
    rig.state(lat=63.46, lon=10.38)
    rig.manager.infer()
    assert rig.kinds("OutOfOperatingArea") == ["event_inferred"]
    assert rig.events("OutOfOperatingArea")[0].detail["severity"] == "critical"
    assert len(rig.events("OutOfOperatingArea")[0].detail["evidence"]) == 2  # the vector and the area
    rig.state(lat=63.44, lon=10.36)
    rig.manager.infer()
    assert rig.kinds("OutOfOperatingArea") == ["event_inferred", "event_cleared"]


def test_diving_past_the_maximum_depth(rig: Rig) -> None:
    rig.state(depth=99.0)
    rig.manager.infer()
    rig.state(depth=101.5)  # NTNU is rated to 100 m
    rig.manager.infer()
    rig.state(depth=120.0)
    rig.manager.infer()
    rig.state(depth=40.0)
    rig.manager.infer()
    assert rig.kinds("DepthLimitExceeded") == ["event_inferred", "event_cleared"]


def test_a_salinity_anomaly_is_a_plume_either_way(rig: Rig) -> None:
    rig.state(salinity=32.5)  # within 1 PSU of the 33 PSU background
    rig.manager.infer()
    rig.state(salinity=31.2)
    rig.manager.infer()
    rig.state(salinity=29.0)
    rig.manager.infer()
    rig.state(salinity=33.1)
    rig.manager.infer()
    rig.state(salinity=34.5)
    rig.manager.infer()
    assert rig.kinds("PlumeDetected") == ["event_inferred", "event_cleared", "event_inferred"]


def test_silence_past_the_timeout_is_lost_contact_and_a_report_clears_it(rig: Rig) -> None:
    rig.state()
    rig.wait(100)
    rig.manager.infer()
    assert rig.kinds("LostContact") == []
    rig.wait(60)  # 160 s > 120 s
    rig.manager.infer()
    rig.wait(300)
    rig.manager.infer()
    assert rig.kinds("LostContact") == ["event_inferred"]
    rig.state()
    rig.manager.infer()
    assert rig.kinds("LostContact") == ["event_inferred", "event_cleared"]


def test_a_vehicle_that_never_reports_loses_contact_too(rig: Rig) -> None:
    rig.manager.infer()
    rig.wait(200)
    rig.manager.infer()
    assert rig.kinds("LostContact") == ["event_inferred"]
    assert rig.events("LostContact")[0].detail["evidence"] == []


def test_a_vehicles_own_contact_timeout_wins(tmp_path: Path) -> None:
    fleet = Graph().parse(FLEET)
    fleet.add((NTNU, vocab.contactTimeout, Literal(600)))  # an acoustic link
    rig = _rig(tmp_path, fleet)
    rig.state()
    rig.wait(300)
    rig.manager.infer()
    assert rig.kinds("LostContact") == []
    rig.wait(400)
    rig.manager.infer()
    assert rig.kinds("LostContact") == ["event_inferred"]


def test_a_task_well_past_its_expected_duration_is_overdue(rig: Rig) -> None:
    # t1: ~557 m from the reference point at 1 m/s; limit 2 × 557 + 60 ≈ 1174 s.
    rig.wait(1000)
    rig.state()
    rig.manager.infer()
    assert rig.kinds("TaskOverdue") == []
    rig.wait(300)
    rig.state()
    rig.manager.infer()
    rig.wait(100)
    rig.state()
    rig.manager.infer()
    assert rig.kinds("TaskOverdue") == ["event_inferred"]
    overdue = rig.events("TaskOverdue")[0]
    assert overdue.detail["evidence"][0].startswith(str(vocab.DATA) + "dispatch/")
    assert M + "t1" in overdue.detail["description"]
    rig.fleet.report("NTNU", "COMPLETED")  # t2 goes out now: not overdue
    rig.manager.infer()
    assert rig.kinds("TaskOverdue") == ["event_inferred", "event_cleared"]


def test_a_failed_task_makes_the_vehicle_unable_to_fulfil(tmp_path: Path) -> None:
    with manager_rig(tmp_path) as rig:
        manager, bus, fleet, notes = rig.manager, rig.bus, rig.fleet, rig.notes
        assert manager.start_mission(EXAMPLES / "plan-fig4.ttl", FLEET).accepted
        bus.pump()
        fleet.report("NTNU", "FAILED")
        manager.infer()
        manager.infer()
        mine = [
            n for n in notes if n.kind.startswith("event_") and n.detail["class"] == "VehicleUnableToFulfill"
        ]
        assert [(n.kind, n.vehicle) for n in mine] == [("event_inferred", "NTNU")]
        assert mine[0].detail["evidence"][0].startswith(str(vocab.DATA) + "status/NTNU/")
        manager.abort("fig4")  # the mission ends: its open events clear, once
        manager.infer()
        manager.infer()
        mine = [
            n for n in notes if n.kind.startswith("event_") and n.detail["class"] == "VehicleUnableToFulfill"
        ]
        assert [n.kind for n in mine] == ["event_inferred", "event_cleared"]
        assert mine[1].detail["reason"] == "mission over"


def test_a_failure_that_ends_the_mission_is_raised_and_cleared_at_its_end(rig: Rig) -> None:
    rig.fleet.report("NTNU", "FAILED")  # the only vehicle: the mission fails at once
    assert not rig.manager.missions["infer"].state.is_active
    assert rig.kinds("VehicleUnableToFulfill") == ["event_inferred", "event_cleared"]
    rig.manager.infer()
    assert rig.kinds("VehicleUnableToFulfill") == ["event_inferred", "event_cleared"]


def test_a_restart_does_not_raise_an_open_event_again(rig: Rig) -> None:
    rig.state(battery=10.0)
    rig.manager.infer()
    manager = rig.restart()
    assert manager.inference.load() == 1
    rig.state(battery=9.0)
    manager.infer()
    assert rig.kinds("LowBattery") == ["event_inferred"]
    rig.state(battery=90.0)
    manager.infer()
    assert rig.kinds("LowBattery") == ["event_inferred", "event_cleared"]


def test_rules_ignore_vehicles_of_other_missions_and_time_each_rule(rig: Rig) -> None:
    rig.fleet.state("PORTO1", battery=1.0, depth=400.0, time=protocol.format_time(rig.clock.now))
    rig.manager.infer()
    assert rig.events() == []
    assert set(rig.manager.inference.timing.per_rule) >= {"low-battery", "positions", "last-contact"}
    assert rig.manager.inference.timing.total_ms > 0


@pytest.mark.parametrize(
    ("prop", "value", "ok"),
    [
        (vocab.batteryThreshold, Literal(30.0), True),
        (vocab.batteryThreshold, Literal(150), False),
        (vocab.batteryThreshold, Literal("low"), False),
        (vocab.contactTimeout, Literal(600), True),
        (vocab.contactTimeout, Literal(0), False),
    ],
)
def test_fleet_shapes_check_the_per_vehicle_thresholds(prop: URIRef, value: Literal, ok: bool) -> None:
    from mtrr_kg.validation import validate_fleet

    fleet = Graph().parse(FLEET)
    fleet.add((NTNU, prop, value))
    report = validate_fleet(fleet)
    assert report.conforms is ok, report.text()


def test_a_critical_vehicle_event_makes_it_unable_to_fulfil(rig: Rig) -> None:
    def event(severity: str, msg_id: str) -> None:
        rig.bus.publish(
            protocol.events_topic("NTNU"),
            {
                "vehicle": "NTNU",
                "time": protocol.format_time(rig.clock.now),
                "type": "THRUSTER",
                "severity": severity,
                "description": "port thruster stalled",
                "msg_id": msg_id,
            },
        )
        rig.bus.pump()

    event("warning", "e1")
    rig.manager.infer()
    assert rig.kinds("VehicleUnableToFulfill") == []
    event("critical", "e2")
    rig.manager.infer()
    event("critical", "e3")
    rig.manager.infer()
    assert rig.kinds("VehicleUnableToFulfill") == ["event_inferred"]
    raised = rig.events("VehicleUnableToFulfill")[0]
    assert raised.detail["evidence"] == [str(vocab.data_iri("event", "NTNU", "e2"))]
    assert "critical event THRUSTER" in raised.detail["description"]


# --- issue 13.2 / 14.8: silence on the manager's clock, from arrival; future stamps not trusted ---
_CURRENT = """
PREFIX mtrr: <https://w3id.org/mtrr#>
SELECT ?sv WHERE { GRAPH ?fleet { ?v mtrr:currentState ?sv } }"""


def _current_state(rig: Rig) -> str | None:
    rig.manager.flush_intake()
    rig.manager.writer.flush()
    rows = rig.graph.select(_CURRENT, {"fleet": vocab.FLEET_GRAPH, "v": NTNU})
    return str(rows[0]["sv"]) if rows else None


def test_a_vehicle_clock_behind_does_not_hasten_lost_contact(rig: Rig) -> None:
    # Its clock is an hour slow, but it reports every 30 s: it is in contact.
    for _ in range(6):
        rig.state(time=protocol.format_time(rig.clock.now - timedelta(hours=1)))
        rig.wait(30)
        rig.manager.infer()
    assert rig.kinds("LostContact") == []
    rig.wait(130)  # now it falls silent: the timeout counts from the last arrival
    rig.manager.infer()
    assert rig.kinds("LostContact") == ["event_inferred"]
    assert "nothing heard since" in rig.events("LostContact")[0].detail["description"]


def test_a_vehicle_clock_ahead_does_not_delay_lost_contact(rig: Rig) -> None:
    # 25 s ahead: within the tolerance, so its vectors are stored, yet its silence is not shortened.
    rig.state(time=protocol.format_time(rig.clock.now + timedelta(seconds=25)))
    rig.wait(125)  # 125 s after its last message arrived > 120 s
    rig.manager.infer()
    assert rig.kinds("LostContact") == ["event_inferred"]
    assert [n for n in rig.notes if n.kind == "clock_skew"] == []


def test_a_vector_stamped_in_2099_is_refused_counted_and_pins_nothing(rig: Rig) -> None:
    before = rig.state(lat=63.44, lon=10.35)
    assert _current_state(rig) == before
    future = rig.clock.now.replace(year=2099)
    rig.state(time=protocol.format_time(future), lat=63.44, lon=10.38)  # east of the area
    rig.state(time=protocol.format_time(future + timedelta(seconds=1)))
    skew = [n for n in rig.notes if n.kind == "clock_skew"]
    assert len(skew) == 1  # one notification for the run of future stamps, every one counted
    assert skew[0].vehicle == "NTNU" and skew[0].mission == "infer"
    assert skew[0].detail["refused"] is True and skew[0].detail["time"].startswith("2099-")
    assert "ahead of the manager's clock" in skew[0].detail["reason"]
    assert {r["codename"]: r["future_reports"] for r in rig.manager.fleet_list()}["NTNU"] == 2
    assert _current_state(rig) == before  # not stored: it orders nothing
    rig.manager.infer()
    assert rig.kinds("OutOfOperatingArea") == []  # the rules never read the 2099 position
    after = rig.state()
    assert _current_state(rig) == after  # later vectors move the current state again
    assert rig.history.count("state_vectors") == 2
    rig.wait(130)  # and its silence is measured as anyone's
    rig.manager.infer()
    assert rig.kinds("LostContact") == ["event_inferred"]


def test_after_a_restart_a_slow_vehicle_clock_does_not_make_it_lost_at_once(rig: Rig) -> None:
    rig.state(time=protocol.format_time(rig.clock.now - timedelta(hours=1)))  # an hour-slow clock
    rig.wait(10)
    manager = rig.restart()  # availability is seeded from that stamp: it is not an arrival
    manager.infer()
    assert rig.kinds("LostContact") == []
    rig.wait(130)  # silent for a timeout after the restart: lost
    manager.infer()
    assert rig.kinds("LostContact") == ["event_inferred"]
