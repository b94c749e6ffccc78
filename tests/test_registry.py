"""The fleet registry and the availability check before a start, stepped on the in-process bus with
a settable clock: the registry in the fleet graph, freshness transitions, REPORT_STATE requests
answered and unanswered, and both policies for a vehicle that stays unavailable."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from mtrr_kg import protocol
from mtrr_kg.errors import ConfigError, MissionError, MissionRefused
from mtrr_kg.manager import MissionManager, StartResult
from mtrr_kg.model import MissionState, Notification, TaskState
from mtrr_kg.operator import CommandChannel
from mtrr_kg.plan import read_rdf
from mtrr_kg.registry import Availability, AvailabilityPolicy, AvailabilityTracker
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock, ScriptedFleet
from mtrr_kg.transport import InProcessBus
from tests.conftest import DATA, EXAMPLES

FLEET = EXAMPLES / "fleet.ttl"
RELAY = EXAMPLES / "plan-relay.ttl"  # NTNU and MAROB
MAROB_ONLY = DATA / "manager" / "plan-marob.ttl"
F = "https://example.org/trondheim/fleet/"
T0 = datetime(2026, 12, 12, 10, 0, tzinfo=UTC)


class Clock(FakeClock):
    """A clock that stands still until told to move."""

    def __init__(self) -> None:
        super().__init__(T0, step=0)


@dataclass
class Rig:
    graph: GraphStore
    history: History
    bus: InProcessBus
    manager: MissionManager
    fleet: ScriptedFleet
    clock: Clock
    notes: list[Notification]

    def kinds(self, vehicle: str | None = None) -> list[str]:
        return [n.kind for n in self.notes if vehicle is None or n.vehicle == vehicle]

    def report_state_requests(self, codename: str) -> list[dict[str, object]]:
        self.bus.pump()
        return [c for c in self.fleet[codename].controls if c["command"] == "REPORT_STATE"]


def make_rig(tmp_path: Path, policy: AvailabilityPolicy | None, graph_url: str = "memory:") -> Rig:
    graph = open_graph_store(graph_url)
    history = History(f"sqlite:///{tmp_path / 'history.sqlite'}")
    bus = InProcessBus()
    clock = Clock()
    manager = MissionManager(graph, history, bus, clock=clock, availability=policy)
    notes: list[Notification] = []
    manager.observe(notes.append)
    manager.attach()
    return Rig(graph, history, bus, manager, ScriptedFleet(bus), clock, notes)


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = make_rig(tmp_path, AvailabilityPolicy(freshness=30, request_timeout=5))
    r.manager.load_fleet(read_rdf(FLEET))
    yield r
    r.history.close()
    r.graph.close()


@pytest.fixture
def dropping(tmp_path: Path) -> Iterator[Rig]:
    r = make_rig(tmp_path, AvailabilityPolicy(freshness=30, request_timeout=5, on_unavailable="drop"))
    r.manager.load_fleet(read_rdf(FLEET))
    yield r
    r.history.close()
    r.graph.close()


# ---------------------------------------------------------------- the tracker alone
def test_tracker_moves_available_stale_unreachable_and_back() -> None:
    tr = AvailabilityTracker(AvailabilityPolicy(freshness=10, request_timeout=3))
    assert tr.state("NTNU", T0) is Availability.STALE  # never seen
    t = tr.seen("NTNU", T0)
    assert t is not None and (t.before, t.after) == (Availability.STALE, Availability.AVAILABLE)
    assert tr.seen("NTNU", T0 + timedelta(seconds=1)) is None  # no change, no transition
    assert tr.tick(T0 + timedelta(seconds=11)) == []  # exactly at the window's edge: still fresh
    [stale] = tr.tick(T0 + timedelta(seconds=11.5))
    assert (stale.codename, stale.after) == ("NTNU", Availability.STALE)
    tr.asked("NTNU", T0 + timedelta(seconds=12))
    assert tr.deadline("NTNU") == T0 + timedelta(seconds=15)
    assert tr.tick(T0 + timedelta(seconds=14.9)) == []  # the request is still running
    [unreachable] = tr.tick(T0 + timedelta(seconds=15))
    assert unreachable.after is Availability.UNREACHABLE
    assert tr.deadline("NTNU") is None
    assert tr.tick(T0 + timedelta(seconds=100)) == []  # stays unreachable, no repeated transition
    back = tr.seen("NTNU", T0 + timedelta(seconds=101))
    assert back is not None and (back.before, back.after) == (
        Availability.UNREACHABLE,
        Availability.AVAILABLE,
    )


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"freshness": 0}, "freshness"),
        ({"request_timeout": -1}, "timeout"),
        ({"on_unavailable": "x"}, "policy"),
    ],
)
def test_bad_policies_are_config_errors_naming_the_setting(kwargs: dict[str, object], word: str) -> None:
    with pytest.raises(ConfigError, match=word):
        AvailabilityPolicy(**kwargs)  # type: ignore[arg-type]


# ---------------------------------------------------------------- the registry
def test_load_list_show(rig: Rig) -> None:
    rows = {r["codename"]: r for r in rig.manager.fleet_list()}
    assert sorted(rows) == ["MAROB", "NTNU", "PORTO1", "PORTO2"]
    assert rows["NTNU"]["type"] == "AUV" and rows["NTNU"]["level"] == "high"
    assert rows["PORTO1"]["level"] == "low" and rows["MAROB"]["type"] == "USV"
    assert rows["NTNU"]["capabilities"] == ["CTDSensor", "OnboardPlanning", "SideScanSonar"]
    assert rows["NTNU"]["last_seen"] is None and rows["NTNU"]["availability"] == "stale"
    rig.fleet.state("NTNU")
    shown = rig.manager.fleet_show("NTNU")
    assert shown["availability"] == "available" and shown["last_seen"] == "2026-12-12T10:00:00Z"
    assert "Fridtjof" in shown["description"] and shown["max_depth"] == 100.0
    with pytest.raises(MissionError, match=r"no vehicle 'NOPE'.*known: MAROB, NTNU, PORTO1, PORTO2"):
        rig.manager.fleet_show("NOPE")
    assert "fleet_loaded" in rig.kinds()


def test_a_fleet_that_does_not_conform_is_refused_and_nothing_is_registered(tmp_path: Path) -> None:
    r = make_rig(tmp_path, None)
    bad = read_rdf(
        "@prefix mtrr: <https://w3id.org/mtrr#> . <urn:x:v> a mtrr:AUV ; mtrr:maxDepth -5 .",
        name="bad fleet",
    )
    with pytest.raises(MissionRefused, match="does not conform"):
        r.manager.load_fleet(bad)
    assert r.manager.fleet_list() == [] and r.graph.count() == 0


def test_the_registry_survives_a_restart_and_missions_start_without_a_fleet(tmp_path: Path) -> None:
    url = f"oxigraph:{tmp_path / 'graph'}"
    first = make_rig(tmp_path, None, url)
    first.manager.load_fleet(read_rdf(FLEET))
    first.manager.close()
    first.graph.close()
    first.history.close()
    second = make_rig(tmp_path, None, url)  # a new process: the same stores, an empty manager
    assert second.manager.fleet_list() == []
    second.manager.restore()
    assert [r["codename"] for r in second.manager.fleet_list()] == ["MAROB", "NTNU", "PORTO1", "PORTO2"]
    result = second.manager.start_mission(MAROB_ONLY)  # no --fleet: the registry knows MAROB
    assert result.accepted, result.explain()
    second.history.close()
    second.graph.close()


def test_remove_is_refused_while_in_an_active_mission_then_done(rig: Rig) -> None:
    rig.fleet.state("MAROB")
    assert rig.manager.start_mission(MAROB_ONLY).accepted
    with pytest.raises(MissionError, match="MAROB is in active mission 'marob-only'"):
        rig.manager.remove_vehicle("MAROB")
    rig.manager.abort("marob-only")
    removed = rig.manager.remove_vehicle("MAROB")
    assert removed.iri == F + "MAROB"
    assert "MAROB" not in {r["codename"] for r in rig.manager.fleet_list()}
    assert "vehicle_removed" in rig.kinds("MAROB")
    rig.manager.restore()  # reloading from the graph must not bring it back
    assert "MAROB" not in {r["codename"] for r in rig.manager.fleet_list()}
    with pytest.raises(MissionError, match="no vehicle 'MAROB'"):
        rig.manager.remove_vehicle("MAROB")


# ---------------------------------------------------------------- freshness and notifications
def test_freshness_transitions_notify_the_operator(rig: Rig) -> None:
    rig.fleet.state("NTNU")
    assert rig.kinds("NTNU") == ["vehicle_available"]
    rig.clock.advance(29)
    rig.fleet.report("NTNU", "RUNNING", task="t", mission="m")  # a (refused) status counts too
    rig.clock.advance(29)
    rig.manager.tick()
    assert rig.kinds("NTNU") == ["vehicle_available", "report_refused"]  # still fresh
    rig.clock.advance(2)
    rig.manager.tick()
    assert rig.kinds("NTNU")[-1] == "vehicle_stale"
    stale = rig.notes[-1]
    assert stale.detail == {"before": "available", "last_seen": "2026-12-12T10:00:29Z"}
    rig.manager.tick()
    assert rig.kinds("NTNU").count("vehicle_stale") == 1  # no repeats


def test_fleet_status_refresh_asks_the_stale_and_answers_when_they_replied(rig: Rig) -> None:
    rig.fleet.state("NTNU")
    got: list[list[dict[str, object]]] = []
    assert rig.manager.fleet_status(refresh=True, on_done=got.append) is None
    assert rig.report_state_requests("NTNU") == []  # fresh: not asked
    for v in ("MAROB", "PORTO1", "PORTO2"):
        assert rig.report_state_requests(v) == [{"mission": "-", "command": "REPORT_STATE"}]
    rig.fleet.state("MAROB")
    rig.fleet.state("PORTO1")
    assert got == []  # PORTO2 has not answered
    rig.clock.advance(5)
    rig.manager.tick()
    [rows] = got
    assert {r["codename"]: r["availability"] for r in rows} == {
        "MAROB": "available",
        "NTNU": "available",
        "PORTO1": "available",
        "PORTO2": "unreachable",
    }
    assert rig.kinds("PORTO2") == ["vehicle_unreachable"]


# ---------------------------------------------------------------- the start
def test_fresh_vehicles_start_at_once_and_availability_is_timed(rig: Rig) -> None:
    rig.fleet.state("NTNU")
    rig.fleet.state("MAROB")
    result = rig.manager.start_mission(RELAY)
    assert result.accepted and not result.pending, result.explain()
    assert result.availability == {"MAROB": "available", "NTNU": "available"}
    assert "availability: MAROB available, NTNU available" in result.explain()
    assert "availability" in result.timings
    assert rig.report_state_requests("MAROB") == []
    assert "availability" in {t.sub for t in rig.history.timings("relay") if t.activity == "start"}


def test_a_stale_vehicle_is_asked_and_the_start_completes_when_it_answers(rig: Rig) -> None:
    rig.fleet.state("NTNU")
    done: list[StartResult] = []
    pending = rig.manager.start_mission(RELAY, on_done=done.append)
    assert pending.pending == ("MAROB",) and not pending.accepted
    assert "waits for a fresh state from MAROB" in pending.explain()
    assert rig.report_state_requests("MAROB") == [{"mission": "relay", "command": "REPORT_STATE"}]
    assert rig.fleet["NTNU"].tasks == [] and rig.history.mission("relay") is None  # nothing yet
    rig.clock.advance(2)
    rig.manager.tick()
    assert done == []  # still within the request timeout
    rig.fleet.state("MAROB")  # the answer: the start completes on this delivery
    [result] = done
    assert result.accepted, result.explain()
    assert result.availability == {"MAROB": "available", "NTNU": "available"}
    rig.bus.pump()
    assert rig.fleet["NTNU"].tasks and rig.fleet["MAROB"].tasks
    assert rig.kinds().index("mission_waiting") < rig.kinds().index("mission_started")
    timings = {t.sub for t in rig.history.timings("relay") if t.activity == "start"}
    assert {"validate", "availability", "publish_first"} <= timings
    rig.clock.advance(10)
    rig.manager.tick()
    assert len(done) == 1  # resolved once


def test_an_unanswered_request_refuses_the_start_naming_the_vehicle(rig: Rig) -> None:
    rig.fleet.state("NTNU")
    done: list[StartResult] = []
    rig.manager.start_mission(RELAY, on_done=done.append)
    rig.clock.advance(4.9)
    rig.manager.tick()
    assert done == []
    rig.clock.advance(0.1)
    rig.manager.tick()
    [result] = done
    assert not result.accepted and not result.pending
    [reason] = result.reasons
    assert reason.startswith("vehicle MAROB is unreachable: no state vector or status within 5 s")
    assert "never seen by this manager" in reason
    assert result.availability == {"MAROB": "unreachable", "NTNU": "available"}
    assert rig.history.mission("relay") is None
    assert "vehicle_unreachable" in rig.kinds("MAROB") and rig.kinds()[-1] == "mission_refused"
    rig.bus.pump()
    assert rig.fleet["NTNU"].tasks == []
    # The refusal freed the mission id and the vehicles: once MAROB is heard from, it starts.
    rig.fleet.state("MAROB")
    assert rig.manager.start_mission(RELAY).accepted


def test_a_pending_start_holds_its_vehicles_and_mission_id(rig: Rig) -> None:
    rig.fleet.state("NTNU")
    rig.manager.start_mission(RELAY)
    again = rig.manager.start_mission(RELAY)
    assert not again.accepted and not again.pending
    assert any("relay" in r for r in again.reasons), again.reasons
    marob = rig.manager.start_mission(MAROB_ONLY)
    assert not marob.accepted and any("relay" in r for r in marob.reasons), marob.reasons
    with pytest.raises(MissionError, match="NTNU is in active mission 'relay'"):
        rig.manager.remove_vehicle("NTNU")


def test_drop_policy_starts_without_the_silent_vehicle(dropping: Rig) -> None:
    rig = dropping
    rig.fleet.state("NTNU")
    done: list[StartResult] = []
    assert rig.manager.start_mission(RELAY, on_done=done.append).pending == ("MAROB",)
    rig.clock.advance(5)
    rig.manager.tick()
    [result] = done
    assert result.accepted and result.dropped == ("MAROB",), result.explain()
    assert "started without MAROB (unavailable)" in result.explain()
    rig.bus.pump()
    assert rig.fleet["NTNU"].tasks and rig.fleet["MAROB"].tasks == []
    rt = rig.manager.missions["relay"]
    assert [vv.codename for vv in rt.vehicles.values()] == ["NTNU"]
    marob_actions = [a.iri for a in rt.mission.actions if a.vehicle == F + "MAROB"]
    states = rig.history.task_states("relay")
    assert marob_actions and all(states[a] is TaskState.SKIPPED for a in marob_actions)
    assert "vehicle_dropped" in rig.kinds("MAROB")
    # NTNU alone completes the mission.
    for _ in range(20):
        if not rt.state.is_active:
            break
        rig.fleet.report("NTNU", "COMPLETED")
    # MAROB's actions were never done: PARTIAL, MAROB DROPPED (issue 13.3; it used to end COMPLETED).
    assert rt.state is MissionState.PARTIAL
    assert rt.outcome is not None and "MAROB DROPPED (0/0 tasks)" in rt.outcome.summary()


def test_drop_policy_refuses_when_no_vehicle_is_available(dropping: Rig) -> None:
    done: list[StartResult] = []
    dropping.manager.start_mission(RELAY, on_done=done.append)
    dropping.clock.advance(5)
    dropping.manager.tick()
    [result] = done
    assert not result.accepted
    assert result.reasons[-1] == "no vehicle of the mission is available: nothing to start"
    assert any(r.startswith("vehicle MAROB is unreachable") for r in result.reasons)
    assert any(r.startswith("vehicle NTNU is unreachable") for r in result.reasons)


def test_without_a_policy_the_start_does_not_check(tmp_path: Path) -> None:
    r = make_rig(tmp_path, None)
    result = r.manager.start_mission(RELAY, FLEET)
    assert result.accepted and result.availability == {}
    assert r.report_state_requests("MAROB") == []


# ---------------------------------------------------------------- the command channel
def test_the_channel_replies_to_a_pending_start_once_decided(rig: Rig) -> None:
    CommandChannel(rig.manager, rig.bus).attach()
    replies: list[dict[str, object]] = []
    rig.bus.subscribe("mtrr/operator/replies/+", lambda t, p: replies.append(json.loads(p)))
    plan = RELAY.read_text(encoding="utf-8")
    rig.fleet.state("NTNU")
    rig.bus.publish(protocol.COMMANDS, protocol.command_message("r1", "start", plan=plan))
    rig.bus.pump()
    assert replies == []  # MAROB was asked; the reply waits for its answer or the timeout
    rig.clock.advance(5)
    rig.manager.tick()
    rig.bus.pump()
    [reply] = replies
    assert reply["request_id"] == "r1" and reply["ok"] is False
    assert "vehicle MAROB is unreachable" in str(reply["error"])

    rig.bus.publish(protocol.COMMANDS, protocol.command_message("r2", "fleet_status", refresh=True))
    rig.bus.pump()
    assert len(replies) == 1
    for v in ("MAROB", "PORTO1", "PORTO2"):
        rig.fleet.state(v)
    rig.bus.pump()
    status = replies[-1]
    assert status["request_id"] == "r2" and status["ok"] is True
    vehicles = status["result"]["vehicles"]  # type: ignore[index]
    assert {v["codename"]: v["availability"] for v in vehicles} == dict.fromkeys(
        ["MAROB", "NTNU", "PORTO1", "PORTO2"], "available"
    )

    rig.bus.publish(protocol.COMMANDS, protocol.command_message("r3", "start", plan=plan))
    rig.bus.pump()
    assert replies[-1]["request_id"] == "r3" and replies[-1]["ok"] is True  # all fresh: at once

    rig.bus.publish(protocol.COMMANDS, protocol.command_message("r4", "fleet_remove", vehicle="NTNU"))
    rig.bus.publish(protocol.COMMANDS, protocol.command_message("r5", "fleet_remove"))
    rig.bus.pump()
    assert replies[-2]["ok"] is False and "NTNU is in active mission 'relay'" in str(replies[-2]["error"])
    assert replies[-1]["ok"] is False and "field 'vehicle'" in str(replies[-1]["error"])


def test_a_dropped_vehicle_gets_nothing_after_a_restart(dropping: Rig) -> None:
    rig = dropping
    rig.fleet.state("NTNU")
    rig.manager.start_mission(RELAY)
    rig.clock.advance(5)
    rig.manager.tick()
    rig.bus.pump()
    assert rig.manager.missions["relay"].state is MissionState.ACTIVE
    rig.manager.detach()
    restarted = MissionManager(rig.graph, rig.history, rig.bus, clock=rig.clock)
    restarted.attach()
    assert restarted.restore() == ["relay"]
    rig.bus.pump()
    assert rig.fleet["MAROB"].tasks == []
    marob = restarted.missions["relay"].by_codename("MAROB")
    assert marob is not None and marob.finished and marob.current() is None


def test_a_vehicle_dropped_at_the_start_stays_dropped_after_a_restart(dropping: Rig) -> None:
    rig = dropping
    rig.fleet.state("NTNU")
    rig.manager.start_mission(RELAY)
    rig.clock.advance(5)
    rig.manager.tick()
    rig.bus.pump()
    rig.fleet.report("NTNU", "COMPLETED")
    rig.manager.detach()  # a restart: MAROB's SKIPPED actions come back as a plan with nothing left
    m = MissionManager(rig.graph, rig.history, rig.bus, clock=rig.clock)
    m.attach()
    m.restore()
    rig.manager = m
    rig.bus.pump()
    rt = m.missions["relay"]
    for _ in range(20):
        if not rt.state.is_active:
            break
        rig.fleet.report("NTNU", "COMPLETED")
    assert rt.state is MissionState.PARTIAL
    assert rt.summary()["vehicles"]["MAROB"]["outcome"] == "DROPPED"
