"""The console's state model and its feed from the manager, stepped without threads or sockets."""

from __future__ import annotations

import json
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from mtrr_kg.manager import MissionManager
from mtrr_kg.model import MissionState, Notification, StateVector
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock, ScriptedFleet
from mtrr_kg.transport import InProcessBus
from mtrr_kg.web.console.feed import ConsoleFeed, geometry, mission_view
from mtrr_kg.web.console.state import ConsoleState, severity
from tests.conftest import EXAMPLES

T0 = datetime(2026, 12, 15, 12, 0, tzinfo=UTC)


def vector(codename: str, seconds: float, lat: float = 63.44, lon: float = 10.35) -> StateVector:
    return StateVector(
        codename, T0 + timedelta(seconds=seconds), lat, lon, 5.0, 20.0, 1.5, 90.0, f"{seconds}"
    )


def note(kind: str, **detail: object) -> Notification:
    return Notification(T0, "m", "NTNU", kind, detail)


# ---------------------------------------------------------------------- the model alone
def test_events_are_numbered_without_gaps_and_replayed_from_the_ring() -> None:
    state = ConsoleState(buffer=10, epoch="e1")
    for i in range(5):
        state.add_vectors([vector("NTNU", i)])
    assert state.seq == 5
    snapshot, events = state.since("e1:2")
    assert snapshot is None
    assert [e.seq for e in events] == [3, 4, 5]
    assert [json.loads(e.data)["t"] for e in events] == [
        vector("NTNU", i).time.timestamp() for i in (2, 3, 4)
    ]
    assert state.since("e1:5") == (None, [])


def test_a_client_too_far_behind_or_from_another_run_gets_a_snapshot() -> None:
    state = ConsoleState(buffer=3, epoch="e1")
    for i in range(6):
        state.add_vectors([vector("NTNU", i)])
    # The ring holds 4..6: a client that saw 3 misses nothing, one that saw 2 would miss 3.
    assert [e.seq for e in state.since("e1:3")[1]] == [4, 5, 6]
    for stale in ("e1:2", "e0:6", "garbage", None, "e1:99"):
        snapshot, events = state.since(stale)
        assert snapshot is not None and events == [], stale
        assert snapshot["seq"] == 6 and snapshot["epoch"] == "e1"
    assert state.events_after(2) is None
    assert [e.seq for e in state.events_after(4) or []] == [5, 6]


def test_positions_trails_and_late_vectors() -> None:
    state = ConsoleState(epoch="e", trail_seconds=10, trail_points=100)
    state.add_vectors([vector("A", s, lat=63.0 + s / 100) for s in range(0, 30, 2)])
    state.add_vectors([vector("A", 5, lat=1.0)])  # late: does not move the vehicle back
    snap = state.snapshot()
    (pos,) = snap["positions"]
    assert pos["vehicle"] == "A" and pos["lat"] == pytest.approx(63.28)
    # Only the last 10 s of track are kept: t = 18 … 28.
    assert [p[0] for p in snap["trails"]["A"]] == pytest.approx([63.0 + s / 100 for s in range(18, 30, 2)])


def test_unchanged_fleet_or_mission_views_make_no_event() -> None:
    state = ConsoleState(epoch="e")
    state.set_fleet([{"codename": "A", "availability": "available"}])
    state.set_fleet([{"codename": "A", "availability": "available"}])
    view = {"mission": "m", "state": "ACTIVE", "vehicles": [], "proposals": []}
    state.set_mission(view)
    state.set_mission(dict(view))
    assert state.seq == 2
    state.set_fleet([{"codename": "A", "availability": "stale"}])
    assert state.seq == 3


def test_alerts_have_severities_and_are_acknowledged_once() -> None:
    state = ConsoleState(epoch="e")
    low = state.add_notification(note("event_inferred", **{"class": "LowBattery"}))
    lost = state.add_notification(note("event_inferred", **{"class": "LostContact"}))
    info = state.add_notification(note("mission_started"))
    assert (low["severity"], lost["severity"], info["severity"]) == ("warning", "critical", "info")
    assert severity(note("vehicle_event", severity="critical")) == "critical"
    assert severity(note("vehicle_event", severity="<script>")) == "info"
    seq = state.seq
    assert state.acknowledge(low["id"], "alice")["acknowledged"] == "alice"
    assert state.acknowledge(low["id"], "bob")["acknowledged"] == "alice"  # the first one counts
    assert state.seq == seq + 1
    with pytest.raises(KeyError):
        state.acknowledge(999, "alice")


def test_geometry_reads_wkt_with_or_without_crs_and_never_fails() -> None:
    assert geometry("POINT(10.35 63.44)") == {"type": "Point", "coordinates": (10.35, 63.44)}
    crs = "<http://www.opengis.net/def/crs/OGC/1.3/CRS84> POINT(1 2)"
    assert geometry(crs) == {"type": "Point", "coordinates": (1.0, 2.0)}
    assert geometry("POLYGON((") is None and geometry(None) is None


# ---------------------------------------------------------------------- fed by a manager
@pytest.fixture
def stores(tmp_path: Path) -> Iterator[tuple[object, History]]:
    graph = open_graph_store("memory:")
    history = History(f"sqlite:///{tmp_path / 'history.sqlite'}")
    yield graph, history
    history.close()
    graph.close()


def _manager(stores: tuple[object, History], bus: InProcessBus) -> MissionManager:
    graph, history = stores
    m = MissionManager(graph, history, bus, clock=FakeClock())  # type: ignore[arg-type]
    m.attach()
    return m


def _mission(state: ConsoleState, mission_id: str) -> dict[str, Any]:
    found: dict[str, Any] = next(m for m in state.snapshot()["missions"] if m["mission"] == mission_id)
    return found


def _places(view: dict[str, object], vehicle: str) -> list[str]:
    vehicles = view["vehicles"]
    assert isinstance(vehicles, list)
    v = next(v for v in vehicles if v["vehicle"] == vehicle)
    return [t["place"] for t in v["tasks"]]


def test_feed_follows_a_mission_task_by_task_and_vehicle_by_vehicle(
    stores: tuple[object, History],
) -> None:
    bus = InProcessBus()
    fleet = ScriptedFleet(bus)
    manager = _manager(stores, bus)
    state = ConsoleState(epoch="e")
    ConsoleFeed(manager, state).attach()
    result = manager.start_mission(EXAMPLES / "plan-trial.ttl", EXAMPLES / "fleet.ttl")
    bus.pump()
    assert result.accepted, result.explain()
    view = view_started = _mission(state, "trial")
    assert view["state"] == "ACTIVE" and view["area"]["type"] == "Polygon"
    places = _places(view, "NTNU")
    assert places[0] == "current" and set(places[1:]) == {"queued"}
    seq = state.seq
    fleet.report("NTNU", "COMPLETED")
    view = _mission(state, "trial")
    assert _places(view, "NTNU")[:2] == ["done", "current"]
    assert state.seq > seq  # pushed by the task hook, not by polling
    fleet.state("NTNU", lat=63.441, lon=10.351)
    (pos,) = [p for p in state.snapshot()["positions"] if p["vehicle"] == "NTNU"]
    assert (pos["lat"], pos["lon"]) == (63.441, 10.351)
    manager.pause("trial")
    assert _mission(state, "trial")["state"] == "PAUSED"
    ntnu = next(v for v in _mission(state, "trial")["vehicles"] if v["vehicle"] == "NTNU")
    first, current = ntnu["tasks"][:2]
    assert first["since"] > view_started["timings"]["started"]  # completed after the start
    assert current["since"] >= first["since"]
    assert _mission(state, "trial")["timings"]["ended"] is None
    kinds = [a["kind"] for a in state.snapshot()["alerts"]]
    assert "mission_started" in kinds and "mission_paused" in kinds
    rows = {r["codename"]: r for r in state.snapshot()["fleet"]}
    assert rows["NTNU"]["availability"] == "available" and rows["NTNU"]["mission"] == "trial"
    manager.abort("trial")
    assert _mission(state, "trial")["timings"]["ended"] is not None
    assert {r["codename"]: r for r in state.snapshot()["fleet"]}["NTNU"]["mission"] is None


def test_after_a_restart_the_console_shows_restored_missions_in_their_true_state(
    stores: tuple[object, History],
) -> None:
    bus = InProcessBus()
    fleet = ScriptedFleet(bus)
    manager = _manager(stores, bus)
    state0 = ConsoleState(epoch="e1")
    ConsoleFeed(manager, state0).attach()
    assert manager.start_mission(EXAMPLES / "plan-trial.ttl", EXAMPLES / "fleet.ttl").accepted
    bus.pump()
    fleet.report("NTNU", "COMPLETED")
    manager.pause("trial")
    manager.writer.flush()
    started = _mission(state0, "trial")["timings"]["started"]
    assert started is not None
    manager.detach()
    # A new manager on the same stores: the console built after its restore sees the truth.
    restarted = _manager(stores, bus)
    assert restarted.restore() == ["trial"]
    state = ConsoleState(epoch="e2")
    ConsoleFeed(restarted, state).attach()
    view = _mission(state, "trial")
    assert view["state"] == MissionState.PAUSED.value
    assert _places(view, "NTNU")[:2] == ["done", "current"]
    fresh = mission_view(restarted.missions["trial"])
    assert [[t["state"] for t in v["tasks"]] for v in view["vehicles"]] == [
        [t["state"] for t in v["tasks"]] for v in fresh["vehicles"]
    ]
    # The timings summary survives too: the start as the history recorded it (during the start,
    # just before the live console saw its notification).
    record = stores[1].mission("trial")
    assert record is not None
    assert view["timings"] == {"started": record.created.isoformat().replace("+00:00", "Z"), "ended": None}
    assert view["timings"]["started"] <= started


def test_a_failing_console_never_fails_a_report(stores: tuple[object, History]) -> None:
    bus = InProcessBus()
    fleet = ScriptedFleet(bus)
    manager = _manager(stores, bus)
    state = ConsoleState(epoch="e")
    ConsoleFeed(manager, state).attach()

    def broken() -> None:
        raise RuntimeError("display down")

    state.listen(broken)
    assert manager.start_mission(EXAMPLES / "plan-trial.ttl", EXAMPLES / "fleet.ttl").accepted
    bus.pump()
    assert manager.handle_task_status is not None
    fleet.report("NTNU", "COMPLETED")
    assert manager.missions["trial"].by_codename("NTNU").cursor == 1  # type: ignore[union-attr]


# ---------------------------------------------------------------------- the push stream, no sockets
def _messages(chunk: bytes) -> list[tuple[str, str]]:
    """(id, event) of every SSE message in one write."""
    out = []
    for block in chunk.decode().split("\n\n"):
        fields = dict(line.split(": ", 1) for line in block.splitlines() if ": " in line)
        if "event" in fields:
            out.append((fields["id"], fields["event"]))
    return out


def test_stream_replays_then_follows_and_restarts_a_client_the_ring_left_behind() -> None:
    import asyncio

    from mtrr_kg.web.console.stream import Hub, events

    async def scenario() -> None:
        state = ConsoleState(buffer=4, epoch="e")
        hub = Hub(state)
        for i in range(3):
            state.add_vectors([vector("A", i)])
        stream = events(hub, "e:1")  # saw event 1: gets 2 and 3 in one write
        assert _messages(await anext(stream)) == [("e:2", "vehicle"), ("e:3", "vehicle")]
        waiting = asyncio.ensure_future(anext(stream))
        await asyncio.sleep(0.1)
        assert not waiting.done()  # nothing new: it waits (up to the 15 s keep-alive)
        # Vectors committed on another thread (the intake's): the hub wakes the stream at once.
        await asyncio.to_thread(state.add_vectors, [vector("A", 10), vector("A", 11)])
        assert _messages(await asyncio.wait_for(waiting, 5)) == [("e:4", "vehicle"), ("e:5", "vehicle")]
        for i in range(20, 30):  # more than the ring holds, while this client is not reading
            state.add_vectors([vector("A", i)])
        assert _messages(await asyncio.wait_for(anext(stream), 5)) == [("e:15", "snapshot")]
        state.add_vectors([vector("A", 40)])
        assert _messages(await asyncio.wait_for(anext(stream), 5)) == [("e:16", "vehicle")]
        fresh = events(hub, None)
        assert _messages(await anext(fresh)) == [("e:16", "snapshot")]
        await stream.aclose()
        await fresh.aclose()

    asyncio.run(scenario())
