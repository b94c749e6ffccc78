"""mtrr_kg.testing, the rig shipped for users: its parts, and the example of docs/testing.md."""

from __future__ import annotations

import json
import re
import socket
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from mtrr_kg import protocol
from mtrr_kg.testing import (
    FakeClock,
    InProcessBus,
    ManagerRig,
    ScriptedFleet,
    manager_rig,
    state_vector,
    task_status,
    wait_for,
    wait_until,
)
from mtrr_kg.testing.network import free_port, wait_for_port
from mtrr_kg.transport.inprocess import InProcessBus as TransportBus
from tests.conftest import EXAMPLES, REPO

FLEET = EXAMPLES / "fleet.ttl"
FIG4 = EXAMPLES / "plan-fig4.ttl"


# ---------------------------------------------------------------- the clock
def test_the_fake_clock_moves_one_second_per_reading_by_default() -> None:
    clock = FakeClock()
    first, second = clock(), clock()
    assert second - first == timedelta(seconds=1) and first == clock.start + timedelta(seconds=1)
    assert first.tzinfo is not None
    assert clock.monotonic() == 2.0


def test_a_fake_clock_with_no_step_stands_still_until_advanced() -> None:
    start = datetime(2030, 1, 1, tzinfo=UTC)
    clock = FakeClock(start, step=0)
    assert clock() == clock() == start
    assert clock.advance(90) == start + timedelta(seconds=90) == clock.wall()
    assert clock.monotonic() == 90.0
    assert FakeClock(step=timedelta(milliseconds=10))() == FakeClock().start + timedelta(milliseconds=10)


@pytest.mark.parametrize(
    "make",
    [
        lambda: FakeClock(datetime(2030, 1, 1)),  # naive: the manager's times are aware
        lambda: FakeClock(step=-1),
        lambda: FakeClock().advance(-1),
    ],
)
def test_a_fake_clock_refuses_time_going_back_or_a_naive_start(make: Any) -> None:
    with pytest.raises(ValueError, match="FakeClock"):
        make()


# ---------------------------------------------------------------- the bus and the fleet
def test_the_bus_is_the_transport_s_own_not_a_copy() -> None:
    assert InProcessBus is TransportBus


def test_the_scripted_fleet_records_what_each_vehicle_is_sent() -> None:
    bus = InProcessBus()
    fleet = ScriptedFleet(bus)
    bus.publish(protocol.tasks_topic("NTNU"), {"mission": "m", "task": "t1"})
    bus.publish(protocol.tasks_topic("NTNU"), {"mission": "m", "tasks": [{"task": "t1"}]})
    bus.publish(protocol.control_topic("PORTO1"), {"command": "ABORT", "mission": "m"})
    assert fleet.vehicles == {}  # nothing delivered before the bus is pumped
    bus.pump()
    assert fleet["NTNU"].last_task == "t1" and len(fleet["NTNU"].plans) == 1
    assert fleet["PORTO1"].controls == [{"command": "ABORT", "mission": "m"}]


def test_the_scripted_fleet_reports_on_the_last_task_with_its_own_clock() -> None:
    bus = InProcessBus()
    fleet = ScriptedFleet(bus, clock=FakeClock(datetime(2031, 5, 1, tzinfo=UTC)))
    got: list[dict[str, Any]] = []
    bus.subscribe("mtrr/vehicles/+/#", lambda topic, data: got.append({"topic": topic, **json.loads(data)}))
    bus.publish(protocol.tasks_topic("NTNU"), {"mission": "m", "task": "t1"})
    bus.pump()
    msg_id = fleet.report("NTNU", "RUNNING")
    fleet.state("NTNU", battery=50.0)
    status, vector = (g for g in got if not g["topic"].endswith("/tasks"))
    assert status["topic"] == protocol.status_topic("NTNU") and status["msg_id"] == msg_id
    assert (status["mission"], status["task"], status["status"]) == ("m", "t1", "RUNNING")
    assert status["time"] == "2031-05-01T00:00:01Z"
    assert vector["topic"] == protocol.state_topic("NTNU") and vector["battery"] == 50.0
    assert vector["time"] == "2031-05-01T00:00:02Z" and vector["msg_id"] != msg_id


def test_payloads_override_fields_in_place() -> None:
    sv = state_vector("NTNU", time=datetime(2030, 1, 1, tzinfo=UTC), msg_id="a", depth=9.0, battery=3.0)
    assert sv["time"] == "2030-01-01T00:00:00Z" and sv["depth"] == 9.0 and sv["battery"] == 3.0
    assert list(sv)[:3] == ["vehicle", "time", "lat"] and list(sv)[-1] == "battery"
    protocol.parse_state_vector(protocol.state_topic("NTNU"), json.dumps(sv).encode())
    ts = task_status(
        "NTNU", mission="m", task="t", status="COMPLETED", time="2030-01-01T00:00:00Z", msg_id="b"
    )
    parsed = protocol.parse_task_status(protocol.status_topic("NTNU"), json.dumps(ts).encode())
    assert parsed.task == "t" and parsed.mission == "m"


# ---------------------------------------------------------------- the manager rig
def test_the_rig_runs_a_mission_and_keeps_every_notification(tmp_path: Path) -> None:
    with manager_rig(tmp_path, fleet=FLEET) as rig:
        assert (tmp_path / "history.sqlite").exists()
        assert rig.kinds()[0] == "fleet_loaded"
        assert rig.manager.start_mission(FIG4).accepted
        rig.bus.pump()
        assert rig.of("mission_started") and rig.fleet["NTNU"].tasks
        for codename in ("NTNU", "PORTO1", "PORTO2"):
            rig.finish(codename)
        assert rig.manager.status("fig4")[0]["state"] == "COMPLETED"
        assert rig.manager.clock is rig.clock


def test_the_rig_closes_its_stores_after_the_block() -> None:
    with manager_rig() as rig:
        graph = rig.graph
    with pytest.raises(Exception):  # noqa: B017  (each back end has its own "closed" error)
        graph.select("SELECT * WHERE { ?s ?p ?o } LIMIT 1")


def test_finish_gives_up_on_a_vehicle_that_never_finishes() -> None:
    with manager_rig(fleet=FLEET) as rig:
        assert rig.manager.start_mission(FIG4).accepted
        rig.bus.pump()
        with pytest.raises(AssertionError, match="did not finish in 1 reports"):
            rig.finish("PORTO1", limit=1)


class MyRig(ManagerRig):
    def first_task(self, codename: str) -> str:
        return str(self.fleet[codename].tasks[0]["task"])


def test_a_restarted_rig_restores_the_mission_on_a_clock_of_its_choosing() -> None:
    with MyRig.open(fleet=FLEET) as rig:
        assert rig.manager.start_mission(FIG4).accepted
        rig.bus.pump()
        first = rig.first_task("NTNU")
        old = rig.manager
        clock = FakeClock(datetime(2027, 1, 1, tzinfo=UTC))
        restarted = rig.restart(clock=clock)
        assert restarted is rig.manager and restarted is not old and rig.clock is clock
        assert restarted.restore() == ["fig4"]
        assert rig.first_task("NTNU") == first


# ---------------------------------------------------------------- waiting and ports
def test_waiting_times_out_naming_what_it_waited_for() -> None:
    with pytest.raises(AssertionError, match="waiting for the moon"):
        wait_until(lambda: False, 0.05, "the moon", step=0.01)
    with pytest.raises(AssertionError, match="waiting for nothing"):
        wait_for(lambda: 0, 0.05, "nothing", every=0.01)
    values = iter([0, "", "here"])
    assert wait_for(lambda: next(values), 1.0, "a value", every=0.0) == "here"


def test_ports_are_loopback_only() -> None:
    port = free_port()
    with pytest.raises(ValueError, match="not a loopback address"):
        wait_for_port("192.0.2.1", port)
    with pytest.raises(RuntimeError, match=r"did not listen on 127\.0\.0\.1"):
        wait_for_port("127.0.0.1", port, timeout=0.1)
    with socket.socket() as server:
        server.bind(("127.0.0.1", port))
        server.listen()
        wait_for_port("127.0.0.1", port, timeout=5)


# ---------------------------------------------------------------- docs/testing.md
def _doc_example() -> str:
    text = (REPO / "docs" / "testing.md").read_text()
    [block] = re.findall(r"```python\n(.*?)```", text, re.S)
    return str(block)


def test_the_documented_example_runs() -> None:
    namespace: dict[str, Any] = {"__name__": "docs_testing_example"}
    exec(compile(_doc_example(), "docs/testing.md", "exec"), namespace)
    tests = [fn for name, fn in namespace.items() if name.startswith("test_") and callable(fn)]
    assert len(tests) == 2
    for fn in tests:
        fn()
