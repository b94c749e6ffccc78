"""The wire protocol: topics, round trips, every refusal, fuzzing, and docs/protocol.md vs SCHEMAS."""

from __future__ import annotations

import contextlib
import json
import re
from collections.abc import Callable
from datetime import UTC, datetime, timedelta, timezone
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mtrr_kg import protocol
from mtrr_kg.errors import MessageError
from mtrr_kg.model import EventReport, Notification, StateVector, Task, TaskStatus, TaskStatusReport
from tests.conftest import REPO

T0 = datetime(2026, 5, 4, 10, 30, 15, 250000, tzinfo=UTC)
ST = protocol.status_topic("NTNU")
SV = protocol.state_topic("NTNU")
EV = protocol.events_topic("NTNU")


def status_payload(**changes: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "vehicle": "NTNU",
        "mission": "m1",
        "task": "https://example.org/m/ntnu-h1",
        "status": "RUNNING",
        "progress": 40,
        "time": "2026-05-04T10:30:15Z",
        "msg_id": "NTNU-1",
    }
    base.update(changes)
    return {k: v for k, v in base.items() if v is not _DROP}


def state_payload(**changes: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "vehicle": "NTNU",
        "time": "2026-05-04T10:30:15.5Z",
        "lat": 63.44,
        "lon": 10.35,
        "depth": 12.0,
        "altitude": 100.0,
        "speed": 1.5,
        "heading": 90.0,
        "battery": 80.0,
        "salinity": 31.5,
        "temperature": 8.0,
        "msg_id": "NTNU-2",
    }
    base.update(changes)
    return {k: v for k, v in base.items() if v is not _DROP}


def event_payload(**changes: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "vehicle": "NTNU",
        "time": "2026-05-04T10:30:15Z",
        "type": "BATTERY_LOW",
        "severity": "warning",
        "description": "battery at 19 %",
        "msg_id": "NTNU-3",
    }
    base.update(changes)
    return {k: v for k, v in base.items() if v is not _DROP}


_DROP = object()


def raw(obj: Any) -> bytes:
    return json.dumps(obj).encode()


# --- topics ---------------------------------------------------------------------------------------


def test_topic_helpers() -> None:
    assert protocol.tasks_topic("NTNU") == "mtrr/vehicles/NTNU/tasks"
    assert protocol.control_topic("NTNU") == "mtrr/vehicles/NTNU/control"
    assert ST == "mtrr/vehicles/NTNU/task_status"
    assert SV == "mtrr/vehicles/NTNU/state"
    assert EV == "mtrr/vehicles/NTNU/events"
    assert protocol.NOTIFICATIONS == "mtrr/operator/notifications"
    assert protocol.COMMANDS == "mtrr/operator/commands"
    assert protocol.reply_topic("r-1") == "mtrr/operator/replies/r-1"
    assert protocol.vehicle_of("mtrr/vehicles/PORTO1/state") == ("PORTO1", "state")


@pytest.mark.parametrize(
    "topic",
    [
        "mtrr/vehicles/NTNU",
        "mtrr/vehicles//state",
        "mtrr/vehicles/NTNU/state/extra",
        "mtrr/vehicles/NTNU/unknown",
        "other/vehicles/NTNU/state",
        "mtrr/operator/commands",
        "mtrr/vehicles/+/state",
        "",
    ],
)
def test_vehicle_of_refuses_other_topics(topic: str) -> None:
    with pytest.raises(MessageError, match="not a vehicle topic"):
        protocol.vehicle_of(topic)


@pytest.mark.parametrize("bad", ["", "a/b", "a+", "#"])
def test_topic_helpers_refuse_bad_codenames(bad: str) -> None:
    with pytest.raises(MessageError, match="topic level"):
        protocol.state_topic(bad)
    with pytest.raises(MessageError, match="topic level"):
        protocol.reply_topic(bad)


# --- round trips ----------------------------------------------------------------------------------


def test_task_status_round_trip() -> None:
    report = TaskStatusReport("NTNU", "m1", "m:t1", TaskStatus.COMPLETED, T0, "NTNU-9", progress=100.0)
    message = protocol.status_message(report)
    assert message["time"] == "2026-05-04T10:30:15.250000Z"
    assert protocol.parse_task_status(ST, raw(message)) == report


def test_state_vector_round_trip_with_and_without_optionals() -> None:
    full = StateVector("NTNU", T0, 63.4, 10.3, 12.0, 100.0, 1.5, 359.5, "NTNU-1", 80.0, 31.2, 8.1)
    assert protocol.parse_state_vector(SV, raw(protocol.state_message(full))) == full
    bare = StateVector("NTNU", T0, -90.0, 180.0, 0.0, 0.0, 0.0, 0.0, "NTNU-2")
    message = protocol.state_message(bare)
    assert "battery" not in message and "salinity" not in message
    assert protocol.parse_state_vector(SV, raw(message)) == bare


def test_event_round_trip() -> None:
    event = EventReport("NTNU", T0, "PLUME_DETECTED", "info", "salinity 29.1 PSU", "NTNU-5")
    assert protocol.parse_event(EV, raw(protocol.event_message(event))) == event


def test_task_and_full_plan_round_trip() -> None:
    t1 = Task(
        "m1", "m:t1", "TRANSIT", "high", 1, {"target": "POINT(10.35 63.44)", "speed": 1.5, "depth": 12.0}
    )
    t2 = Task("m1", "m:t2", "SURVEY", "high", 2, {})
    one = protocol.parse_tasks(protocol.tasks_topic("NTNU"), raw(protocol.task_message(t1)))
    assert one == protocol.TaskDelivery("m1", (t1,), False)
    plan = protocol.parse_tasks(protocol.tasks_topic("NTNU"), raw(protocol.full_plan_message("m1", [t1, t2])))
    assert plan == protocol.TaskDelivery("m1", (t1, t2), True)


def test_control_round_trip() -> None:
    for command in ("ABORT", "REPORT_STATE"):
        msg = protocol.control_message("m1", command)
        parsed = protocol.parse_control(protocol.control_topic("NTNU"), raw(msg))
        assert parsed == protocol.ControlCommand("m1", command)
    with pytest.raises(ValueError, match="unknown control command"):
        protocol.control_message("m1", "SELF_DESTRUCT")  # type: ignore[arg-type]


def test_notification_and_reply_round_trip() -> None:
    n = Notification(T0, "m1", None, "MISSION_COMPLETED", {"tasks": 3})
    assert protocol.parse_notification(raw(protocol.notification_message(n))) == n
    reply = protocol.reply_message("r1", False, "no such mission", {"missions": []})
    assert protocol.parse_reply(protocol.reply_topic("r1"), raw(reply)) == protocol.Reply(
        "r1", False, "no such mission", {"missions": []}
    )


def test_command_round_trip_and_args() -> None:
    plan = "@prefix mtrr: <https://w3id.org/mtrr#> .\n" + "# padding\n" * 20000  # > 64 KiB is fine here
    msg = protocol.command_message("r1", "start", plan=plan, fleet="# fleet", mode="full")
    cmd = protocol.parse_command(raw(msg))
    assert cmd == protocol.OperatorCommand(
        "r1", "start", None, {"plan": plan, "fleet": "# fleet", "mode": "full"}
    )
    assert cmd.known
    abort = protocol.parse_command(raw(protocol.command_message("r2", "abort", "m1")))
    assert (abort.command, abort.mission, abort.args) == ("abort", "m1", {})
    future = protocol.parse_command(raw({"request_id": "r3", "command": "teleport"}))
    assert not future.known


def test_times_are_normalized_to_utc() -> None:
    report = protocol.parse_task_status(ST, raw(status_payload(time="2026-05-04T12:30:15+02:00")))
    assert report.time == datetime(2026, 5, 4, 10, 30, 15, tzinfo=UTC)
    assert report.time.utcoffset() == timedelta(0)


def test_format_time_refuses_naive_datetimes() -> None:
    assert protocol.format_time(datetime(2026, 1, 1, 1, tzinfo=timezone(timedelta(hours=1)))) == (
        "2026-01-01T00:00:00Z"
    )
    with pytest.raises(ValueError, match="naive"):
        protocol.format_time(datetime(2026, 1, 1))


# --- refusals -------------------------------------------------------------------------------------

PARSERS: dict[str, Callable[[bytes], object]] = {
    "task_status": lambda p: protocol.parse_task_status(ST, p),
    "state": lambda p: protocol.parse_state_vector(SV, p),
    "event": lambda p: protocol.parse_event(EV, p),
}

CASES: list[tuple[str, bytes, str, str]] = [
    # (parser, payload, expected field in the message, expected wording)
    ("task_status", b"{not json", "", "invalid JSON"),
    ("task_status", b"[1, 2]", "", "must be a JSON object"),
    ("task_status", b'"text"', "", "must be a JSON object"),
    ("task_status", b"\xff\xfe{}", "", "not UTF-8"),
    ("task_status", raw(status_payload(msg_id=_DROP)), "msg_id", "missing"),
    ("task_status", raw(status_payload(task=_DROP)), "task", "missing"),
    ("task_status", raw(status_payload(status="DONE")), "status", "is not one of"),
    ("task_status", raw(status_payload(progress=101)), "progress", "above the maximum"),
    ("task_status", raw(status_payload(progress=-1)), "progress", "below the minimum"),
    ("task_status", raw(status_payload(progress="50")), "progress", "expected number, got string"),
    ("task_status", raw(status_payload(progress=True)), "progress", "expected number, got boolean"),
    ("task_status", raw(status_payload(mission=7)), "mission", "expected string, got integer"),
    ("task_status", raw(status_payload(mission="")), "mission", "must not be empty"),
    ("task_status", raw(status_payload(task="x" * 5000)), "task", "longer than 1024"),
    ("task_status", raw(status_payload(time="2026-05-04T10:30:15")), "time", "RFC 3339 time with a timezone"),
    ("task_status", raw(status_payload(time="yesterday")), "time", "RFC 3339"),
    ("task_status", raw(status_payload(time="2026-13-04T10:30:15Z")), "time", "not a valid RFC 3339 time"),
    ("task_status", raw(status_payload(time=1714818615)), "time", "expected string"),
    ("task_status", raw(status_payload(vehicle="PORTO1")), "vehicle", "differs from the topic's vehicle"),
    ("state", b'{"vehicle": "NTNU", "lat": NaN}', "", "NaN is not a JSON number"),
    ("state", b'{"vehicle": "NTNU", "lat": Infinity}', "", "Infinity is not a JSON number"),
    ("state", b'{"vehicle": "NTNU", "lat": -Infinity}', "", "-Infinity is not a JSON number"),
    ("state", raw(state_payload(lat=90.5)), "lat", "above the maximum of 90"),
    ("state", raw(state_payload(lon=-180.5)), "lon", "below the minimum of -180"),
    ("state", raw(state_payload(heading=361)), "heading", "above the maximum"),
    ("state", raw(state_payload(battery=120)), "battery", "above the maximum"),
    ("state", raw(state_payload(depth=None)), "depth", "expected number, got null"),
    ("state", raw(state_payload(vehicle="MAROB")), "vehicle", "differs from the topic's vehicle"),
    ("state", raw(state_payload(extra=json.loads("[" * 20 + "]" * 20))), "", "nesting deeper"),
    ("state", b"[" * 100_000 + b"]" * 100_000, "", "exceeds the limit"),
    ("state", raw(state_payload(extra="x" * 70_000)), "", "exceeds the limit of 65536"),
    ("event", raw(event_payload(severity="fatal")), "severity", "is not one of info, warning, critical"),
    ("event", raw(event_payload(description="d" * 20_000)), "description", "longer than 16384"),
    ("event", raw(event_payload(type=_DROP)), "type", "missing"),
]


@pytest.mark.parametrize(("parser", "payload", "field", "wording"), CASES)
def test_refusals_name_topic_and_field(parser: str, payload: bytes, field: str, wording: str) -> None:
    with pytest.raises(MessageError) as info:
        PARSERS[parser](payload)
    text = str(info.value)
    topic = {"task_status": ST, "state": SV, "event": EV}[parser]
    assert text.startswith(topic + ":")
    if field:
        assert f"field {field!r}" in text
    assert wording in text
    assert len(text) < 400  # large values are never echoed back


def test_deep_nesting_is_refused_without_recursion_error() -> None:
    deep = b'{"vehicle": "NTNU", "x": ' + b"[" * 30_000 + b"]" * 30_000 + b"}"
    with pytest.raises(MessageError, match="nesting deeper"):
        protocol.parse_state_vector(SV, deep)


def test_report_on_the_wrong_kind_of_topic_is_refused() -> None:
    with pytest.raises(MessageError, match=r"belongs on \.\.\./state"):
        protocol.parse_state_vector(ST, raw(state_payload()))
    with pytest.raises(MessageError, match="not a vehicle topic"):
        protocol.parse_task_status("mtrr/operator/commands", raw(status_payload()))


def test_unknown_fields_are_ignored() -> None:
    report = protocol.parse_task_status(ST, raw(status_payload(note="hello")))
    assert report.status is TaskStatus.RUNNING


@pytest.mark.parametrize(
    ("payload", "field", "request_id"),
    [
        ({"request_id": "r1", "command": "start"}, "plan", "r1"),
        ({"request_id": "r1", "command": "abort"}, "mission", "r1"),
        ({"request_id": "r1", "command": "pause"}, "mission", "r1"),
        ({"request_id": "r1", "command": "START", "mission": "m"}, "command", "r1"),
        ({"request_id": "r1", "command": "start", "plan": 3}, "plan", "r1"),
        ({"request_id": "r1", "command": "start", "plan": "x", "mode": "Fancy Mode"}, "mode", "r1"),
        ({"command": "status"}, "request_id", None),
        ({"request_id": "a/b", "command": "status"}, "request_id", None),
        ({"request_id": "", "command": "status"}, "request_id", None),
    ],
)
def test_command_refusals_keep_the_request_id(
    payload: dict[str, Any], field: str, request_id: str | None
) -> None:
    with pytest.raises(protocol.CommandRejected) as info:
        protocol.parse_command(raw(payload))
    assert info.value.request_id == request_id
    assert str(info.value).startswith(protocol.COMMANDS)
    assert f"field {field!r}" in str(info.value)


def test_command_size_limit() -> None:
    huge = raw({"request_id": "r", "command": "start", "plan": "x" * (protocol.MAX_COMMAND_BYTES + 10)})
    with pytest.raises(MessageError, match="exceeds the limit of 16777216"):
        protocol.parse_command(huge)


# --- fuzzing --------------------------------------------------------------------------------------

ALL_PARSERS: list[Callable[[bytes], object]] = [
    *PARSERS.values(),
    protocol.parse_command,
    protocol.parse_notification,
    lambda p: protocol.parse_tasks(protocol.tasks_topic("NTNU"), p),
    lambda p: protocol.parse_control(protocol.control_topic("NTNU"), p),
    lambda p: protocol.parse_reply(protocol.reply_topic("r1"), p),
]

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=20,
)
FIELDS = sorted({k for s in protocol.SCHEMAS.values() for k in s.get("properties", {})})


def _check_only_message_errors(payload: bytes) -> None:
    for parse in ALL_PARSERS:
        with contextlib.suppress(MessageError):
            parse(payload)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_fuzz_bytes(payload: bytes) -> None:
    _check_only_message_errors(payload)


@pytest.mark.long
@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(FIELDS) | st.text(max_size=6), json_values, max_size=10))
def test_fuzz_objects(obj: dict[str, Any]) -> None:
    _check_only_message_errors(json.dumps(obj).encode())


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from([status_payload(), state_payload(), event_payload()]),
    st.sampled_from(FIELDS),
    json_values | st.sampled_from(["2026-02-30T00:00:00Z", "9999-12-31T23:59:59.999999999-23:59", 1e308]),
)
def test_fuzz_mutated_valid_payloads(base: dict[str, Any], name: str, value: Any) -> None:
    _check_only_message_errors(json.dumps({**base, name: value}).encode())


VALID_SAMPLES: dict[str, dict[str, Any]] = {
    "task_status": status_payload(),
    "state": state_payload(),
    "event": event_payload(),
    "task": {
        "mission": "m",
        "task": "t",
        "type": "TRANSIT",
        "level": "low",
        "seq": 1,
        "params": {"speed": 1},
    },
    "full_plan": {"mission": "m", "tasks": []},
    "control": {"mission": "m", "command": "ABORT"},
    "notification": {
        "time": "2026-01-01T00:00:00Z",
        "mission": None,
        "vehicle": "V",
        "kind": "k",
        "detail": {},
    },
    "command": {"request_id": "r", "command": "start", "plan": "x"},
    "reply": {"request_id": "r", "ok": True, "error": None, "result": {}},
}


def test_every_schema_has_a_valid_sample() -> None:
    assert set(VALID_SAMPLES) == set(protocol.SCHEMAS)
    for kind, sample in VALID_SAMPLES.items():
        assert protocol.conforms(kind, sample), kind


@pytest.mark.long
@settings(max_examples=1500, deadline=None)
@given(
    st.sampled_from(sorted(protocol.SCHEMAS)),
    st.lists(
        st.tuples(st.sampled_from(FIELDS), json_values | st.sampled_from(["ABORT", "start", "high"])),
        max_size=3,
    ),
    st.booleans(),
)
def test_fast_checks_agree_with_jsonschema(kind: str, changes: list[tuple[str, Any]], drop: bool) -> None:
    from jsonschema import Draft202012Validator

    obj = dict(VALID_SAMPLES[kind])
    for name, value in changes:
        if drop and name in obj:
            del obj[name]
        else:
            obj[name] = value
    expected = Draft202012Validator(protocol.SCHEMAS[kind]).is_valid(obj)
    assert protocol.conforms(kind, obj) == expected, (kind, obj)


# --- docs -----------------------------------------------------------------------------------------


def test_docs_print_every_schema_exactly() -> None:
    text = (REPO / "docs" / "protocol.md").read_text()
    blocks = dict(re.findall(r"<!-- schema: (\w+) -->\s*```json\n(.*?)```", text, flags=re.S))
    assert set(blocks) == set(protocol.SCHEMAS)
    for name, schema in protocol.SCHEMAS.items():
        assert json.loads(blocks[name]) == schema, f"docs/protocol.md schema {name} differs from SCHEMAS"
    for limit in (protocol.MAX_MESSAGE_BYTES, protocol.MAX_COMMAND_BYTES, protocol.MAX_DEPTH):
        assert str(limit) in text
