"""The simulator: kinematics, task handling, the plume, faults, and a run over a real broker."""

from __future__ import annotations

import itertools
import json
import math
import threading
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

import pytest

from mtrr_kg import protocol
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import ConfigError
from mtrr_kg.model import Task, TaskStatus, Vehicle
from mtrr_kg.sim import Faults, GaussianPlume, LocalFrame, SimFleet
from mtrr_kg.transport.inprocess import InProcessBus
from mtrr_kg.transport.mqtt import MqttTransport
from tests.mosquitto import Broker, mosquitto

__all__ = ["mosquitto"]

T0 = datetime(2026, 5, 4, 10, 0, tzinfo=UTC)
CAPS = "https://w3id.org/mtrr#"
TRIAL_FLEET = [
    Vehicle("f:NTNU", "NTNU", "AUV", frozenset({CAPS + "OnboardPlanning"}), 100.0, "Fridtjof"),
    Vehicle("f:PORTO1", "PORTO1", "AUV", frozenset(), 50.0, "Noptilus-1"),
    Vehicle("f:PORTO2", "PORTO2", "AUV", frozenset(), 50.0, "Noptilus-2"),
    Vehicle("f:MAROB", "MAROB", "USV", frozenset({CAPS + "OnboardPlanning"}), 0.0, "Telemetron"),
]
TARGET = "POINT(10.3500 63.4400)"


def task(name: str, seq: int = 1, type_: str = "TRANSIT", **params: Any) -> Task:
    params.setdefault("target", TARGET)
    if params["target"] is None:
        del params["target"]
    return Task("m1", f"m:{name}", type_, "high", seq, params)


def make(**kwargs: Any) -> tuple[InProcessBus, SimFleet]:
    bus = InProcessBus()
    kwargs.setdefault("seed", 7)
    fleet = SimFleet(bus, TRIAL_FLEET, start_time=T0, **kwargs)
    return bus, fleet


def run(bus: InProcessBus, fleet: SimFleet, seconds: int, dt: float = 1.0) -> None:
    bus.pump()
    for _ in range(int(seconds / dt)):
        fleet.step(dt)
        bus.pump()


def statuses(bus: InProcessBus, v: str) -> list[tuple[str, str, float | None]]:
    out = []
    for topic, data in bus.messages(protocol.status_topic(v)):
        r = protocol.parse_task_status(topic, data)
        out.append((r.task, r.status.value, r.progress))
    return out


def test_vehicle_reaches_its_target_and_reports_running_then_completed() -> None:
    bus, fleet = make()
    bus.publish(protocol.tasks_topic("PORTO1"), protocol.task_message(task("t1", depth=8.0, speed=1.5)))
    run(bus, fleet, 600)
    reports = statuses(bus, "PORTO1")
    assert reports[0] == ("m:t1", "RUNNING", 0.0)
    assert reports[-1] == ("m:t1", "COMPLETED", 100.0)
    running = [p for _, s, p in reports if s == "RUNNING"]
    progress = [p for p in running if p is not None]
    assert len(progress) == len(running)
    assert progress == sorted(progress) and progress[1:] == [25.0, 50.0, 75.0]
    v = fleet.vehicles["PORTO1"]
    east, north = fleet.frame.to_local(63.4400, 10.3500)
    assert math.dist((v.east, v.north), (east, north)) < 0.01
    assert v.depth == pytest.approx(8.0)
    # It took about distance / speed simulated seconds.
    completed_at = protocol.parse_task_status(*bus.messages(protocol.status_topic("PORTO1"))[-1]).time
    start = fleet.frame.to_local(63.4417, 10.3524 + 0)  # PORTO1 starts 20 m east of home
    distance = math.dist((start[0] + 20.0, start[1]), (east, north))
    assert abs((completed_at - T0).total_seconds() - distance / 1.5) < 3


def test_usv_stays_at_the_surface_and_auv_respects_max_depth() -> None:
    bus, fleet = make()
    bus.publish(protocol.tasks_topic("MAROB"), protocol.task_message(task("u1", depth=30.0)))
    bus.publish(protocol.tasks_topic("PORTO2"), protocol.task_message(task("p1", depth=80.0)))
    run(bus, fleet, 60)
    assert fleet.vehicles["MAROB"].depth == 0.0
    run(bus, fleet, 300)
    assert fleet.vehicles["PORTO2"].depth == pytest.approx(50.0)  # clamped to maxDepth 50
    states = [protocol.parse_state_vector(t, d) for t, d in bus.messages(protocol.state_topic("MAROB"))]
    assert all(s.depth == 0.0 for s in states)


def test_full_plan_runs_tasks_in_sequence_order() -> None:
    bus, fleet = make()
    tasks = [
        task("c", 3, target="POINT(10.3530 63.4420)"),
        task("a", 1, target="POINT(10.3540 63.4417)"),
        task("b", 2, "HOVER", target="POINT(10.3540 63.4420)"),
    ]
    bus.publish(protocol.tasks_topic("NTNU"), protocol.full_plan_message("m1", tasks))
    run(bus, fleet, 900)
    completed = [t for t, s, _ in statuses(bus, "NTNU") if s == "COMPLETED"]
    assert completed == ["m:a", "m:b", "m:c"]
    assert fleet.tasks_received("NTNU") == ["m:c", "m:a", "m:b"]  # as sent


def test_hover_holds_its_position() -> None:
    bus, fleet = make()
    bus.publish(protocol.tasks_topic("NTNU"), protocol.task_message(task("h", type_="HOVER", target=None)))
    run(bus, fleet, 20)
    assert statuses(bus, "NTNU") == [("m:h", "RUNNING", 0.0)]
    run(bus, fleet, 20)
    assert statuses(bus, "NTNU")[-1] == ("m:h", "COMPLETED", 100.0)


def test_hover_holds_for_its_planned_duration() -> None:
    bus, fleet = make()
    bus.publish(
        protocol.tasks_topic("NTNU"),
        protocol.task_message(task("h", type_="HOVER", target=None, duration=5.0)),
    )
    run(bus, fleet, 3)
    assert statuses(bus, "NTNU") == [("m:h", "RUNNING", 0.0)]
    run(bus, fleet, 4)  # well before the default 30 s
    assert statuses(bus, "NTNU")[-1] == ("m:h", "COMPLETED", 100.0)


def test_survey_mows_the_polygon() -> None:
    bus, fleet = make()
    poly = "POLYGON((10.3500 63.4400, 10.3560 63.4400, 10.3560 63.4420, 10.3500 63.4420, 10.3500 63.4400))"
    bus.publish(protocol.tasks_topic("MAROB"), protocol.task_message(task("s", type_="SURVEY", target=poly)))
    run(bus, fleet, 3000, dt=2.0)
    assert statuses(bus, "MAROB")[-1][1] == "COMPLETED"
    states = [protocol.parse_state_vector(t, d) for t, d in bus.messages(protocol.state_topic("MAROB"))]
    lats = [s.lat for s in states if s.lon > 10.3499]
    lons = [s.lon for s in states if s.lat < 63.4421]
    assert min(lats) < 63.4403 and max(lats) > 63.4417 - 0.0001  # lanes 50 m apart, side to side
    assert min(lons) < 10.3505 and max(lons) > 10.3555


def test_abort_stops_the_vehicle_and_reports_aborted() -> None:
    bus, fleet = make()
    bus.publish(protocol.tasks_topic("NTNU"), protocol.full_plan_message("m1", [task("a", 1), task("b", 2)]))
    run(bus, fleet, 30)
    bus.publish(protocol.control_topic("NTNU"), protocol.control_message("m1", "ABORT"))
    run(bus, fleet, 600)
    reports = statuses(bus, "NTNU")
    assert reports[-1][:2] == ("m:a", "ABORTED")
    assert all(t != "m:b" for t, _, _ in reports)
    assert not fleet.vehicles["NTNU"].busy
    assert fleet.vehicles["NTNU"].speed == 0.0


def test_report_state_sends_a_state_vector_at_once() -> None:
    bus, fleet = make(state_rate_hz=0.0)
    run(bus, fleet, 10)
    assert bus.messages(protocol.state_topic("PORTO2")) == []
    bus.publish(protocol.control_topic("PORTO2"), protocol.control_message("m1", "REPORT_STATE"))
    bus.pump()
    fleet.step(0.0)
    bus.pump()
    [(topic, data)] = bus.messages(protocol.state_topic("PORTO2"))
    vector = protocol.parse_state_vector(topic, data)
    assert vector.time == T0.replace(second=10)


def test_state_rate_and_every_message_passes_the_protocol() -> None:
    bus, fleet = make(state_rate_hz=2.0)
    bus.publish(protocol.tasks_topic("NTNU"), protocol.task_message(task("t")))
    run(bus, fleet, 10, dt=0.5)
    assert len(bus.messages(protocol.state_topic("NTNU"))) == 20
    parsers: dict[str, Callable[[str, bytes], Any]] = {
        "state": protocol.parse_state_vector,
        "task_status": protocol.parse_task_status,
    }
    ids = set()
    for topic, data in bus.log:
        kind = protocol.vehicle_of(topic)[1]
        if kind in parsers:
            ids.add(parsers[kind](topic, data).msg_id)
    assert len(ids) == len([1 for t, _ in bus.log if protocol.vehicle_of(t)[1] in parsers])  # unique


def test_state_rate_holds_when_a_step_is_longer_than_the_state_period() -> None:
    # A sped-up run steps several simulated seconds at once: it must still send state_rate_hz vectors
    # per vehicle (it used to send one per 1 s sub-step, capping a 5 Hz fleet at 1 Hz), at the due times.
    bus, fleet = make(state_rate_hz=5.0)
    run(bus, fleet, 10, dt=2.5)
    for v in ("NTNU", "PORTO1"):
        vectors = [protocol.parse_state_vector(t, d) for t, d in bus.messages(protocol.state_topic(v))]
        assert len(vectors) == 50
        gaps = {round((b.time - a.time).total_seconds(), 3) for a, b in itertools.pairwise(vectors)}
        assert gaps == {0.2}


def test_duplicate_task_messages_are_executed_once() -> None:
    bus, fleet = make()
    for _ in range(3):
        bus.publish(protocol.tasks_topic("PORTO1"), protocol.task_message(task("t1")))
    run(bus, fleet, 600)
    assert [s for _, s, _ in statuses(bus, "PORTO1")].count("COMPLETED") == 1
    assert fleet.tasks_received("PORTO1") == ["m:t1"] * 3


def test_malformed_input_is_refused_and_logged() -> None:
    bus, fleet = make()
    bus.publish(protocol.tasks_topic("NTNU"), b"{broken")
    bus.publish(protocol.control_topic("NTNU"), {"mission": "m1", "command": "DANCE"})
    bus.publish(protocol.tasks_topic("NTNU"), protocol.task_message(task("bad", target="POINT(oops)")))
    run(bus, fleet, 5)
    assert [e.direction for e in fleet.log if e.direction == "refused"] == ["refused", "refused"]
    assert statuses(bus, "NTNU") == [("m:bad", "FAILED", 0.0)]  # a target it cannot read


# --- plume ----------------------------------------------------------------------------------------


def test_plume_salinity_anomaly_peaks_at_the_source() -> None:
    plume = GaussianPlume()
    frame = LocalFrame(plume.lat, plume.lon)
    at_source = plume.salinity(plume.lat, plume.lon, plume.depth)
    assert at_source == pytest.approx(plume.background + plume.anomaly)
    grid = []
    for e in range(-500, 501, 50):
        for n in range(-500, 501, 50):
            lat, lon = frame.to_geo(e, n)
            for depth in (0.0, plume.depth, 30.0):
                grid.append((abs(plume.salinity(lat, lon, depth) - plume.background), e, n, depth))
    assert max(grid)[1:] == (0, 0, plume.depth)
    # Downstream (the current's direction) the plume reaches further than upstream.
    theta = math.radians(plume.direction)
    down = frame.to_geo(300 * math.sin(theta), 300 * math.cos(theta))
    up = frame.to_geo(-300 * math.sin(theta), -300 * math.cos(theta))
    assert plume.concentration(*down, plume.depth) > 10 * plume.concentration(*up, plume.depth)
    far = frame.to_geo(-5000, 5000)  # across and up the current
    assert plume.salinity(*far, plume.depth) == pytest.approx(plume.background, abs=1e-6)
    assert plume.temperature(*far, 0.0) > plume.temperature(*far, 60.0)  # thermocline


def test_vehicle_crossing_the_plume_reports_fresher_water_and_an_event() -> None:
    plume = GaussianPlume(lat=63.4410, lon=10.3510, depth=8.0)
    bus = InProcessBus()
    fleet = SimFleet(bus, TRIAL_FLEET[1:2], start_time=T0, plume=plume, seed=1)
    bus.publish(protocol.tasks_topic("PORTO1"), protocol.task_message(task("x", depth=8.0)))
    run(bus, fleet, 400)
    salinities = [
        protocol.parse_state_vector(t, d).salinity for t, d in bus.messages(protocol.state_topic("PORTO1"))
    ]
    assert min(s for s in salinities if s is not None) < plume.background - 1.0
    events = [protocol.parse_event(t, d) for t, d in bus.messages(protocol.events_topic("PORTO1"))]
    assert [e.type for e in events] == ["PLUME_DETECTED"]


def test_battery_drains_and_low_battery_is_reported() -> None:
    bus, fleet = make()
    fleet.vehicles["PORTO1"].battery = 20.3
    bus.publish(protocol.tasks_topic("PORTO1"), protocol.task_message(task("t1", speed=2.0)))
    run(bus, fleet, 200)
    assert fleet.vehicles["PORTO1"].battery < 20.0
    events = [protocol.parse_event(t, d) for t, d in bus.messages(protocol.events_topic("PORTO1"))]
    assert [(e.type, e.severity) for e in events] == [("BATTERY_LOW", "warning")]


# --- faults ---------------------------------------------------------------------------------------


def test_fault_fail_tasks_by_vehicle_and_by_task() -> None:
    bus, fleet = make(faults=Faults(fail_tasks=frozenset({"PORTO1", "m:x2"})))
    bus.publish(protocol.tasks_topic("PORTO1"), protocol.task_message(task("x1")))
    bus.publish(
        protocol.tasks_topic("PORTO2"), protocol.full_plan_message("m1", [task("x2", 1), task("x3", 2)])
    )
    run(bus, fleet, 900)
    assert statuses(bus, "PORTO1")[-1][:2] == ("m:x1", "FAILED")
    assert statuses(bus, "PORTO1")[-1][2] == pytest.approx(50.0, abs=1.0)
    finals = [(t, s) for t, s, _ in statuses(bus, "PORTO2") if s != "RUNNING"]
    assert finals == [("m:x2", "FAILED"), ("m:x3", "COMPLETED")]


def test_fault_fail_probability() -> None:
    bus, fleet = make(faults=Faults(fail_prob=1.0))
    bus.publish(protocol.tasks_topic("NTNU"), protocol.task_message(task("t")))
    run(bus, fleet, 600)
    assert statuses(bus, "NTNU")[-1][1] == "FAILED"
    bus, fleet = make(faults=Faults(fail_prob=0.0))
    bus.publish(protocol.tasks_topic("NTNU"), protocol.task_message(task("t")))
    run(bus, fleet, 600)
    assert statuses(bus, "NTNU")[-1][1] == "COMPLETED"


def test_fault_silence_stops_all_traffic_of_that_vehicle() -> None:
    bus, fleet = make(faults=Faults(silence={"NTNU": 30.0}))
    bus.publish(protocol.tasks_topic("NTNU"), protocol.task_message(task("t")))
    run(bus, fleet, 29)
    heard = len(bus.messages(protocol.VEHICLES + "/NTNU/#"))
    run(bus, fleet, 600)
    bus.publish(protocol.tasks_topic("NTNU"), protocol.task_message(task("late")))
    run(bus, fleet, 10)
    sent_by_ntnu = [
        t for t, _ in bus.messages(protocol.VEHICLES + "/NTNU/#") if not t.endswith(("/tasks", "/control"))
    ]
    assert len(sent_by_ntnu) == heard - 1  # nothing after t = 30 s (heard counted the task message)
    assert ("m1", "m:late") not in fleet.vehicles["NTNU"].received
    assert len(bus.messages(protocol.state_topic("PORTO1"))) == 639  # the others carry on


def test_fault_duplicates_repeat_msg_ids() -> None:
    bus, fleet = make(faults=Faults(duplicate_prob=1.0))
    bus.publish(protocol.tasks_topic("NTNU"), protocol.task_message(task("t")))
    run(bus, fleet, 5)
    ids = [json.loads(d)["msg_id"] for _, d in bus.messages(protocol.status_topic("NTNU"))]
    assert len(ids) == 2 and ids[0] == ids[1]
    states = [json.loads(d)["msg_id"] for _, d in bus.messages(protocol.state_topic("NTNU"))]
    assert len(states) == 10 and len(set(states)) == 5


def test_fault_reordering_delivers_everything_but_out_of_order() -> None:
    bus, fleet = make(faults=Faults(reorder_prob=0.3), seed=3)
    run(bus, fleet, 200)
    times = [json.loads(d)["time"] for _, d in bus.messages(protocol.state_topic("PORTO2"))]
    assert len(times) == 200 or len(times) == 199  # one may still be held at the end
    assert times != sorted(times)
    assert len(set(times)) == len(times)


def test_same_seed_same_run() -> None:
    logs = []
    for _ in range(2):
        bus, fleet = make(faults=Faults(fail_prob=0.5, duplicate_prob=0.2, reorder_prob=0.2), seed=11)
        bus.publish(
            protocol.tasks_topic("NTNU"),
            protocol.full_plan_message("m1", [task(f"t{i}", i) for i in range(1, 5)]),
        )
        run(bus, fleet, 300)
        logs.append(bus.log)
    assert logs[0] == logs[1]


def test_fault_options_are_checked() -> None:
    with pytest.raises(ConfigError, match="fail_prob"):
        Faults(fail_prob=1.5)
    with pytest.raises(ConfigError, match="silence"):
        Faults(silence={"NTNU": -1})


# --- over a real broker -----------------------------------------------------------------------------


@pytest.mark.real
def test_fleet_runs_over_mosquitto(mosquitto: Broker) -> None:
    settings = BrokerSettings(url=mosquitto.url)
    sim_side = MqttTransport(settings, client_id="sim", clean_start=True)
    manager_side = MqttTransport(settings, client_id="manager", clean_start=True)
    sim_side.connect(5)
    manager_side.connect(5)
    done = threading.Event()
    got: list[tuple[str, TaskStatus]] = []

    def on_status(topic: str, payload: bytes) -> None:
        report = protocol.parse_task_status(topic, payload)
        got.append((report.vehicle, report.status))
        if report.status is TaskStatus.COMPLETED:
            done.set()

    manager_side.subscribe(protocol.ALL_TASK_STATUS, on_status)
    fleet = SimFleet(sim_side, TRIAL_FLEET, seed=1)
    manager_side.publish(protocol.tasks_topic("PORTO2"), protocol.task_message(task("t", speed=3.0)), qos=1)
    runner = threading.Thread(target=fleet.run, kwargs={"realtime_factor": 200.0, "tick": 0.05})
    runner.start()
    try:
        assert done.wait(15), got
    finally:
        fleet.stop()
        runner.join()
        sim_side.close()
        manager_side.close()
    assert got[0] == ("PORTO2", TaskStatus.RUNNING)
    assert got[-1] == ("PORTO2", TaskStatus.COMPLETED)


# --- mtrr sim -------------------------------------------------------------------------------------


def test_parse_silence() -> None:
    from mtrr_kg.cli.sim import parse_silence

    assert parse_silence(("NTNU:600", "PORTO1:0.5")) == {"NTNU": 600.0, "PORTO1": 0.5}
    for bad in ("NTNU", ":5", "NTNU:soon"):
        with pytest.raises(ConfigError, match="CODENAME:SECONDS"):
            parse_silence((bad,))


def test_cli_refuses_unknown_silenced_vehicle() -> None:
    from click.testing import CliRunner

    from mtrr_kg.cli.sim import command
    from tests.conftest import EXAMPLES

    result = CliRunner().invoke(
        command,
        ["--fleet", str(EXAMPLES / "fleet.ttl"), "--broker", "mqtt://127.0.0.1:1", "--silence", "NOPE:5"],
    )
    assert result.exit_code == 2  # a bad option value (docs/cli.md)
    assert "no vehicle with codename NOPE" in result.output


@pytest.mark.real
def test_cli_runs_the_example_fleet(mosquitto: Broker) -> None:
    from click.testing import CliRunner

    from mtrr_kg.cli.sim import command
    from tests.conftest import EXAMPLES

    watcher = MqttTransport(BrokerSettings(url=mosquitto.url), client_id="watch", clean_start=True)
    watcher.connect(5)
    seen: set[str] = set()
    watcher.subscribe(protocol.ALL_STATE, lambda t, p: seen.add(protocol.parse_state_vector(t, p).vehicle))
    args = ["--fleet", str(EXAMPLES / "fleet.ttl"), "--broker", mosquitto.url]
    result = CliRunner().invoke(command, [*args, "--speedup", "100", "--duration", "60", "--seed", "1"])
    watcher.close()
    assert result.exit_code == 0, result.output
    assert "simulating NTNU (AUV), PORTO1 (AUV), PORTO2 (AUV), MAROB (USV)" in result.output
    assert seen == {"NTNU", "PORTO1", "PORTO2", "MAROB"}


# --- plausibility (issue 13.13) -------------------------------------------------------------------


def test_a_vehicle_at_its_battery_reserve_says_so_fails_its_task_and_surfaces() -> None:
    bus, fleet = make()
    porto = fleet.vehicles["PORTO1"]
    porto.battery = 10.5
    far = "POINT(10.4000 63.4600)"  # kilometres away: it cannot get there on its reserve
    bus.publish(protocol.tasks_topic("PORTO1"), protocol.task_message(task("t1", depth=20.0, target=far)))
    run(bus, fleet, 120)
    assert porto.depth > 5.0 or porto.returning
    run(bus, fleet, 600)
    events = [protocol.parse_event(t, d) for t, d in bus.messages(protocol.events_topic("PORTO1"))]
    reserve = [e for e in events if e.type == "BATTERY_RESERVE"]
    assert len(reserve) == 1 and reserve[0].severity == "critical"
    assert "m:t1 FAILED" in reserve[0].description and "reserve of 10 %" in reserve[0].description
    assert statuses(bus, "PORTO1")[-1][:2] == ("m:t1", "FAILED")
    assert porto.returning and porto.depth == 0.0 and porto.battery >= 0.0
    # Work sent afterwards fails at once instead of draining the battery to 0 %.
    bus.publish(protocol.tasks_topic("PORTO1"), protocol.task_message(task("t2", seq=2)))
    run(bus, fleet, 5)
    assert statuses(bus, "PORTO1")[-1] == ("m:t2", "FAILED", 0.0)
    assert all(not (t == "m:t2" and s == "RUNNING") for t, s, _ in statuses(bus, "PORTO1"))


def test_a_recharged_vehicle_works_again_between_missions() -> None:
    # The demo runs its missions one after another on one simulated fleet: a vehicle the first left at
    # its reserve must take the next mission's work (it failed the relay at once before recharge()).
    bus, fleet = make()
    porto = fleet.vehicles["PORTO1"]
    porto.battery = 10.2
    bus.publish(protocol.tasks_topic("PORTO1"), protocol.task_message(task("t1", depth=20.0)))
    run(bus, fleet, 60)
    assert porto.returning and statuses(bus, "PORTO1")[-1][:2] == ("m:t1", "FAILED")
    fleet.recharge()
    assert porto.battery == 100.0 and not porto.returning
    bus.publish(protocol.tasks_topic("PORTO1"), protocol.task_message(task("t2", seq=2, speed=1.5)))
    run(bus, fleet, 600)
    assert ("m:t2", "COMPLETED") in [(t, s) for t, s, _ in statuses(bus, "PORTO1")]


def test_a_live_fleet_sped_up_never_stamps_a_time_in_the_future() -> None:
    bus = InProcessBus()
    fleet = SimFleet(bus, TRIAL_FLEET, seed=1)  # live: no start time, as `mtrr sim` runs it
    bus.publish(protocol.tasks_topic("PORTO1"), protocol.task_message(task("t1", speed=1.5)))
    run(bus, fleet, 3600, dt=60.0)  # an hour of simulated time in well under a second
    after = datetime.now(UTC)
    times = [protocol.parse_state_vector(t, d).time for t, d in bus.messages(protocol.state_topic("NTNU"))]
    times += [protocol.parse_task_status(t, d).time for t, d in bus.messages(protocol.status_topic("PORTO1"))]
    assert len(times) > 100 and max(times) <= after
    assert fleet.t == pytest.approx(3600.0)  # the physics did run the hour
