"""Messages ⇄ model records: the ``parse_*`` functions (raw payload → record, or MessageError naming
the topic, the field and what is wrong) and the ``*_message`` encoders (record → JSON-ready dict)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Literal, cast

from mtrr_kg.errors import MessageError
from mtrr_kg.model import (
    EventReport,
    Notification,
    StateVector,
    Task,
    TaskStatus,
    TaskStatusReport,
)
from mtrr_kg.protocol import fast
from mtrr_kg.protocol.checks import _short, _time_of, _validate, decode
from mtrr_kg.protocol.limits import MAX_COMMAND_BYTES
from mtrr_kg.protocol.schemas import KNOWN_COMMANDS
from mtrr_kg.protocol.topics import ANONYMOUS_OPERATOR, COMMANDS, NOTIFICATIONS, vehicle_of


def _vehicle_report(topic: str, payload: bytes, kind: str, schema: str) -> tuple[str, dict[str, Any]]:
    codename, topic_kind = vehicle_of(topic)
    if topic_kind != kind:
        raise MessageError(f"{topic}: a {schema.replace('_', ' ')} report belongs on .../{kind}")
    obj = decode(topic, payload)
    _validate(schema, topic, obj)
    if obj["vehicle"] != codename:
        raise MessageError(
            f"{topic}: field 'vehicle': {_short(obj['vehicle'])} differs from the topic's vehicle "
            f"{codename!r} (a vehicle may only report for itself)"
        )
    return codename, obj


def _opt_float(obj: Mapping[str, Any], name: str) -> float | None:
    value = obj.get(name)
    return None if value is None else float(value)


def parse_task_status(topic: str, payload: bytes) -> TaskStatusReport:
    """A task status report from ``mtrr/vehicles/{v}/task_status``; MessageError if it is refused."""
    codename, obj = _vehicle_report(topic, payload, "task_status", "task_status")
    return TaskStatusReport(
        vehicle=codename,
        mission=obj["mission"],
        task=obj["task"],
        status=TaskStatus(obj["status"]),
        time=_time_of(topic, "time", obj["time"]),
        msg_id=obj["msg_id"],
        progress=_opt_float(obj, "progress"),
    )


def parse_state_vector(topic: str, payload: bytes) -> StateVector:
    """A state vector from ``mtrr/vehicles/{v}/state``; MessageError if it is refused.

    Most vectors take the fast path (:mod:`mtrr_kg.protocol.fast`); any it does not vouch for come
    here, and a refused one is explained as before."""
    codename, kind = vehicle_of(topic)
    if kind == "state":
        vector = fast.state_vector(topic, codename, payload)
        if vector is not None:
            return vector
    codename, obj = _vehicle_report(topic, payload, "state", "state")
    return StateVector(
        vehicle=codename,
        time=_time_of(topic, "time", obj["time"]),
        lat=float(obj["lat"]),
        lon=float(obj["lon"]),
        depth=float(obj["depth"]),
        altitude=float(obj["altitude"]),
        speed=float(obj["speed"]),
        heading=float(obj["heading"]),
        msg_id=obj["msg_id"],
        battery=_opt_float(obj, "battery"),
        salinity=_opt_float(obj, "salinity"),
        temperature=_opt_float(obj, "temperature"),
    )


def parse_event(topic: str, payload: bytes) -> EventReport:
    """An event from ``mtrr/vehicles/{v}/events``; MessageError if it is refused."""
    codename, obj = _vehicle_report(topic, payload, "events", "event")
    return EventReport(
        vehicle=codename,
        time=_time_of(topic, "time", obj["time"]),
        type=obj["type"],
        severity=cast(Literal["info", "warning", "critical"], obj["severity"]),
        description=obj["description"],
        msg_id=obj["msg_id"],
    )


class CommandRejected(MessageError):
    """An operator command that is refused; ``request_id`` is set when it could be read, so that the
    manager can still send the error to ``reply_topic(request_id)``."""

    def __init__(self, message: str, request_id: str | None) -> None:
        super().__init__(message)
        self.request_id = request_id


@dataclass(frozen=True)
class OperatorCommand:
    """A command from ``mtrr/operator/commands``.

    ``mission`` is required for abort, pause, resume, reassign and edit, optional otherwise (a
    start's mission id comes from its plan). ``args`` holds every other field: for a start ``plan``
    (Turtle text, required), optionally ``fleet`` (Turtle text) and ``mode`` (a lower-case word); for
    a reassign ``vehicle`` and optionally ``to`` (codenames) or ``decline`` (true); for an edit
    ``vehicle``, ``edit`` (insert, replace, skip), ``action``, ``after`` (action IRIs) and ``actions``
    (Turtle text).
    """

    request_id: str
    command: str
    mission: str | None
    args: Mapping[str, Any] = field(default_factory=dict)
    #: Who sent it: the name in its topic ``mtrr/operator/{name}/commands`` (proved by the broker's
    #: ACL), or ``anonymous`` on the legacy shared topic (see :func:`operator_of`).
    operator: str = ANONYMOUS_OPERATOR

    @property
    def known(self) -> bool:
        """Whether the command is one of :data:`KNOWN_COMMANDS`."""
        return self.command in KNOWN_COMMANDS


def parse_command(payload: bytes) -> OperatorCommand:
    """An operator command; :class:`CommandRejected` (a MessageError) if it is refused."""
    obj = decode(COMMANDS, payload, max_bytes=MAX_COMMAND_BYTES)
    rid = obj.get("request_id")
    request_id = rid if isinstance(rid, str) and rid and len(rid) <= 128 and "/" not in rid else None
    if request_id is not None and any(c in request_id for c in "+#"):
        request_id = None
    try:
        _validate("command", COMMANDS, obj)
    except MessageError as exc:
        raise CommandRejected(exc.message, request_id) from None
    args = {k: v for k, v in obj.items() if k not in ("request_id", "command", "mission")}
    return OperatorCommand(obj["request_id"], obj["command"], obj.get("mission"), args)


@dataclass(frozen=True)
class TaskDelivery:
    """What a vehicle received on its tasks topic: one task, or its full plan (``full_plan`` True)."""

    mission: str
    tasks: tuple[Task, ...]
    full_plan: bool


def _task_of(mission: str, obj: Mapping[str, Any]) -> Task:
    return Task(
        mission_id=obj.get("mission", mission),
        task=obj["task"],
        type=obj["type"],
        level=cast(Literal["high", "low"], obj["level"]),
        seq=int(obj["seq"]),
        params=dict(obj["params"]),
    )


def parse_tasks(topic: str, payload: bytes) -> TaskDelivery:
    """A task or full-plan message from ``mtrr/vehicles/{v}/tasks`` (the vehicle side)."""
    _, kind = vehicle_of(topic)
    if kind != "tasks":
        raise MessageError(f"{topic}: tasks belong on .../tasks")
    obj = decode(topic, payload)
    if "tasks" in obj:
        _validate("full_plan", topic, obj)
        tasks = tuple(_task_of(obj["mission"], t) for t in obj["tasks"])
        return TaskDelivery(obj["mission"], tasks, True)
    _validate("task", topic, obj)
    return TaskDelivery(obj["mission"], (_task_of(obj["mission"], obj),), False)


@dataclass(frozen=True)
class ControlCommand:
    """A command on ``mtrr/vehicles/{v}/control``."""

    mission: str
    command: Literal["ABORT", "REPORT_STATE"]


def parse_control(topic: str, payload: bytes) -> ControlCommand:
    """A control message from ``mtrr/vehicles/{v}/control`` (the vehicle side)."""
    _, kind = vehicle_of(topic)
    if kind != "control":
        raise MessageError(f"{topic}: control commands belong on .../control")
    obj = decode(topic, payload)
    _validate("control", topic, obj)
    return ControlCommand(obj["mission"], obj["command"])


def parse_notification(payload: bytes) -> Notification:
    """A notification from :data:`NOTIFICATIONS` (the operator side)."""
    obj = decode(NOTIFICATIONS, payload)
    _validate("notification", NOTIFICATIONS, obj)
    return Notification(
        time=_time_of(NOTIFICATIONS, "time", obj["time"]),
        mission=obj["mission"],
        vehicle=obj["vehicle"],
        kind=obj["kind"],
        detail=obj["detail"],
    )


@dataclass(frozen=True)
class Reply:
    """The manager's reply to an operator command."""

    request_id: str
    ok: bool
    error: str | None
    result: Mapping[str, Any]
    #: The operator the manager took the command from (None from a manager that does not say).
    operator: str | None = None


def parse_reply(topic: str, payload: bytes) -> Reply:
    """A reply from ``mtrr/operator/replies/{request_id}`` (the operator side)."""
    obj = decode(topic, payload, max_bytes=MAX_COMMAND_BYTES)
    _validate("reply", topic, obj)
    return Reply(obj["request_id"], obj["ok"], obj["error"], obj["result"], obj.get("operator"))


# --- Encoding ---------------------------------------------------------------------------------------


def format_time(value: datetime) -> str:
    """RFC 3339 UTC with a ``Z`` suffix; ValueError for a naive datetime."""
    if value.tzinfo is None or value.utcoffset() is None:
        raise ValueError(f"naive datetime {value.isoformat()} has no timezone")
    return value.astimezone(UTC).isoformat().replace("+00:00", "Z")


def task_message(task: Task) -> dict[str, Any]:
    """One task for ``tasks_topic(v)``."""
    return task.to_wire()


def full_plan_message(mission_id: str, tasks: Iterable[Task]) -> dict[str, Any]:
    """All of a vehicle's tasks at once (full-plan mode) for ``tasks_topic(v)``."""
    return {"mission": mission_id, "tasks": [t.to_wire() for t in tasks]}


def control_message(mission_id: str, command: Literal["ABORT", "REPORT_STATE"]) -> dict[str, Any]:
    """A control command for ``control_topic(v)``; ValueError for an unknown command."""
    if command not in ("ABORT", "REPORT_STATE"):
        raise ValueError(f"unknown control command {command!r}")
    return {"mission": mission_id, "command": command}


def notification_message(n: Notification) -> dict[str, Any]:
    """A notification for :data:`NOTIFICATIONS`."""
    return {
        "time": format_time(n.time),
        "mission": n.mission,
        "vehicle": n.vehicle,
        "kind": n.kind,
        "detail": dict(n.detail),
    }


def reply_message(
    request_id: str,
    ok: bool,
    error: str | None = None,
    result: Mapping[str, Any] | None = None,
    operator: str | None = None,
) -> dict[str, Any]:
    """A reply for ``reply_topic(request_id)``; ``operator`` names who the command was taken from."""
    out: dict[str, Any] = {"request_id": request_id, "ok": ok, "error": error, "result": dict(result or {})}
    if operator is not None:
        out["operator"] = operator
    return out


def command_message(request_id: str, command: str, mission: str | None = None, **args: Any) -> dict[str, Any]:
    """An operator command for :data:`COMMANDS` (the operator side); ``args`` e.g. ``plan=...``."""
    out: dict[str, Any] = {"request_id": request_id, "command": command}
    if mission is not None:
        out["mission"] = mission
    out.update(args)
    return out


def status_message(report: TaskStatusReport) -> dict[str, Any]:
    """A task status report for ``status_topic(report.vehicle)`` (the vehicle side)."""
    out: dict[str, Any] = {
        "vehicle": report.vehicle,
        "mission": report.mission,
        "task": report.task,
        "status": TaskStatus(report.status).value,
        "time": format_time(report.time),
        "msg_id": report.msg_id,
    }
    if report.progress is not None:
        out["progress"] = report.progress
    return out


def state_message(vector: StateVector) -> dict[str, Any]:
    """A state vector for ``state_topic(vector.vehicle)`` (the vehicle side)."""
    out: dict[str, Any] = {
        "vehicle": vector.vehicle,
        "time": format_time(vector.time),
        "lat": vector.lat,
        "lon": vector.lon,
        "depth": vector.depth,
        "altitude": vector.altitude,
        "speed": vector.speed,
        "heading": vector.heading,
        "msg_id": vector.msg_id,
    }
    for name in ("battery", "salinity", "temperature"):
        value = getattr(vector, name)
        if value is not None:
            out[name] = value
    return out


def event_message(report: EventReport) -> dict[str, Any]:
    """An event for ``events_topic(report.vehicle)`` (the vehicle side)."""
    return {
        "vehicle": report.vehicle,
        "time": format_time(report.time),
        "type": report.type,
        "severity": report.severity,
        "description": report.description,
        "msg_id": report.msg_id,
    }
