"""The MTRR activities, stepped one call at a time on the in-process bus and an in-memory graph."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import cast

import pytest
from rdflib import Literal

from mtrr_kg import protocol, vocab
from mtrr_kg.errors import MissionError, UnknownMission
from mtrr_kg.manager import MissionManager
from mtrr_kg.model import MissionState, TaskState
from mtrr_kg.testing import FakeClock, ManagerRig
from tests.conftest import DATA, EXAMPLES

FLEET = EXAMPLES / "fleet.ttl"
FIG4 = EXAMPLES / "plan-fig4.ttl"
RELAY = EXAMPLES / "plan-relay.ttl"
MAROB_ONLY = DATA / "manager" / "plan-marob.ttl"
F = "https://example.org/trondheim/fleet/"
M4 = "https://example.org/trondheim/mission/fig4/"


class Rig(ManagerRig):
    def new_manager(self) -> MissionManager:
        """A second manager on the same stores and bus: a restart."""
        return self.restart(clock=FakeClock())


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    with Rig.open(tmp_path) as r:
        yield r


def run_to_end(rig: Rig, mission: str, limit: int = 200) -> None:
    """Every vehicle completes whatever it was last sent, until the mission is over."""
    for _ in range(limit):
        rt = rig.manager.missions[mission]
        if not rt.state.is_active:
            return
        for vv in rt.vehicles.values():
            if not vv.finished and vv.dispatched:
                rig.fleet.report(vv.codename, "COMPLETED")
    raise AssertionError("mission did not end")


# ---------------------------------------------------------------- start
def test_start_dispatches_first_task_at_the_level_each_vehicle_plans_at(rig: Rig) -> None:
    result = rig.manager.start_mission(FIG4, FLEET)
    rig.bus.pump()
    assert result.accepted, result.explain()
    assert result.first_tasks == {
        "NTNU": M4 + "ntnu-h1",
        "PORTO1": M4 + "porto1-l1",
        "PORTO2": M4 + "porto2-l1",
    }
    ntnu = rig.fleet["NTNU"].tasks
    assert [t["level"] for t in ntnu] == ["high"] and ntnu[0]["type"] == "TRANSIT"
    porto = rig.fleet["PORTO1"].tasks[0]
    assert porto["level"] == "low" and porto["type"] == "GOTO_WAYPOINT" and porto["seq"] == 1
    assert porto["params"]["target"] == "POINT(10.3650 63.4400)"
    assert porto["params"]["depth"] == 8.0
    assert "MAROB" not in rig.fleet.vehicles  # not assigned: nothing sent
    assert rig.history.mission("fig4") is not None
    assert "mission_started" in rig.kinds()


def test_start_records_each_sub_activity_timing(rig: Rig) -> None:
    rig.manager.start_mission(FIG4, FLEET)
    subs = {t.sub for t in rig.history.timings("fig4") if t.activity == "start"}
    assert {
        "validate",
        "store_coordinates",
        "store_plan",
        "store_vehicles",
        "parse_vehicles",
        "subscribe",
        "publish_first",
        "other",
    } <= subs


def test_invalid_plan_is_refused_with_its_explanation_and_nothing_is_stored(rig: Rig) -> None:
    result = rig.manager.start_mission(EXAMPLES / "plan-invalid-legacy.ttl", FLEET)
    assert not result.accepted
    assert any("low-level" in r for r in result.reasons), result.reasons
    assert rig.history.mission("bad-legacy") is None
    assert rig.graph.count() == 0
    assert rig.kinds() == ["mission_refused"]


def test_mission_id_in_use_is_refused(rig: Rig) -> None:
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    again = rig.manager.start_mission(FIG4, FLEET)
    assert not again.accepted
    assert any("fig4" in r for r in again.reasons)


def test_busy_vehicle_is_refused_but_disjoint_missions_run_at_once(rig: Rig) -> None:
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    relay = rig.manager.start_mission(RELAY, FLEET)  # NTNU is busy in fig4
    assert not relay.accepted
    assert any("NTNU" in r or "busy" in r for r in relay.reasons), relay.reasons
    marob = rig.manager.start_mission(MAROB_ONLY)  # the fleet is known from the first start
    assert marob.accepted, marob.explain()
    rig.bus.pump()
    assert rig.fleet["MAROB"].tasks[0]["mission"] == "marob-only"


# ---------------------------------------------------------------- task reports
def test_fig4_runs_to_completion_in_plan_order(rig: Rig) -> None:
    rig.manager.start_mission(FIG4, FLEET)
    rig.bus.pump()
    run_to_end(rig, "fig4")
    assert rig.manager.missions["fig4"].state is MissionState.COMPLETED
    assert [t["task"] for t in rig.fleet["NTNU"].tasks] == [M4 + f"ntnu-h{i}" for i in (1, 2, 3)]
    assert [t["task"] for t in rig.fleet["PORTO2"].tasks] == [M4 + f"porto2-l{i}" for i in range(1, 9)]
    assert [t["seq"] for t in rig.fleet["PORTO1"].tasks] == list(range(1, 9))
    assert rig.kinds().count("vehicle_plan_finished") == 3
    assert rig.kinds()[-1] == "mission_completed"
    assert rig.history.mission("fig4").state is MissionState.COMPLETED  # type: ignore[union-attr]
    states = rig.history.task_states("fig4")
    assert states[M4 + "porto1-h2"] is TaskState.COMPLETED  # its low-level decomposition completed
    assert states[M4 + "ntnu-l3"] is TaskState.SKIPPED  # NTNU plans onboard: not its level
    assert {s for a, s in states.items() if "ntnu-l" not in a} == {TaskState.COMPLETED}
    assert len(rig.history.dispatches("fig4")) == 19


def test_relay_runs_to_completion_with_high_level_tasks_only(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    run_to_end(rig, "relay")
    assert rig.manager.missions["relay"].state is MissionState.COMPLETED
    assert [t["type"] for t in rig.fleet["MAROB"].tasks] == ["TRANSIT", "HOVER", "TRANSIT"]
    assert {t["level"] for t in rig.fleet["NTNU"].tasks} == {"high"}


def test_running_report_changes_state_but_dispatches_nothing(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.fleet.report("NTNU", "RUNNING")
    assert len(rig.fleet["NTNU"].tasks) == 1
    assert rig.history.task_states("relay")[rig.fleet["NTNU"].last_task] is TaskState.RUNNING


def test_duplicated_report_changes_nothing(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    first = rig.fleet["NTNU"].last_task
    msg = rig.fleet.report("NTNU", "COMPLETED")
    assert len(rig.fleet["NTNU"].tasks) == 2
    rig.fleet.report("NTNU", "COMPLETED", task=first, msg_id=msg)  # the acoustic link repeats it
    assert len(rig.fleet["NTNU"].tasks) == 2
    assert len(rig.history.status_reports("relay")) == 1


def test_stale_report_is_recorded_and_dispatches_nothing(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    first = rig.fleet["NTNU"].last_task
    rig.fleet.report("NTNU", "COMPLETED")
    outcome = rig.manager.handle_task_status(
        protocol.parse_task_status(
            protocol.status_topic("NTNU"),
            json.dumps(
                {
                    "vehicle": "NTNU",
                    "mission": "relay",
                    "task": first,
                    "status": "COMPLETED",
                    "time": "2026-12-12T10:00:00Z",
                    "msg_id": "late-copy",
                }
            ).encode(),
        )
    )
    assert outcome == "stale"
    assert len(rig.fleet["NTNU"].tasks) == 2
    stale = [r for r in rig.history.status_reports("relay") if r.report.msg_id == "late-copy"]
    assert len(stale) == 1 and not stale[0].accepted


@pytest.mark.parametrize(
    ("mission", "task", "reason"),
    [("nope", None, "unknown mission"), ("relay", "https://example.org/x", "not in the plan")],
)
def test_report_for_unknown_mission_or_task_is_refused_and_notified(
    rig: Rig, mission: str, task: str | None, reason: str
) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.fleet.report("NTNU", "COMPLETED", mission=mission, task=task)
    refused = [n for n in rig.notes if n.kind == "report_refused"]
    assert len(refused) == 1 and reason in refused[0].detail["reason"]
    assert len(rig.fleet["NTNU"].tasks) == 1


def test_report_from_vehicle_not_in_mission_is_refused(rig: Rig) -> None:
    rig.manager.start_mission(MAROB_ONLY, FLEET)
    rig.bus.pump()
    rig.fleet.report("PORTO1", "COMPLETED", mission="marob-only", task=rig.fleet["MAROB"].last_task)
    assert [n.detail["reason"] for n in rig.notes if n.kind == "report_refused"] == [
        "vehicle PORTO1 is not in mission 'marob-only'"
    ]


def test_malformed_message_is_refused_and_the_manager_goes_on(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.bus.publish(protocol.status_topic("NTNU"), b"{not json")
    rig.bus.publish(protocol.status_topic("NTNU"), {"vehicle": "MAROB", "mission": "relay"})  # spoofed
    rig.bus.pump()
    assert rig.kinds().count("message_refused") == 2
    rig.fleet.report("NTNU", "COMPLETED")
    assert len(rig.fleet["NTNU"].tasks) == 2


def test_failed_task_notifies_ends_that_plan_and_the_others_go_on(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.fleet.report("NTNU", "FAILED")
    assert "task_failed" in rig.kinds()
    rt = rig.manager.missions["relay"]
    assert rt.by_codename("NTNU").plan_state == "FAILED"  # type: ignore[union-attr]
    assert rt.state is MissionState.ACTIVE
    run_to_end(rig, "relay")
    assert len(rig.fleet["NTNU"].tasks) == 1 and len(rig.fleet["MAROB"].tasks) == 3
    assert rt.state is MissionState.FAILED
    states = rig.history.task_states("relay")
    assert sorted(s.value for s in states.values()).count("SKIPPED") == 2


# ---------------------------------------------------------------- abort, pause
def test_abort_one_vehicle_plan_the_others_go_on(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.manager.abort("relay", "MAROB")
    rig.bus.pump()
    assert rig.fleet["MAROB"].controls == [{"mission": "relay", "command": "ABORT"}]
    assert rig.fleet["NTNU"].controls == []
    rig.fleet.report("MAROB", "COMPLETED")  # late report for the aborted task
    assert len(rig.fleet["MAROB"].tasks) == 1
    run_to_end(rig, "relay")
    assert len(rig.fleet["NTNU"].tasks) == 3
    # MAROB's plan was aborted: the mission did not complete (issue 13.3).
    assert rig.manager.missions["relay"].state is MissionState.PARTIAL
    assert rig.history.task_states("relay")[rig.fleet["MAROB"].last_task] is TaskState.ABORTED


def test_abort_whole_mission_releases_its_vehicles(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.manager.abort("relay")
    rig.bus.pump()
    assert len(rig.fleet["MAROB"].controls) == 1 and len(rig.fleet["NTNU"].controls) == 1
    assert rig.history.mission("relay").state is MissionState.ABORTED  # type: ignore[union-attr]
    rig.fleet.report("NTNU", "COMPLETED")
    assert len(rig.fleet["NTNU"].tasks) == 1
    assert rig.manager.start_mission(MAROB_ONLY).accepted  # MAROB is free again
    with pytest.raises(MissionError):
        rig.manager.abort("relay")
    with pytest.raises(UnknownMission):
        rig.manager.abort("nope")


def test_pause_stops_dispatching_and_resume_continues(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.manager.pause("relay")
    rig.fleet.report("NTNU", "COMPLETED")
    assert len(rig.fleet["NTNU"].tasks) == 1
    assert rig.history.mission("relay").state is MissionState.PAUSED  # type: ignore[union-attr]
    rig.manager.resume("relay")
    rig.bus.pump()
    assert len(rig.fleet["NTNU"].tasks) == 2 and len(rig.fleet["MAROB"].tasks) == 1
    run_to_end(rig, "relay")
    assert rig.manager.missions["relay"].state is MissionState.COMPLETED


# ---------------------------------------------------------------- modes
def test_full_mode_sends_each_vehicle_its_whole_plan(rig: Rig) -> None:
    rig.manager.start_mission(FIG4, FLEET, mode="full")
    rig.bus.pump()
    assert [len(v.plans[0]["tasks"]) for v in (rig.fleet["NTNU"], rig.fleet["PORTO1"])] == [3, 8]
    for codename in ("NTNU", "PORTO1", "PORTO2"):
        for task in rig.fleet[codename].plans[0]["tasks"]:
            rig.fleet.report(codename, "COMPLETED", task=task["task"], mission="fig4")
    assert rig.manager.missions["fig4"].state is MissionState.COMPLETED
    assert all(not v.tasks for v in rig.fleet.vehicles.values())


# ---------------------------------------------------------------- restart
def test_restart_continues_with_no_missed_and_no_doubled_dispatch(rig: Rig) -> None:
    rig.manager.start_mission(FIG4, FLEET)
    rig.bus.pump()
    for _ in range(3):
        for v in ("NTNU", "PORTO1"):
            rig.fleet.report(v, "COMPLETED")
    sent_before = {v: len(rig.fleet[v].tasks) for v in ("NTNU", "PORTO1", "PORTO2")}
    restored = rig.new_manager().restore()
    rig.bus.pump()
    assert restored == ["fig4"]
    assert {v: len(rig.fleet[v].tasks) for v in sent_before} == sent_before  # nothing re-sent
    run_to_end(rig, "fig4")
    for v in ("NTNU", "PORTO1", "PORTO2"):
        ids = [t["task"] for t in rig.fleet[v].tasks]
        assert len(ids) == len(set(ids)), f"{v} got a task twice"
    assert len(rig.fleet["PORTO1"].tasks) == 8
    assert rig.manager.missions["fig4"].state is MissionState.COMPLETED


def test_restart_sends_a_task_whose_dispatch_was_lost(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    real_publish = rig.bus.publish

    def crash_on_tasks(topic: str, payload: object, qos: int = 1, on_sent: object = None) -> None:
        if topic.endswith("/tasks"):
            raise RuntimeError("power cut")  # the manager dies between commit and publish
        real_publish(topic, payload, qos, on_sent)  # type: ignore[arg-type]

    rig.bus.publish = crash_on_tasks  # type: ignore[method-assign]
    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    rig.bus.publish = real_publish  # type: ignore[method-assign]
    assert len(rig.fleet["NTNU"].tasks) == 1
    # The report is committed with the dispatch it causes (mtrr_kg/mission/handover.py): neither is
    # in the history, so the report was never acknowledged, and the broker delivers it again.
    assert msg_id not in {s.report.msg_id for s in rig.history.status_reports("relay")}
    rig.new_manager().restore()
    rig.bus.pump()
    assert len(rig.fleet["NTNU"].tasks) == 1
    rig.fleet.report("NTNU", "COMPLETED", msg_id=msg_id)  # the redelivery
    assert [t["task"].rsplit("/", 1)[-1] for t in rig.fleet["NTNU"].tasks] == ["auv-1", "auv-2"]


def test_restart_re_stores_a_plan_the_graph_lost(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.graph.clear()  # the embedded store lost everything not yet on disk
    rig.new_manager().restore()
    run_to_end(rig, "relay")
    assert rig.manager.missions["relay"].state is MissionState.COMPLETED


def test_restored_paused_mission_stays_paused(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.manager.pause("relay")
    rig.fleet.report("NTNU", "COMPLETED")
    m = rig.new_manager()
    m.restore()
    rig.bus.pump()
    assert len(rig.fleet["NTNU"].tasks) == 1
    m.resume("relay")
    rig.bus.pump()
    assert len(rig.fleet["NTNU"].tasks) == 2


# ---------------------------------------------------------------- environment and events
def test_state_vectors_reach_history_and_move_the_current_state_in_the_graph(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.fleet.state("NTNU", lat=63.4401, salinity=34.2)
    rig.fleet.state("NTNU", lat=63.4402)
    rig.fleet.state("MAROB", lat=63.4403, depth=0.0)
    assert rig.history.count("state_vectors") == 3
    rig.manager.writer.flush()
    rows = rig.graph.select(
        "PREFIX mtrr: <https://w3id.org/mtrr#> SELECT ?v ?lat WHERE { GRAPH ?g { ?v mtrr:currentState ?s } "
        "GRAPH ?h { ?s mtrr:latitude ?lat } }"
    )
    assert {str(r["v"]): float(cast(Literal, r["lat"]).toPython()) for r in rows} == {
        F + "NTNU": 63.4402,
        F + "MAROB": 63.4403,
    }


def test_event_report_is_stored_and_notified_once(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    event = {
        "vehicle": "NTNU",
        "time": "2026-12-12T10:00:00Z",
        "type": "leak",
        "severity": "critical",
        "description": "water in hull",
        "msg_id": "e1",
    }
    rig.bus.publish(protocol.events_topic("NTNU"), event)
    rig.bus.publish(protocol.events_topic("NTNU"), event)
    rig.bus.pump()
    notes = [n for n in rig.notes if n.kind == "vehicle_event"]
    assert len(notes) == 1 and notes[0].mission == "relay" and notes[0].detail["severity"] == "critical"
    assert len(rig.history.events("relay")) == 1


def test_operator_notifications_go_out_on_the_notifications_topic(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    sent = [json.loads(d) for _, d in rig.bus.messages(protocol.NOTIFICATIONS)]
    assert sent[0]["kind"] == "mission_started" and sent[0]["mission"] == "relay"
    assert protocol.parse_notification(json.dumps(sent[0]).encode()).kind == "mission_started"


# ---------------------------------------------------------------- vehicle clocks (issue 13.2, 14.8)
def test_a_status_stamped_in_the_future_is_kept_but_flagged_once(rig: Rig) -> None:
    assert rig.manager.start_mission(MAROB_ONLY, FLEET).accepted
    rig.bus.pump()
    task = rig.fleet["MAROB"].last_task
    for status, msg_id in (("RUNNING", "far-1"), ("COMPLETED", "far-2")):
        rig.bus.publish(
            protocol.status_topic("MAROB"),
            {
                "vehicle": "MAROB",
                "mission": "marob-only",
                "task": task,
                "status": status,
                "time": "2099-01-01T00:00:00Z",
                "msg_id": msg_id,
            },
        )
        rig.bus.pump()
    # Its time orders nothing, so the report still counts: the next task went out.
    assert rig.fleet["MAROB"].last_task != task
    skew = [n for n in rig.notes if n.kind == "clock_skew"]
    assert len(skew) == 1 and skew[0].detail["refused"] is False
    assert skew[0].detail["report"] == "task status" and skew[0].detail["msg_id"] == "far-1"
    assert {r["codename"]: r["future_reports"] for r in rig.manager.fleet_list()}["MAROB"] == 2


# ---------------------------------------------------------------- final state (issue 13.3)
_OUTCOMES = """
PREFIX mtrr: <https://w3id.org/mtrr#>
SELECT ?state ?vehicle ?outcome ?done ?tasks WHERE {
  GRAPH ?g {
    ?mission mtrr:missionState ?state ; mtrr:vehicleOutcome ?o .
    ?o a mtrr:VehicleOutcome ; mtrr:outcomeOf ?vehicle ; mtrr:planOutcome ?outcome ;
       mtrr:tasksCompleted ?done ; mtrr:tasksAssigned ?tasks .
  }
}"""


def _graph_outcomes(rig: Rig, mission: str) -> set[tuple[str, str, str, int, int]]:
    rig.manager.writer.flush()
    rows = rig.graph.select(_OUTCOMES, {"g": vocab.mission_graph(mission)})

    def local(t: object) -> str:
        return str(t).rsplit("#", 1)[-1].rsplit("/", 1)[-1]

    return {
        (
            local(r["state"]),
            local(r["vehicle"]),
            local(r["outcome"]),
            int(str(r["done"])),
            int(str(r["tasks"])),
        )
        for r in rows
    }


def test_a_mission_with_an_aborted_vehicle_ends_partial_everywhere(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.manager.abort("relay", "MAROB")
    run_to_end(rig, "relay")
    rt = rig.manager.missions["relay"]
    assert rt.state is MissionState.PARTIAL
    # status
    status = rig.manager.status("relay")[0]
    assert status["state"] == "PARTIAL"
    assert status["vehicles"]["MAROB"]["outcome"] == "ABORTED"
    assert status["vehicles"]["NTNU"]["outcome"] == "COMPLETED"
    assert status["outcome"] == "PARTIAL: MAROB ABORTED (0/3 tasks), NTNU COMPLETED (3/3 tasks)"
    # history
    record = rig.history.mission("relay")
    assert record is not None and record.state is MissionState.PARTIAL
    assert "MAROB ABORTED (0/3 tasks)" in (record.reason or "")
    # notification
    [end] = [n for n in rig.notes if n.kind.startswith("mission_") and n.kind != "mission_started"]
    assert end.kind == "mission_partial"
    assert end.detail["vehicles"]["MAROB"] == {"outcome": "ABORTED", "done": 0, "tasks": 3}
    # graph
    assert _graph_outcomes(rig, "relay") == {
        ("MissionPartial", "MAROB", "PlanAborted", 0, 3),
        ("MissionPartial", "NTNU", "PlanCompleted", 3, 3),
    }


def test_every_vehicle_aborted_one_by_one_ends_aborted_and_a_failure_ends_failed(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.manager.abort("relay", "MAROB")
    rig.manager.abort("relay", "NTNU")
    assert rig.manager.missions["relay"].state is MissionState.ABORTED
    assert rig.kinds()[-1] == "mission_aborted"
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.fleet.report("PORTO1", "FAILED")
    rig.manager.reassign("fig4", "PORTO1", decline=True)  # its work stays undone
    run_to_end(rig, "fig4")
    fig4 = rig.manager.status("fig4")[0]
    assert fig4["state"] == "FAILED"
    assert {c: v["outcome"] for c, v in fig4["vehicles"].items()} == {
        "NTNU": "COMPLETED",
        "PORTO1": "FAILED",
        "PORTO2": "COMPLETED",
    }


def test_a_whole_mission_abort_reports_each_vehicles_outcome(rig: Rig) -> None:
    rig.manager.start_mission(RELAY, FLEET)
    rig.bus.pump()
    rig.manager.abort("relay")
    [end] = [n for n in rig.notes if n.kind == "mission_aborted"]
    assert end.detail["reason"] == "operator" and end.detail["state"] == "ABORTED"
    assert set(end.detail["vehicles"]) == {"MAROB", "NTNU"}
    assert all(v["outcome"] == "ABORTED" for v in end.detail["vehicles"].values())
    assert ("MissionAborted", "NTNU", "PlanAborted", 0, 3) in _graph_outcomes(rig, "relay")
