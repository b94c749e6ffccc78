"""The manager's rooms over one state object and one bundle of ports (mtrr_kg/mission/): a room runs
on a book and ports a test builds; notifications go only to the sinks given; a mission's end hook
runs once, after the lock is released."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from mtrr_kg import protocol
from mtrr_kg.gate import ReportGate
from mtrr_kg.inference import InferenceEngine
from mtrr_kg.limits import Limits
from mtrr_kg.manager import MissionManager
from mtrr_kg.mission import fleet as fleet_room
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import Book
from mtrr_kg.model import Notification
from mtrr_kg.registry import Availability
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter
from mtrr_kg.testing import FakeClock, ScriptedFleet
from mtrr_kg.transport import InProcessBus
from tests.conftest import EXAMPLES

FLEET = EXAMPLES / "fleet.ttl"
FIG4 = EXAMPLES / "plan-fig4.ttl"


@pytest.fixture
def history(tmp_path: Path) -> Iterator[History]:
    h = History(f"sqlite:///{tmp_path / 'history.sqlite'}")
    yield h
    h.close()


def test_a_room_is_a_function_over_a_book_and_ports_a_test_builds(history: History) -> None:
    graph = open_graph_store("memory:")
    bus = InProcessBus()
    clock = FakeClock()
    book = Book()
    seen: list[Notification] = []
    limits = Limits(max_report_rate=0)
    ports = Ports(
        graph,
        history,
        bus,
        GraphWriter(history, graph, replay=False),
        limits,
        ReportGate(limits, book.knows),
        InferenceEngine(graph),
        clock=clock,
    )
    ports.observers.notifications.append(seen.append)
    book.codename_iris["NTNU"] = "https://example.org/NTNU"
    fleet_room.request_state(book, ports, ["NTNU"])
    assert bus.messages(protocol.control_topic("NTNU")), "REPORT_STATE went out on the bus given"
    assert book.registry.deadline("NTNU") is not None, "the request timeout runs on the book's registry"
    fleet_room.heard(book, ports, "NTNU")
    assert book.registry.state("NTNU", clock()) is Availability.AVAILABLE
    assert [n.kind for n in seen] == ["vehicle_available"]
    assert history.notifications() == [], "only the sinks registered on the ports hear of it"
    graph.close()


def test_notifications_go_only_to_the_sinks_given(history: History) -> None:
    graph = open_graph_store("memory:")
    bus = InProcessBus()
    mine: list[Notification] = []
    manager = MissionManager(graph, history, bus, clock=FakeClock(), sinks=[mine.append])
    manager.notify("fleet_loaded", None, None, {"vehicles": []})
    assert [n.kind for n in mine] == ["fleet_loaded"]
    assert history.notifications() == [] and not bus.messages(protocol.NOTIFICATIONS)
    graph.close()


def test_the_default_sinks_record_then_publish(history: History) -> None:
    graph = open_graph_store("memory:")
    bus = InProcessBus()
    manager = MissionManager(graph, history, bus, clock=FakeClock())
    manager.notify("fleet_loaded", None, None, {"vehicles": []})
    assert [n.kind for n in history.notifications()] == ["fleet_loaded"]
    assert len(bus.messages(protocol.NOTIFICATIONS)) == 1
    graph.close()


def test_a_missions_end_hook_runs_once_after_the_lock_is_released(history: History) -> None:
    graph = open_graph_store("memory:")
    bus = InProcessBus()
    ended: list[tuple[str, bool]] = []

    def hook(manager: MissionManager, mission_id: str) -> None:
        # Another thread can take the lock: the hook does not hold it.
        free: list[bool] = []

        def take() -> None:
            got = manager._lock.acquire(timeout=5)
            free.append(got)
            if got:
                manager._lock.release()

        probe = threading.Thread(target=take)
        probe.start()
        probe.join()
        ended.append((mission_id, free[0]))

    manager = MissionManager(graph, history, bus, clock=FakeClock(), mission_end=hook)
    manager.attach()
    vehicles = ScriptedFleet(bus)
    assert manager.start_mission(FIG4, FLEET).accepted
    bus.pump()
    manager.abort("fig4", "NTNU")
    assert ended == []
    for vv in list(manager.missions["fig4"].vehicles.values()):
        if not vv.finished:
            manager.abort("fig4", vv.codename)
    assert ended == [("fig4", True)]
    assert not manager.missions["fig4"].state.is_active
    del vehicles
    graph.close()


HOVER = """
@prefix mtrr: <https://w3id.org/mtrr#> .
@prefix m: <https://example.org/trondheim/mission/fig4/> .
@prefix geo: <http://www.opengis.net/ont/geosparql#> .
@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .
m:ntnu-hover a mtrr:HighLevelAction ; mtrr:taskType mtrr:TRANSIT ; mtrr:sequence 1 ;
    mtrr:target [ a geo:Geometry ; geo:asWKT "POINT(10.3550 63.4450)"^^geo:wktLiteral ] ;
    mtrr:depth "10.0"^^xsd:decimal .
"""
M4 = "https://example.org/trondheim/mission/fig4/"
SEQUENCES = """PREFIX mtrr: <https://w3id.org/mtrr#>
SELECT ?a ?seq WHERE { GRAPH ?g { ?a a mtrr:HighLevelAction ; mtrr:assignedTo ?v ; mtrr:sequence ?seq } }"""


def _sequences(graph: object) -> list[tuple[str, int]]:
    rows = graph.select(SEQUENCES)  # type: ignore[attr-defined]
    return sorted((str(r["a"]), int(r["seq"])) for r in rows)


def test_a_plan_change_reaches_the_graph_through_the_journal_and_replays_to_the_same_graph(
    history: History,
) -> None:
    graph = open_graph_store("memory:")
    bus = InProcessBus()
    manager = MissionManager(graph, history, bus, clock=FakeClock())
    manager.attach()
    vehicles = ScriptedFleet(bus)
    assert manager.start_mission(FIG4, FLEET).accepted
    bus.pump()
    manager.edit_plan("fig4", "NTNU", "insert", after=M4 + "ntnu-h1", actions=HOVER)
    assert [e.kind for e in history.journal_after(0, 10_000)].count("plan") == 1
    seqs = dict(_sequences(graph))
    assert len(seqs) == len(_sequences(graph)), "one sequence number per action: the old one went"
    assert seqs[M4 + "ntnu-hover"] == 2 and seqs[M4 + "ntnu-h2"] == 3 and seqs[M4 + "ntnu-h3"] == 4
    quads = graph.count()
    # A replay of the whole journal (a crash before the watermark was persisted) changes nothing.
    history.set_watermark("graph", 0)
    GraphWriter(history, graph).flush()
    assert dict(_sequences(graph)) == seqs and graph.count() == quads
    del vehicles
    graph.close()


def test_a_report_taken_while_a_start_waits_for_its_vehicle_is_journaled_with_the_plans_iri(
    history: History,
) -> None:
    # The start's fleet names the vehicle before it joins the registry (once every vehicle answered).
    # Journaled without its IRI, the vector was named by whatever the writer knew when it wrote it: a
    # minted IRI live, the fleet's in the replay after a crash, and the graph had both.
    from mtrr_kg.registry import AvailabilityPolicy
    from tests.test_station import vector

    graph = open_graph_store("memory:")
    bus = InProcessBus()
    manager = MissionManager(graph, history, bus, clock=FakeClock(), availability=AvailabilityPolicy())
    manager.attach()
    result = manager.start_mission(FIG4, FLEET)
    assert result.pending and "NTNU" in result.pending
    assert "NTNU" not in manager.codename_iris, "not registered while the start waits"
    bus.publish(protocol.state_topic("NTNU"), vector("NTNU", "early", manager.clock()))
    bus.pump()
    entries = [e for e in history.journal_after(0, 10_000) if e.kind == "sv"]
    assert [e.payload[-1] for e in entries] == ["https://example.org/trondheim/fleet/NTNU"]
    graph.close()
