"""The bridge core against the simulated MAVLink vehicle, joined by real MAVLink bytes on a fake
clock: a task's whole life, failures with their MAVLink reasons, repeats, a restart mid-mission,
heartbeat loss, garbage, abort, pause and resume."""

from __future__ import annotations

import json
import random
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as m

from mtrr_kg import protocol
from mtrr_kg.bridge.config import BridgeConfig
from mtrr_kg.bridge.mavlink import MavlinkBridge
from mtrr_kg.bridge.state import BridgeState, task_key
from mtrr_kg.errors import ConfigError, MessageError
from mtrr_kg.model import Task
from mtrr_kg.sim.mavlink_vehicle import MavlinkFaults, MavlinkVehicle

HOME = (63.4417, 10.3524)
NEAR = "POINT(10.3530 63.4420)"  # ~45 m from HOME
FAR = "POINT(10.3540 63.4425)"


def task(name: str, seq: int = 1, type_: str = "GOTO_WAYPOINT", mission: str = "m1", **params: Any) -> Task:
    params.setdefault("target", NEAR)
    return Task(mission, f"https://example.org/m/{name}", type_, "low", seq, params)


class Link:
    """Bridge core ⇄ MAVLink vehicle through packed bytes; the broker side is a list of reports."""

    def __init__(
        self,
        state_file: Path | None = None,
        *,
        faults: MavlinkFaults | None = None,
        kind: str = "USV",
        vehicle: MavlinkVehicle | None = None,
        now: float = 0.0,
        **config: Any,
    ) -> None:
        self.now = now
        self.vehicle = vehicle or MavlinkVehicle(1, kind, HOME, faults=faults, request_timeout=0.5)
        config.setdefault("state_rate_hz", 2.0)
        self.config = BridgeConfig("BOAT", "udpin:127.0.0.1:14550", state_file=state_file, **config)
        self.bridge = MavlinkBridge(self.config)
        self.gcs_parser = m.MAVLink(None, srcSystem=255, srcComponent=190)
        self.gcs_parser.robust_parsing = True
        self.veh_parser = m.MAVLink(None, srcSystem=1, srcComponent=1)
        self.reports: list[tuple[str, dict[str, Any]]] = []
        self.cut = False  # radio silence, both ways
        self.ack = True  # the broker acknowledges what the bridge publishes
        self.speed = 20.0  # simulated seconds of motion per second of protocol time
        self._beat = self._telemetry = 0.0

    def restart_bridge(self) -> None:
        """A crash and a restart: the old core is gone, a new one reads the state file."""
        self.bridge = MavlinkBridge(self.config)

    def from_vehicle(self, msgs: list[Any]) -> None:
        if self.cut:
            return
        for msg in msgs:
            for parsed in self.gcs_parser.parse_buffer(msg.pack(self.vehicle.mav)) or []:
                self.bridge.on_mavlink(parsed, self.now)

    def raw_to_bridge(self, data: bytes) -> None:
        for parsed in self.gcs_parser.parse_buffer(data) or []:
            self.bridge.on_mavlink(parsed, self.now)

    def pump(self) -> None:
        for _ in range(1000):
            out = self.bridge.take_for_vehicle()
            for o in self.bridge.take_for_broker():
                self.reports.append((o.topic, o.payload))
                if self.ack and o.msg_id is not None:
                    self.bridge.acknowledged(o.msg_id)
            if not out:
                return
            for msg in out:
                if self.cut:
                    continue
                for parsed in self.veh_parser.parse_buffer(msg.pack(self.bridge.mav)) or []:
                    self.from_vehicle(self.vehicle.handle(parsed, self.now))
        raise AssertionError("the bridge and the vehicle never stop talking")

    def run(self, seconds: float, dt: float = 0.05, *, beats: bool = True) -> None:
        end = self.now + seconds
        while self.now < end - 1e-9:
            self.now += dt
            self.from_vehicle(self.vehicle.tick(self.now))
            self.from_vehicle(self.vehicle.advance(dt * self.speed))
            if beats and self.now >= self._beat:
                self._beat = self.now + 1.0
                self.from_vehicle([self.vehicle.heartbeat()])
            if beats and self.now >= self._telemetry:
                self._telemetry = self.now + 0.25
                self.from_vehicle(self.vehicle.telemetry(self.now))
            self.bridge.tick(self.now)
            self.pump()

    def send(self, *tasks: Task, full_plan: bool = False) -> None:
        if full_plan:
            payload = protocol.full_plan_message(tasks[0].mission_id, tasks)
        else:
            [t] = tasks
            payload = protocol.task_message(t)
        self.bridge.on_tasks(protocol.tasks_topic("BOAT"), json.dumps(payload).encode(), self.now)
        self.bridge.tick(self.now)
        self.pump()

    def control(self, command: str, mission: str = "m1") -> None:
        payload = json.dumps({"mission": mission, "command": command}).encode()
        self.bridge.on_control(protocol.control_topic("BOAT"), payload, self.now)
        self.bridge.tick(self.now)
        self.pump()

    def statuses(self) -> list[tuple[str, str, float | None]]:
        """(task local name, status, progress) of every status report, each parsed by the manager's parser."""
        out = []
        for topic, payload in self.reports:
            if topic.endswith("/task_status"):
                r = protocol.parse_task_status(topic, json.dumps(payload).encode())
                out.append((r.task.rsplit("/", 1)[-1], r.status.value, r.progress))
        return out

    def states(self) -> list[dict[str, Any]]:
        out = []
        for topic, payload in self.reports:
            if topic.endswith("/state"):
                protocol.parse_state_vector(topic, json.dumps(payload).encode())
                out.append(payload)
        return out

    def events(self) -> list[dict[str, Any]]:
        return [p for t, p in self.reports if t.endswith("/events")]


def test_a_task_is_uploaded_started_followed_and_completed() -> None:
    link = Link()
    link.run(1.5)
    assert link.bridge.link_up and link.bridge.kind == "USV"
    assert link.vehicle.received["HEARTBEAT"] == 2  # the bridge's own, once a second (a GCS's)
    assert link.events()[0]["type"] == "MAVLINK_LINK"
    assert "MAV_TYPE_SURFACE_BOAT" in link.events()[0]["description"]
    link.send(task("a", target="LINESTRING(10.3530 63.4420, 10.3540 63.4420, 10.3540 63.4425)", speed=2.0))
    link.run(10)
    assert link.statuses() == [
        ("a", "RUNNING", 0.0),
        ("a", "RUNNING", 33.0),
        ("a", "RUNNING", 66.0),
        ("a", "COMPLETED", 100.0),
    ]
    assert [i.command for i in link.vehicle.mission] == [m.MAV_CMD_DO_CHANGE_SPEED] + [
        m.MAV_CMD_NAV_WAYPOINT
    ] * 3
    lat, lon = link.vehicle.lat_lon
    assert (round(lat, 5), round(lon, 5)) == (63.4425, 10.354)
    states = link.states()
    assert states and states[-1]["lat"] == pytest.approx(63.4425, abs=1e-6) and states[-1]["depth"] == 0.0
    uploaded = [e for e in link.events() if e["type"] == "MISSION_UPLOADED"]
    assert len(uploaded) == 1 and "4 of 4 mission items" in uploaded[0]["description"]
    assert len(link.bridge.upload_times) == 1
    assert len({p["msg_id"] for _, p in link.reports}) == len(link.reports)  # ids unique


def test_a_full_plan_runs_task_by_task_in_seq_order() -> None:
    link = Link()
    link.run(1.5)
    link.send(task("b", 2, target=FAR), task("a", 1), task("c", 3, type_="HOVER", target=FAR), full_plan=True)
    link.run(20)
    done = [t for t, s, _ in link.statuses() if s == "COMPLETED"]
    assert done == ["a", "b", "c"] and link.vehicle.uploads == 3


def test_a_lost_mission_item_is_recovered_by_the_retries() -> None:
    link = Link(faults=MavlinkFaults(lose_items=frozenset({1})))
    link.run(1.5)
    link.send(task("a", target="LINESTRING(10.3530 63.4420, 10.3540 63.4420)"))
    link.run(6)
    assert link.statuses()[-1] == ("a", "COMPLETED", 100.0)
    assert link.vehicle.uploads == 1
    # the vehicle re-requested item 1 (its timeout, 0.5 s, is shorter than the bridge's 1.5 s)
    assert link.vehicle.received["MISSION_ITEM_INT"] == 3


def test_a_rejected_upload_fails_the_task_with_the_mission_result_and_the_next_task_runs() -> None:
    link = Link(faults=MavlinkFaults(reject_uploads={1: m.MAV_MISSION_NO_SPACE}))
    link.run(1.5)
    link.send(task("a"))
    link.run(1)
    link.send(task("b", 2))
    link.run(6)
    assert link.statuses() == [("a", "FAILED", 0.0), ("b", "RUNNING", 0.0), ("b", "COMPLETED", 100.0)]
    failed = next(p for t, p in link.reports if t.endswith("/task_status") and p["status"] == "FAILED")
    assert failed["reason"] == "mission upload refused: MISSION_ACK MAV_MISSION_NO_SPACE (4)"
    failures = [e for e in link.events() if e["type"] == "MAVLINK_FAILURE"]
    assert len(failures) == 1 and "MAV_MISSION_NO_SPACE" in failures[0]["description"]


def test_a_refused_start_fails_with_the_mav_result() -> None:
    link = Link(faults=MavlinkFaults(refuse_start=True))
    link.run(1.5)
    link.send(task("a"))
    link.run(3)
    assert link.statuses() == [("a", "FAILED", 0.0)]
    reason = next(p["reason"] for t, p in link.reports if t.endswith("/task_status"))
    assert reason == "mission start refused: MAV_CMD_MISSION_START: COMMAND_ACK MAV_RESULT_DENIED (2)"


def test_a_silent_vehicle_fails_the_upload_after_the_protocol_retries() -> None:
    link = Link(upload_timeout=0.2, upload_retries=2, heartbeat_timeout=30.0)
    link.run(1.5)
    link.cut = True  # the radio loses everything the bridge sends, the heartbeat "arrives" below
    link.send(task("a"))
    link.cut = False
    vehicle_handle = link.vehicle.handle
    link.vehicle.handle = lambda msg, now: []  # type: ignore[method-assign]
    link.run(2)
    link.vehicle.handle = vehicle_handle  # type: ignore[method-assign]
    assert link.statuses() == [("a", "FAILED", 0.0)]
    reason = next(p["reason"] for t, p in link.reports if t.endswith("/task_status"))
    assert reason == "mission upload refused: no MISSION_REQUEST_INT after MISSION_COUNT: 3 tries, 0.2 s each"


def test_survey_is_refused_for_a_vehicle_without_onboard_planning() -> None:
    link = Link()
    link.run(1.5)
    poly = "POLYGON((10.35 63.44, 10.36 63.44, 10.36 63.445, 10.35 63.445, 10.35 63.44))"
    link.send(task("s", type_="SURVEY", target=poly))
    link.run(1)
    assert link.statuses() == [("s", "FAILED", 0.0)]
    assert "mtrr:OnboardPlanning" in next(p["reason"] for t, p in link.reports if t.endswith("/task_status"))
    assert link.vehicle.uploads == 0


def test_a_task_sent_again_is_recognised_and_never_uploaded_twice(caplog: pytest.LogCaptureFixture) -> None:
    link = Link()
    link.run(1.5)
    link.send(task("a"))
    link.run(0.3)
    link.send(task("a"))  # QoS 1 repeat while running
    link.run(5)
    link.send(task("a"))  # and after it completed
    link.run(2)
    assert link.vehicle.uploads == 1 and link.bridge.counters["duplicate_tasks"] == 2
    [warning] = [r.getMessage() for r in caplog.records if "ignored as a repeat" in r.getMessage()]
    assert "task https://example.org/m/a of mission m1 is already completed here" in warning
    assert [s for _, s, _ in link.statuses()] == ["RUNNING", "COMPLETED"]


def test_a_bridge_restart_mid_mission_repeats_nothing_and_loses_nothing(tmp_path: Path) -> None:
    state = tmp_path / "bridge.json"
    link = Link(state)
    link.speed = 2.0
    link.run(1.5)
    link.send(task("a", target=FAR))
    link.run(1.0)
    assert link.statuses() == [("a", "RUNNING", 0.0)]
    link.restart_bridge()  # crash: no goodbye; the vehicle goes on with its mission
    link.run(1.5)
    assert link.bridge.link_up
    link.send(task("a", target=FAR))  # the manager, unsure, sends it again
    link.send(task("b", 2))
    link.run(60)
    assert [(t, s) for t, s, _ in link.statuses()] == [
        ("a", "RUNNING"),
        ("a", "COMPLETED"),
        ("b", "RUNNING"),
        ("b", "COMPLETED"),
    ]
    assert link.vehicle.uploads == 2  # one per task


def test_a_task_that_completed_while_the_bridge_was_down_is_reported_after_the_restart(
    tmp_path: Path,
) -> None:
    state = tmp_path / "bridge.json"
    link = Link(state)
    link.run(1.5)
    link.send(task("a"))
    link.run(0.2)
    vehicle = link.vehicle
    for _ in range(200):  # the bridge is down: nobody hears MISSION_ITEM_REACHED
        vehicle.advance(1.0)
    assert vehicle.state == m.MISSION_STATE_COMPLETE
    link.restart_bridge()
    link.run(2)
    assert [(t, s) for t, s, _ in link.statuses()] == [("a", "RUNNING"), ("a", "COMPLETED")]


def test_unacknowledged_reports_are_published_again_after_a_restart_with_the_same_id(tmp_path: Path) -> None:
    state = tmp_path / "bridge.json"
    link = Link(state)
    link.run(1.5)
    link.ack = False  # the broker never acknowledged: e.g. the bridge died before the PUBACK
    link.send(task("a"))
    link.run(6)
    first = [p for t, p in link.reports if t.endswith("/task_status")]
    assert [p["status"] for p in first] == ["RUNNING", "COMPLETED"]
    link.ack = True
    link.reports.clear()
    link.restart_bridge()
    link.run(1.5)
    again = [p for t, p in link.reports if t.endswith("/task_status")]
    assert {p["msg_id"] for p in again} == {p["msg_id"] for p in first}
    assert BridgeState.load(state).unacked == {}


def test_heartbeat_loss_is_silence_until_the_heartbeat_returns() -> None:
    link = Link(heartbeat_timeout=2.0)
    link.run(2)
    assert link.states()
    link.reports.clear()
    link.run(3, beats=False)  # the vehicle falls silent
    assert not link.bridge.link_up
    link.control("REPORT_STATE", "-")
    link.from_vehicle(link.vehicle.telemetry(link.now))  # stray telemetry without a heartbeat
    link.pump()
    assert link.reports == []  # nothing invented, no answer
    link.send(task("a"))
    link.run(0.5, beats=False)
    assert link.vehicle.uploads == 0  # no upload into the void
    link.run(6)
    assert link.states() and [s for _, s, _ in link.statuses()] == ["RUNNING", "COMPLETED"]
    assert link.bridge.counters["link_lost"] == 1


def test_report_state_answers_with_a_fresh_state_vector() -> None:
    link = Link(state_rate_hz=0.0)
    link.run(1.5)
    assert link.states() == []
    link.control("REPORT_STATE", "-")
    [sv] = link.states()
    assert sv["vehicle"] == "BOAT" and sv["lat"] == pytest.approx(HOME[0])


def test_garbage_and_truncated_packets_are_counted_and_change_nothing() -> None:
    link = Link()
    link.run(1.5)
    rng = random.Random(7)
    good = link.vehicle.heartbeat().pack(link.vehicle.mav)
    for _ in range(200):
        link.raw_to_bridge(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80))))
        link.raw_to_bridge(good[: rng.randrange(1, len(good))])  # truncated
    link.raw_to_bridge(b"\xfd" + b"\x00" * 300)
    assert link.bridge.counters["bad_data"] > 100
    link.send(task("a"))
    link.run(5)
    assert link.statuses()[-1] == ("a", "COMPLETED", 100.0)


def test_another_system_on_the_link_is_ignored() -> None:
    link = Link(system_id=1)
    other = MavlinkVehicle(9, "USV", (0.0, 0.0))
    link.run(1.5)
    for parsed in link.gcs_parser.parse_buffer(other.heartbeat().pack(other.mav)) or []:
        link.bridge.on_mavlink(parsed, link.now)
    for msg in other.telemetry(link.now):
        for parsed in link.gcs_parser.parse_buffer(msg.pack(other.mav)) or []:
            link.bridge.on_mavlink(parsed, link.now)
    assert link.bridge.counters["other_system"] >= 6
    assert link.bridge.telemetry.lat == pytest.approx(HOME[0])


def test_abort_returns_to_launch_and_reports_aborted() -> None:
    link = Link()
    link.speed = 1.0
    link.run(1.5)
    link.send(task("a", target=FAR), task("b", 2), full_plan=True)
    link.run(2)
    link.control("ABORT")
    link.run(1)
    assert [(t, s) for t, s, _ in link.statuses()] == [("a", "RUNNING"), ("a", "ABORTED")]
    assert link.vehicle.returning and link.vehicle.received["COMMAND_LONG"] == 2  # start, RTL
    link.run(3)
    assert link.vehicle.uploads == 1  # b was dropped with the abort


def test_abort_with_hold_and_pause_resume_use_do_pause_continue() -> None:
    link = Link(abort_action="hold")
    link.speed = 1.0
    link.run(1.5)
    link.send(task("a", target=FAR))
    link.run(1)
    link.control("PAUSE")
    link.run(1)
    assert link.vehicle.paused and link.vehicle.state == m.MISSION_STATE_PAUSED
    link.control("RESUME")
    link.run(1)
    assert not link.vehicle.paused
    link.control("ABORT")
    link.run(1)
    assert link.statuses()[-1][1] == "ABORTED" and link.vehicle.paused and not link.vehicle.returning


def test_a_submarine_dives_to_the_task_depth_as_a_negative_altitude() -> None:
    link = Link(kind="AUV")
    link.run(1.5)
    assert link.bridge.kind == "AUV"  # from MAV_TYPE_SUBMARINE
    link.send(task("a", depth=5.0))
    link.run(10)
    assert link.vehicle.mission[0].z == -5.0
    assert link.statuses()[-1][1] == "COMPLETED" and link.states()[-1]["depth"] == pytest.approx(5.0)


def test_refused_messages_name_the_topic_and_field() -> None:
    link = Link()
    with pytest.raises(MessageError, match="field 'command'"):
        link.bridge.on_control(protocol.control_topic("BOAT"), b'{"mission": "m", "command": "DANCE"}', 0.0)
    with pytest.raises(MessageError, match="mtrr/vehicles/BOAT/tasks"):
        link.bridge.on_tasks(protocol.tasks_topic("BOAT"), b'{"mission": "m"}', 0.0)


def test_a_corrupt_state_file_is_refused_naming_it(tmp_path: Path) -> None:
    state = tmp_path / "bridge.json"
    state.write_text("{not json")
    with pytest.raises(ConfigError, match=r"bridge\.json: not a bridge state file"):
        BridgeState.load(state)


def test_an_autopilot_emergency_fails_the_running_task_and_a_failsafe_is_a_warning() -> None:
    link = Link()
    link.speed = 1.0
    link.run(1.5)
    link.send(task("a", target=FAR))
    link.run(1)
    critical = link.vehicle.mav.heartbeat_encode(
        m.MAV_TYPE_SURFACE_BOAT, m.MAV_AUTOPILOT_GENERIC, 0, 0, m.MAV_STATE_CRITICAL
    )
    link.from_vehicle([critical])
    link.pump()
    assert link.statuses() == [("a", "RUNNING", 0.0)]
    assert (
        link.events()[-1]["severity"] == "warning"
        and "MAV_STATE_CRITICAL" in link.events()[-1]["description"]
    )
    emergency = link.vehicle.mav.heartbeat_encode(
        m.MAV_TYPE_SURFACE_BOAT, m.MAV_AUTOPILOT_GENERIC, 0, 0, m.MAV_STATE_EMERGENCY
    )
    link.from_vehicle([emergency])
    link.pump()
    assert link.statuses()[-1] == ("a", "FAILED", 0.0)
    reason = [p["reason"] for t, p in link.reports if t.endswith("/task_status") and "reason" in p]
    assert reason == ["the autopilot reports a failure: HEARTBEAT system_status MAV_STATE_EMERGENCY"]


def test_the_vehicle_s_warnings_are_forwarded_once_and_its_chatter_is_not() -> None:
    link = Link()
    link.run(1.5)
    v = link.vehicle.mav
    link.from_vehicle(
        [
            v.statustext_encode(m.MAV_SEVERITY_INFO, b"EKF2 IMU0 in-flight yaw alignment complete"),
            v.statustext_encode(m.MAV_SEVERITY_WARNING, b"Leak detected"),
            v.statustext_encode(m.MAV_SEVERITY_WARNING, b"Leak detected"),
            v.statustext_encode(m.MAV_SEVERITY_CRITICAL, b"Battery failsafe"),
        ]
    )
    link.pump()
    said = [(e["severity"], e["description"]) for e in link.events() if e["type"] == "MAVLINK_STATUSTEXT"]
    assert said == [("warning", "Leak detected"), ("critical", "Battery failsafe")]
    link.run(11)
    link.from_vehicle([v.statustext_encode(m.MAV_SEVERITY_WARNING, b"Leak detected")])
    link.pump()
    assert sum(1 for e in link.events() if e["description"] == "Leak detected") == 2


def test_a_mission_replaced_behind_the_bridge_fails_the_task() -> None:
    link = Link()
    link.speed = 1.0
    link.run(1.5)
    link.send(task("a", target=FAR))
    link.run(1)
    link.vehicle.mission = link.vehicle.mission * 3  # another ground station uploaded its own
    link.run(1)
    assert link.statuses()[-1] == ("a", "FAILED", 0.0)
    reason = next(p["reason"] for t, p in link.reports if t.endswith("/task_status") and "reason" in p)
    assert reason == "the vehicle no longer holds the task's mission (MISSION_CURRENT: 3 items, 1 uploaded)"


def test_heartbeats_of_other_components_of_the_system_are_not_the_vehicle_s() -> None:
    link = Link(heartbeat_timeout=2.0)
    link.run(1.5)
    camera = m.MAVLink(None, srcSystem=1, srcComponent=100)
    companion = m.MAVLink(None, srcSystem=1, srcComponent=191)
    link.run(2.5, beats=False)  # the autopilot falls silent
    assert not link.bridge.link_up
    for mav, kind in ((camera, m.MAV_TYPE_CAMERA), (companion, m.MAV_TYPE_ONBOARD_CONTROLLER)):
        beat = mav.heartbeat_encode(kind, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
        for parsed in link.gcs_parser.parse_buffer(beat.pack(mav)) or []:
            link.bridge.on_mavlink(parsed, link.now)
    assert not link.bridge.link_up and link.bridge.counters["other_component"] == 2
    assert link.bridge.component_id == 1


def test_an_abort_sent_twice_commands_the_vehicle_once() -> None:
    link = Link()
    link.speed = 1.0
    link.run(1.5)
    link.send(task("a", target=FAR))
    link.run(1)
    link.cut = True  # the first RTL is lost; the manager repeats its ABORT meanwhile
    link.control("ABORT")
    link.control("ABORT")
    link.cut = False
    link.run(2)
    assert link.vehicle.received["COMMAND_LONG"] == 2  # the start, and one (repeated) RTL
    assert [s for _, s, _ in link.statuses()] == ["RUNNING", "ABORTED"]


def test_report_state_carries_the_time_of_the_position_not_of_the_question() -> None:
    clock = [datetime(2026, 5, 4, 10, 0, tzinfo=UTC)]
    link = Link(state_rate_hz=0.0)
    link.bridge.wall = lambda: clock[0]
    link.run(1.5)
    clock[0] = datetime(2026, 5, 4, 10, 5, tzinfo=UTC)
    link.control("REPORT_STATE", "-")
    [sv] = link.states()
    assert sv["time"] == "2026-05-04T10:00:00Z"


def test_the_state_file_forgets_the_oldest_finished_tasks_and_keeps_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mtrr_kg.bridge import state as state_module
    from mtrr_kg.bridge.state import TaskRecord

    monkeypatch.setattr(state_module, "MAX_REMEMBERED", 3)
    st = BridgeState(tmp_path / "s.json")
    for i in range(5):
        rec = TaskRecord.of(task(f"t{i}", i + 1))
        rec.phase = "completed"
        st.tasks[rec.key] = rec
    queued = TaskRecord.of(task("q", 9))
    st.tasks[queued.key] = queued
    st.queue.append(queued.key)
    st.save()
    kept = BridgeState.load(tmp_path / "s.json")
    assert [r.task.rsplit("/", 1)[-1] for r in kept.tasks.values()] == ["t2", "t3", "t4", "q"]
    assert kept.queue == [queued.key] and kept.tasks[queued.key].params == {"target": NEAR}


@pytest.mark.parametrize("vehicle_started", [True, False])
def test_a_restart_before_the_start_was_acknowledged_asks_the_vehicle_before_starting_again(
    tmp_path: Path, vehicle_started: bool
) -> None:
    link = Link(tmp_path / "bridge.json")
    link.speed = 1.0
    link.run(1.5)
    handle = link.vehicle.handle
    lost: list[Any] = []

    def lossy(msg: Any, now: float) -> list[Any]:
        if msg.get_type() != "COMMAND_LONG":
            return handle(msg, now)
        if not vehicle_started:  # the start itself is lost
            lost.append(msg)
            return []
        return [a for a in handle(msg, now) if a.get_type() != "COMMAND_ACK"]  # carried out, ACK lost

    link.vehicle.handle = lossy  # type: ignore[method-assign]
    link.send(task("a", target=FAR))
    link.vehicle.handle = handle  # type: ignore[method-assign]
    assert len(lost) + link.vehicle.received.get("COMMAND_LONG", 0) == 1
    assert (
        BridgeState.load(tmp_path / "bridge.json").tasks[task_key("m1", "https://example.org/m/a")].phase
        == "starting"
    )
    link.restart_bridge()
    link.speed = 20.0
    link.run(8)
    starts = len(lost) + link.vehicle.received["COMMAND_LONG"]
    assert starts == (1 if vehicle_started else 2)  # started again only if it had not started
    assert [s for _, s, _ in link.statuses()][-1] == "COMPLETED"
    assert link.vehicle.uploads == 1
