"""One JSON Schema (Draft 2020-12) per message kind: :data:`SCHEMAS`, printed in docs/protocol.md."""

from __future__ import annotations

from typing import Any

from mtrr_kg.model import TaskStatus
from mtrr_kg.protocol.limits import (
    MAX_CODENAME_LENGTH,
    MAX_ID_LENGTH,
    MAX_MISSION_ID_LENGTH,
    MAX_MSG_ID_LENGTH,
    MAX_TEXT_LENGTH,
    MAX_TURTLE_LENGTH,
)

_DIALECT = "https://json-schema.org/draft/2020-12/schema"
# RFC 3339 date-time with a mandatory offset (Z or ±hh:mm); fractional seconds optional.
_TIME_PATTERN = (
    r"^[0-9]{4}-[0-9]{2}-[0-9]{2}[Tt ][0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,9})?([Zz]|[+-][0-9]{2}:[0-9]{2})$"
)


def _id(max_length: int = MAX_ID_LENGTH) -> dict[str, Any]:
    return {"type": "string", "minLength": 1, "maxLength": max_length}


def _codename() -> dict[str, Any]:
    """A vehicle codename: one MQTT topic level (no ``/``, ``+``, ``#``), as long as the history keeps."""
    return {"type": "string", "minLength": 1, "maxLength": MAX_CODENAME_LENGTH, "pattern": "^[^/+#]+$"}


def _text() -> dict[str, Any]:
    return {"type": "string", "maxLength": MAX_TEXT_LENGTH}


def _time() -> dict[str, Any]:
    return {"type": "string", "maxLength": 64, "pattern": _TIME_PATTERN}


def _num(lo: float, hi: float) -> dict[str, Any]:
    return {"type": "number", "minimum": lo, "maximum": hi}


_TASK: dict[str, Any] = {
    "type": "object",
    "required": ["mission", "task", "type", "level", "seq", "params"],
    "properties": {
        "mission": _id(),
        "task": _id(),
        "type": {"type": "string", "minLength": 1, "maxLength": 64},
        "level": {"enum": ["high", "low"]},
        "seq": {"type": "integer", "minimum": 0},
        "params": {
            "type": "object",
            "properties": {
                "target": {"type": "string", "minLength": 1, "maxLength": MAX_TEXT_LENGTH},
                "speed": _num(0, 100),
                "depth": _num(-50, 11000),
                "altitude": _num(-50, 100000),
                "duration": _num(0, 10_000_000),
                "parent": _id(),
            },
        },
    },
}

SCHEMAS: dict[str, dict[str, Any]] = {
    "task": {
        "$schema": _DIALECT,
        "title": "task (mtrr/vehicles/{v}/tasks, one task)",
        **_TASK,
    },
    "full_plan": {
        "$schema": _DIALECT,
        "title": "full plan (mtrr/vehicles/{v}/tasks, all tasks of the vehicle at once)",
        "type": "object",
        "required": ["mission", "tasks"],
        "properties": {
            "mission": _id(),
            "tasks": {"type": "array", "maxItems": 10000, "items": _TASK},
        },
    },
    "control": {
        "$schema": _DIALECT,
        "title": "control (mtrr/vehicles/{v}/control)",
        "type": "object",
        "required": ["mission", "command"],
        "properties": {"mission": _id(), "command": {"enum": ["ABORT", "REPORT_STATE"]}},
    },
    "task_status": {
        "$schema": _DIALECT,
        "title": "task status (mtrr/vehicles/{v}/task_status)",
        "type": "object",
        "required": ["vehicle", "mission", "task", "status", "time", "msg_id"],
        "properties": {
            "vehicle": _id(MAX_CODENAME_LENGTH),
            "mission": _id(MAX_MISSION_ID_LENGTH),
            "task": _id(),
            "status": {"enum": [s.value for s in TaskStatus]},
            "progress": _num(0, 100),
            "time": _time(),
            "msg_id": _id(MAX_MSG_ID_LENGTH),
        },
    },
    "state": {
        "$schema": _DIALECT,
        "title": "state vector (mtrr/vehicles/{v}/state)",
        "type": "object",
        "required": ["vehicle", "time", "lat", "lon", "depth", "altitude", "speed", "heading", "msg_id"],
        "properties": {
            "vehicle": _id(MAX_CODENAME_LENGTH),
            "time": _time(),
            "lat": _num(-90, 90),
            "lon": _num(-180, 180),
            "depth": _num(-50, 11000),
            "altitude": _num(-50, 100000),
            "speed": _num(0, 100),
            "heading": _num(0, 360),
            "battery": _num(0, 100),
            "salinity": _num(0, 50),
            "temperature": _num(-5, 50),
            "msg_id": _id(MAX_MSG_ID_LENGTH),
        },
    },
    "event": {
        "$schema": _DIALECT,
        "title": "event (mtrr/vehicles/{v}/events)",
        "type": "object",
        "required": ["vehicle", "time", "type", "severity", "description", "msg_id"],
        "properties": {
            "vehicle": _id(MAX_CODENAME_LENGTH),
            "time": _time(),
            "type": {"type": "string", "minLength": 1, "maxLength": 64},
            "severity": {"enum": ["info", "warning", "critical"]},
            "description": _text(),
            "msg_id": _id(MAX_MSG_ID_LENGTH),
        },
    },
    "notification": {
        "$schema": _DIALECT,
        "title": "notification (mtrr/operator/notifications)",
        "type": "object",
        "required": ["time", "mission", "vehicle", "kind", "detail"],
        "properties": {
            "time": _time(),
            "mission": {"type": ["string", "null"], "maxLength": MAX_ID_LENGTH},
            "vehicle": {"type": ["string", "null"], "maxLength": MAX_ID_LENGTH},
            "kind": {"type": "string", "minLength": 1, "maxLength": 64},
            "detail": {"type": "object"},
        },
    },
    "command": {
        "$schema": _DIALECT,
        "title": "operator command (mtrr/operator/commands)",
        "type": "object",
        "required": ["request_id", "command"],
        "properties": {
            "request_id": {
                "type": "string",
                "minLength": 1,
                "maxLength": 128,
                "pattern": "^[^/+#]+$",
            },
            "command": {"type": "string", "pattern": "^[a-z][a-z_]{0,31}$"},
            "mission": _id(),
            "plan": {"type": "string", "minLength": 1, "maxLength": MAX_TURTLE_LENGTH},
            "fleet": {"type": "string", "minLength": 1, "maxLength": MAX_TURTLE_LENGTH},
            "actions": {"type": "string", "minLength": 1, "maxLength": MAX_TURTLE_LENGTH},
            "mode": {"enum": ["task", "full"]},
            # Every field a command may carry is typed here, whichever command carries it: a
            # malformed one is refused before anything acts, never read as absent (an abort whose
            # vehicle was a list aborted the whole mission).
            "vehicle": _codename(),
            "to": _codename(),
            "decline": {"type": "boolean"},
            "edit": {"enum": ["insert", "replace", "skip"]},
            "action": _id(),
            "after": _id(),
            "refresh": {"type": "boolean"},
        },
        "allOf": [
            {"if": {"properties": {"command": {"const": "start"}}}, "then": {"required": ["plan"]}},
            {
                "if": {"properties": {"command": {"enum": ["abort", "pause", "resume", "reassign", "edit"]}}},
                "then": {"required": ["mission"]},
            },
            {
                "if": {
                    "properties": {"command": {"enum": ["reassign", "edit", "fleet_show", "fleet_remove"]}}
                },
                "then": {"required": ["vehicle"]},
            },
            {"if": {"properties": {"command": {"const": "edit"}}}, "then": {"required": ["edit"]}},
            {"if": {"properties": {"command": {"const": "fleet_load"}}}, "then": {"required": ["fleet"]}},
        ],
    },
    "reply": {
        "$schema": _DIALECT,
        "title": "reply (mtrr/operator/replies/{request_id})",
        "type": "object",
        "required": ["request_id", "ok", "error", "result"],
        "properties": {
            "request_id": _id(),
            "ok": {"type": "boolean"},
            "error": {"type": ["string", "null"], "maxLength": MAX_TEXT_LENGTH},
            "result": {"type": "object"},
            "operator": {"type": "string", "minLength": 1, "maxLength": 128},
        },
    },
}

#: Operator commands the manager knows; the schema accepts any lower-case word so that a new command
#: reaches the manager, which replies with an error naming it.
KNOWN_COMMANDS = (
    "start",
    "abort",
    "pause",
    "resume",
    "status",
    "reassign",
    "edit",
    "list",
    "fleet_load",
    "fleet_list",
    "fleet_show",
    "fleet_remove",
    "fleet_status",
)
