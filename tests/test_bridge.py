"""The MAVLink bridge, without sockets: the upload handshake, the telemetry mapping, the task
mapping, and the bridge core against the simulated MAVLink vehicle through real MAVLink bytes on a
fake clock (restart, heartbeat loss, garbage, abort, pause)."""

from __future__ import annotations

import json
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as m

from mtrr_kg import protocol
from mtrr_kg.bridge.commands import CommandExchange
from mtrr_kg.bridge.config import BridgeConfig, describe_from_fleet, load_config
from mtrr_kg.bridge.items import MissionItem, TaskRefused, items_for_task
from mtrr_kg.bridge.mission_upload import MissionUpload
from mtrr_kg.bridge.telemetry import Telemetry
from mtrr_kg.errors import ConfigError
from mtrr_kg.model import Task
from mtrr_kg.sim.mavlink_vehicle import parse_rejects

HOME = (63.4417, 10.3524)
T0 = datetime(2026, 5, 4, 10, 0, tzinfo=UTC)


def vehicle_msgs(sysid: int = 1) -> m.MAVLink:
    return m.MAVLink(None, srcSystem=sysid, srcComponent=1)


def wire(msg: Any, sender: m.MAVLink, receiver_id: int = 255) -> Any:
    """``msg`` as it arrives after packing by ``sender`` and parsing (real bytes, real header)."""
    parser = m.MAVLink(None, srcSystem=receiver_id, srcComponent=190)
    parsed = parser.parse_buffer(msg.pack(sender))
    assert parsed and len(parsed) == 1
    return parsed[0]


# --- the upload handshake ------------------------------------------------------------------------------


def items(n: int) -> list[MissionItem]:
    return [MissionItem(m.MAV_CMD_NAV_WAYPOINT, lat=63.44 + i * 1e-3, lon=10.35) for i in range(n)]


def upload(n: int = 3, **kw: Any) -> tuple[MissionUpload, m.MAVLink]:
    gcs = m.MAVLink(None, srcSystem=255, srcComponent=190)
    return MissionUpload(gcs, 1, 1, items(n), **kw), vehicle_msgs()


def request(v: m.MAVLink, seq: int) -> Any:
    return wire(v.mission_request_int_encode(255, 190, seq, 0), v)


def ack(v: m.MAVLink, result: int = m.MAV_MISSION_ACCEPTED) -> Any:
    return wire(v.mission_ack_encode(255, 190, result, 0), v)


def test_upload_sends_count_then_each_requested_item_and_ends_on_the_ack() -> None:
    up, v = upload(3)
    [count] = up.start(0.0)
    assert count.get_type() == "MISSION_COUNT" and count.count == 3 and count.target_system == 1
    for seq in range(3):
        [item] = up.handle(request(v, seq), 0.1 * (seq + 1))
        assert item.get_type() == "MISSION_ITEM_INT" and item.seq == seq
        assert item.x == round((63.44 + seq * 1e-3) * 1e7)
    assert up.handle(ack(v), 0.5) == []
    assert up.state == "accepted" and up.elapsed == pytest.approx(0.5) and up.resent == 0


def test_upload_repeats_the_item_whose_answer_is_late_and_still_succeeds() -> None:
    up, v = upload(3, timeout=1.5, retries=5)
    up.start(0.0)
    up.handle(request(v, 0), 0.1)
    [_lost] = up.handle(request(v, 1), 0.2)  # "lost": the vehicle never answers it
    assert up.tick(1.0) == []  # not yet late
    [again] = up.tick(1.8)
    assert again.get_type() == "MISSION_ITEM_INT" and again.seq == 1
    up.handle(request(v, 2), 1.9)
    up.handle(ack(v), 2.0)
    assert up.state == "accepted" and up.resent == 1


def test_upload_answers_a_re_request_of_a_lost_item() -> None:
    up, v = upload(2)
    up.start(0.0)
    up.handle(request(v, 0), 0.1)
    [first] = up.handle(request(v, 0), 0.7)  # the vehicle did not get item 0 and asks again
    assert first.seq == 0
    up.handle(request(v, 1), 0.8)
    up.handle(ack(v), 0.9)
    assert up.state == "accepted" and up.items_sent == 3


def test_upload_fails_after_its_retries_naming_what_it_waited_for() -> None:
    up, _ = upload(2, timeout=1.5, retries=5)
    up.start(0.0)
    sent = [up.tick(1.5 * k + 0.01) for k in range(1, 8)]
    assert [len(s) for s in sent] == [1, 1, 1, 1, 1, 0, 0]
    assert all(s[0].get_type() == "MISSION_COUNT" for s in sent if s)
    assert up.state == "failed"
    assert up.reason == "no MISSION_REQUEST_INT after MISSION_COUNT: 6 tries, 1.5 s each"


def test_upload_error_ack_fails_with_the_mission_result() -> None:
    up, v = upload(2)
    up.start(0.0)
    up.handle(request(v, 0), 0.1)
    up.handle(ack(v, m.MAV_MISSION_NO_SPACE), 0.2)
    assert up.state == "failed" and up.reason == "MISSION_ACK MAV_MISSION_NO_SPACE (4)"


def test_upload_refuses_an_early_accepted_ack_and_ignores_other_transactions() -> None:
    up, v = upload(3)
    up.start(0.0)
    fence = wire(v.mission_request_int_encode(255, 190, 0, m.MAV_MISSION_TYPE_FENCE), v)
    other_gcs = wire(v.mission_request_int_encode(254, 190, 0, 0), v)
    assert up.handle(fence, 0.1) == [] and up.handle(other_gcs, 0.1) == []
    assert up.handle(request(v, 7), 0.1) == []  # out of range
    legacy = wire(v.mission_request_encode(255, 190, 0, 0), v)
    assert up.handle(legacy, 0.2)[0].seq == 0  # the deprecated MISSION_REQUEST is answered too
    up.handle(ack(v), 0.3)
    assert up.state == "failed" and "before item 1 of 3" in (up.reason or "")


def test_command_retries_with_a_growing_confirmation_and_reports_the_result() -> None:
    gcs, v = m.MAVLink(None, srcSystem=255, srcComponent=190), vehicle_msgs()
    cmd = CommandExchange(gcs, 1, 1, m.MAV_CMD_MISSION_START, (0.0, 2.0), timeout=1.0, retries=3)
    [first] = cmd.start(0.0)
    [second] = cmd.tick(1.1)
    assert (first.confirmation, second.confirmation, second.param2) == (0, 1, 2.0)
    cmd.handle(
        wire(v.command_ack_encode(m.MAV_CMD_MISSION_START, m.MAV_RESULT_DENIED, 0, 0, 255, 190), v), 1.2
    )
    assert cmd.state == "failed" and cmd.reason == "MAV_CMD_MISSION_START: COMMAND_ACK MAV_RESULT_DENIED (2)"
    silent = CommandExchange(gcs, 1, 1, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, timeout=1.0, retries=1)
    silent.start(0.0)
    silent.tick(1.0), silent.tick(2.0)
    assert silent.reason == "MAV_CMD_NAV_RETURN_TO_LAUNCH: no COMMAND_ACK after 2 tries, 1 s each"


# --- telemetry → state vector ------------------------------------------------------------------------------


def feed(t: Telemetry, msgs: Iterable[Any]) -> None:
    for msg in msgs:
        t.update(wire(msg, VEH))


VEH = vehicle_msgs()


def test_no_state_vector_before_a_position() -> None:
    t = Telemetry()
    feed(t, [VEH.sys_status_encode(0, 0, 0, 0, 0, -1, 80, 0, 0, 0, 0, 0, 0)])
    assert t.state_vector("BOAT", T0, "x") is None


def test_telemetry_of_a_boat_maps_position_speed_heading_battery() -> None:
    t = Telemetry(kind="USV")
    feed(
        t,
        [
            VEH.global_position_int_encode(1000, 634417000, 103524000, 5000, -2000, 300, 400, 0, 9050),
            VEH.battery_status_encode(0, 0, 0, 0, [65535] * 10, -1, -1, -1, 77),
            VEH.sys_status_encode(0, 0, 0, 0, 0, -1, 50, 0, 0, 0, 0, 0, 0),
        ],
    )
    sv = t.state_vector("BOAT", T0, "BOAT-1")
    assert sv is not None
    assert (sv.lat, sv.lon, sv.depth, sv.altitude) == (
        pytest.approx(63.4417),
        pytest.approx(10.3524),
        0.0,
        0.0,
    )
    assert sv.speed == 5.0 and sv.heading == 90.5 and sv.battery == 77.0
    # the manager's own parser accepts it
    message = protocol.state_message(sv)
    parsed = protocol.parse_state_vector(protocol.state_topic("BOAT"), json.dumps(message).encode())
    assert parsed.msg_id == "BOAT-1"


def test_telemetry_of_a_submarine_depth_from_relative_altitude_or_pressure() -> None:
    t = Telemetry(kind="AUV")
    feed(t, [VEH.global_position_int_encode(0, 634417000, 103524000, 0, -12500, 0, 0, 0, 65535)])
    feed(
        t,
        [
            VEH.vfr_hud_encode(0.0, 1.2, 270, 0, 0.0, 0.0),
            VEH.sys_status_encode(0, 0, 0, 0, 0, -1, 42, 0, 0, 0, 0, 0, 0),
        ],
    )
    sv = t.state_vector("SUB", T0, "s")
    assert sv is not None and sv.depth == 12.5 and sv.heading == 270.0 and sv.battery == 42.0
    assert sv.speed == 0.0  # GLOBAL_POSITION_INT's velocity (0) wins over VFR_HUD
    p = Telemetry(kind="AUV", depth_source="pressure", fluid_density=1000.0)
    feed(p, [VEH.global_position_int_encode(0, 0, 0, 0, 0, 0, 0, 0, 65535)])
    feed(p, [VEH.scaled_pressure2_encode(0, 1013.25 + 1000 * 9.80665 * 20 / 100, 0.0, 1500)])
    feed(p, [VEH.distance_sensor_encode(0, 10, 5000, 730, 0, 0, 25, 0)])
    sv = p.state_vector("SUB", T0, "p")
    assert sv is not None and sv.depth == pytest.approx(20.0) and sv.altitude == 7.3
    assert sv.battery is None  # -1 everywhere: unknown, left out


def test_telemetry_ignores_non_finite_values_and_clamps_to_the_protocol() -> None:
    t = Telemetry(kind="AUV")
    feed(t, [VEH.global_position_int_encode(0, 634417000, 103524000, 0, 200000, 30000, 30000, 0, 65535)])
    feed(t, [VEH.attitude_encode(0, 0.0, 0.0, float("nan"), 0.0, 0.0, 0.0)])
    sv = t.state_vector("SUB", T0, "c")
    assert sv is not None and sv.depth == -50.0 and sv.speed == 100.0
    assert sv.heading == 0.0


# --- tasks → mission items -------------------------------------------------------------------------------


def task(
    name: str = "t1", type_: str = "GOTO_WAYPOINT", seq: int = 1, mission: str = "m1", **params: Any
) -> Task:
    params.setdefault("target", "POINT(10.3530 63.4420)")
    return Task(mission, f"https://example.org/m/{name}", type_, "low", seq, params)


def test_goto_with_speed_and_depth_for_an_auv() -> None:
    out = items_for_task(task(speed=1.2, depth=15.0), kind="AUV", onboard_planning=False)
    assert [i.command for i in out] == [m.MAV_CMD_DO_CHANGE_SPEED, m.MAV_CMD_NAV_WAYPOINT]
    assert out[0].param2 == 1.2 and out[0].frame == m.MAV_FRAME_MISSION
    assert (out[1].lat, out[1].lon, out[1].z) == (63.442, 10.353, -15.0)
    assert out[1].frame == m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    boat = items_for_task(task(depth=15.0), kind="USV", onboard_planning=False)
    assert [i.z for i in boat] == [0.0]


def test_hover_row_and_altitude_mappings() -> None:
    hover = items_for_task(task(type_="HOVER"), kind="USV", onboard_planning=False, hover_seconds=12)
    assert [(i.command, i.param1) for i in hover] == [(m.MAV_CMD_NAV_LOITER_TIME, 12.0)]
    row = items_for_task(
        task(type_="FOLLOW_ROW", target="LINESTRING(10.35 63.44, 10.36 63.44, 10.36 63.45)"),
        kind="AUV",
        onboard_planning=False,
    )
    assert [(i.lon, i.lat) for i in row] == [(10.35, 63.44), (10.36, 63.44), (10.36, 63.45)]
    alt = items_for_task(task(altitude=5.0), kind="AUV", onboard_planning=False)
    assert (alt[0].frame, alt[0].z) == (m.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, 5.0)
    here = items_for_task(Task("m", "h", "HOVER", "low", 1, {}), kind="USV", onboard_planning=False)
    assert (here[0].lat, here[0].lon) == (0.0, 0.0)


def test_survey_only_with_onboard_planning_and_refusals_name_the_reason() -> None:
    poly = "POLYGON((10.35 63.44, 10.36 63.44, 10.36 63.445, 10.35 63.445, 10.35 63.44))"
    with pytest.raises(TaskRefused, match="SURVEY needs a vehicle described with mtrr:OnboardPlanning"):
        items_for_task(task(type_="SURVEY", target=poly), kind="USV", onboard_planning=False)
    lanes = items_for_task(task(type_="SURVEY", target=poly), kind="USV", onboard_planning=True)
    assert len(lanes) >= 4 and all(i.command == m.MAV_CMD_NAV_WAYPOINT for i in lanes)
    assert all(10.35 <= i.lon <= 10.36 and 63.44 <= i.lat <= 63.445 for i in lanes)
    with pytest.raises(TaskRefused, match="type DANCE has no MAVLink mapping"):
        items_for_task(task(type_="DANCE"), kind="USV", onboard_planning=True)
    with pytest.raises(TaskRefused, match="is not WKT"):
        items_for_task(task(target="POINT(oops"), kind="USV", onboard_planning=False)
    with pytest.raises(TaskRefused, match="not a longitude/latitude"):
        items_for_task(task(target="POINT(500 63)"), kind="USV", onboard_planning=False)
    with pytest.raises(TaskRefused, match="TRANSIT needs a target"):
        items_for_task(Task("m", "x", "TRANSIT", "high", 1, {}), kind="USV", onboard_planning=True)


# --- configuration --------------------------------------------------------------------------------------

FLEET_MIXED = Path(__file__).resolve().parent.parent / "examples" / "fleet-mixed.ttl"


def test_the_fleet_description_gives_system_id_class_and_planning_level() -> None:
    config = describe_from_fleet(BridgeConfig("BOAT", "udpin:127.0.0.1:14550"), FLEET_MIXED)
    assert (config.system_id, config.kind, config.onboard_planning) == (1, "USV", False)
    marob = describe_from_fleet(BridgeConfig("MAROB", "udpin:127.0.0.1:14551"), FLEET_MIXED)
    assert (marob.system_id, marob.onboard_planning) == (None, True)
    with pytest.raises(ConfigError, match="no vehicle with codename 'NOPE'"):
        describe_from_fleet(BridgeConfig("NOPE", "udpin:127.0.0.1:1"), FLEET_MIXED)
    with pytest.raises(ConfigError, match="has mtrr:mavlinkSystemId 1, but the bridge was told 7"):
        describe_from_fleet(BridgeConfig("BOAT", "udpin:127.0.0.1:1", system_id=7), FLEET_MIXED)


def test_a_toml_file_describes_several_bridged_vehicles(tmp_path: Path) -> None:
    (tmp_path / "fleet.ttl").write_text(FLEET_MIXED.read_text())
    path = tmp_path / "bridges.toml"
    path.write_text(
        'broker = "mqtt://127.0.0.1:1883"\nfleet = "fleet.ttl"\nstate_dir = "state"\n'
        '[[vehicle]]\ncodename = "BOAT"\nconnect = "udpin:127.0.0.1:14550"\nstate_rate_hz = 2\n'
        '[[vehicle]]\ncodename = "MAROB"\nconnect = "udpin:127.0.0.1:14551"\nsystem_id = 3\n'
        'abort_action = "hold"\n'
    )
    top, configs = load_config(path)
    assert top["broker"] == "mqtt://127.0.0.1:1883"
    boat, marob = configs
    assert (boat.system_id, boat.state_rate_hz, boat.state_file) == (1, 2.0, tmp_path / "state" / "BOAT.json")
    assert (marob.system_id, marob.abort_action, marob.onboard_planning) == (3, "hold", True)


V = '[[vehicle]]\ncodename = "B"\nconnect = "udpin:1:2"\n'


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('[[vehicle]]\ncodename = "B"\n', "vehicle B: connect: missing"),
        (V + "rate = 2\n", "vehicle B: unknown key 'rate'"),
        (V + 'system_id = "one"\n', "vehicle B: system_id: 'one'"),
        (V + "system_id = 300\n", "system_id 300: a MAVLink system id is 1..255"),
        (V + V, "B appear more than once"),
        (V + 'abort_action = "sink"\n', "abort_action 'sink': expected rtl or hold"),
        ("colour = 'red'\n", "unknown top-level key(s) colour"),
        ('broker = "x"\n', "no [[vehicle]] table"),
        ("[[vehicle]\n", "not valid TOML"),
    ],
)
def test_a_bad_toml_file_is_refused_naming_file_vehicle_key(tmp_path: Path, body: str, message: str) -> None:
    path = tmp_path / "bridges.toml"
    path.write_text(body)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value).startswith(str(path)) and message in str(info.value)


def test_the_cli_refuses_bad_options_with_one_line_and_no_traceback(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from mtrr_kg.cli import main

    # Bad options and unusable links are input errors: exit 2 (docs/cli.md).

    runner = CliRunner()
    out = runner.invoke(main, ["bridge", "mavlink", "--codename", "BOAT"])
    assert out.exit_code == 2 and "mtrr: error: --codename and --connect are needed" in out.output
    bad = tmp_path / "b.toml"
    bad.write_text("[[vehicle]]\n")
    out = runner.invoke(main, ["bridge", "mavlink", "--config", str(bad)])
    assert out.exit_code == 2 and "vehicle #1: codename: missing" in out.output
    assert "Traceback" not in out.output
    for url, why in (
        ("udpin:127.0.0.1:99999", "port must be 0-65535"),
        ("/dev/ttyNOPE", "could not open port"),
    ):
        out = runner.invoke(main, ["bridge", "mavlink", "--codename", "B", "--connect", url])
        assert out.exit_code == 2 and f"MAVLink link '{url}': cannot open" in out.output and why in out.output
        assert "Traceback" not in out.output
    out = runner.invoke(main, ["sim", "--fleet", str(FLEET_MIXED), "--mavlink", "NOPE=udpout:127.0.0.1:1"])
    assert out.exit_code == 2 and "no vehicle with codename 'NOPE'" in out.output
    out = runner.invoke(main, ["sim", "--fleet", str(FLEET_MIXED), "--mavlink-reject-upload", "x:NO_SPACE"])
    assert out.exit_code == 2 and "expected N[:RESULT]" in out.output


def test_reject_upload_options_name_mission_results() -> None:
    assert parse_rejects(("2", "3:NO_SPACE", "4:MAV_MISSION_DENIED")) == {
        2: m.MAV_MISSION_ERROR,
        3: m.MAV_MISSION_NO_SPACE,
        4: m.MAV_MISSION_DENIED,
    }
    with pytest.raises(ConfigError, match="'ACCEPTED' is not a MAV_MISSION_RESULT error"):
        parse_rejects(("1:ACCEPTED",))
