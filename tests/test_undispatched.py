"""A status for a task never dispatched is recorded as not accepted, with a notification (issue 14,
item 9): a vehicle cannot have completed work it was never sent."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from mtrr_kg import protocol
from mtrr_kg.manager import MissionManager
from mtrr_kg.model import Notification, TaskState, TaskStatus, TaskStatusReport
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock
from mtrr_kg.transport import InProcessBus
from tests.reliability import FLEET, plan_text

T0 = datetime(2026, 12, 12, 10, tzinfo=UTC)


class Rig:
    def __init__(self, tmp_path: Path) -> None:
        self.graph = open_graph_store("memory:")
        self.history = History(f"sqlite:///{tmp_path / 'h.sqlite'}")
        self.bus = InProcessBus()
        self.manager = MissionManager(self.graph, self.history, self.bus, clock=FakeClock())
        self.notes: list[Notification] = []
        self.manager.observe(self.notes.append)
        self.manager.attach()
        self.n = 0

    def report(
        self, vehicle: str, mission: str, task: str, status: TaskStatus = TaskStatus.COMPLETED
    ) -> None:
        self.n += 1
        r = TaskStatusReport(vehicle, mission, task, status, T0 + timedelta(seconds=self.n), f"r-{self.n}")
        self.bus.publish(protocol.status_topic(vehicle), protocol.status_message(r), qos=1)
        self.bus.pump()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    yield r
    r.history.close()
    r.graph.close()


def _busiest(rig: Rig, mission: str) -> tuple[str, list[str]]:
    rt = rig.manager.missions[mission]
    vv = max(rt.vehicles.values(), key=lambda v: len(v.tasks))
    assert len(vv.tasks) >= 4
    return vv.codename, [t.task for t in vv.tasks]


def test_completed_for_undispatched_tasks_of_a_paused_mission_counts_for_nothing(rig: Rig) -> None:
    assert rig.manager.start_mission(plan_text("p1"), FLEET).accepted
    codename, tasks = _busiest(rig, "p1")
    rig.manager.pause("p1")
    rig.report(codename, "p1", tasks[0])  # the one task it was sent: accepted
    for task in tasks[1:4]:  # three it was never sent
        rig.report(codename, "p1", task)
    summary = rig.manager.status("p1")[0]["vehicles"][codename]
    assert summary["done"] == 1, "only the dispatched task counts as done"
    states = rig.history.task_states("p1")
    assert states[tasks[0]] is TaskState.COMPLETED
    assert all(states[t] is TaskState.PENDING for t in tasks[1:4])
    records = [r for r in rig.history.status_reports("p1") if r.report.vehicle == codename]
    assert [r.accepted for r in records] == [True, False, False, False]
    assert all(r.note == "task was never dispatched to the vehicle" for r in records[1:])
    told = [n for n in rig.notes if n.kind == "report_not_accepted"]
    assert len(told) == 1 and told[0].vehicle == codename and told[0].detail["task"] == tasks[1]
    # Resumed, the next task is sent, and its COMPLETED is accepted.
    rig.manager.resume("p1")
    sent = [p for t, p in rig.bus.log if t == protocol.tasks_topic(codename)]
    assert len(sent) == 2 and tasks[1].encode() in sent[-1]
    rig.report(codename, "p1", tasks[1])
    assert rig.manager.status("p1")[0]["vehicles"][codename]["done"] == 2


def test_a_status_for_a_task_ahead_in_an_active_plan_is_not_accepted(rig: Rig) -> None:
    assert rig.manager.start_mission(plan_text("p2"), FLEET).accepted
    codename, tasks = _busiest(rig, "p2")
    rig.report(codename, "p2", tasks[2], TaskStatus.RUNNING)
    assert rig.history.task_states("p2")[tasks[2]] is TaskState.PENDING
    assert [n.detail["reason"] for n in rig.notes if n.kind == "report_not_accepted"] == [
        "task was never dispatched to the vehicle"
    ]
