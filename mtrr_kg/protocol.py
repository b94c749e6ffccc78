"""The wire protocol: MQTT topics, JSON messages ⇄ model records, checked against JSON Schemas.

Every message is a UTF-8 JSON object. :data:`SCHEMAS` holds one JSON Schema (Draft 2020-12) per
message kind; ``docs/protocol.md`` prints them and a test keeps the two in agreement.

Parsers (``parse_*``) take the raw payload bytes as they arrived (and the topic, for vehicle reports)
and return a model record, or raise :class:`~mtrr_kg.errors.MessageError` whose message names the topic,
the field and what is wrong. They refuse, besides schema violations: payloads over the size limit,
invalid UTF-8 or JSON, ``NaN``/``Infinity`` (which Python's ``json`` would accept), nesting deeper than
:data:`MAX_DEPTH`, times that are not RFC 3339 with a timezone, and reports whose ``vehicle`` is not the
``{v}`` of their topic (a vehicle may only speak for itself). Fields the schema does not name are
ignored, so vehicles may send more than the protocol asks.

Encoders (``*_message``) turn records into JSON-ready dicts; times are written as RFC 3339 UTC with a
``Z`` suffix. Encoders refuse naive datetimes (``ValueError``): a time without a zone is a bug.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Literal, cast

from jsonschema import Draft202012Validator
from jsonschema.exceptions import ValidationError, best_match

from mtrr_kg.errors import MessageError
from mtrr_kg.model import (
    EventReport,
    Notification,
    StateVector,
    Task,
    TaskStatus,
    TaskStatusReport,
)

# --- Limits -------------------------------------------------------------------------------------

#: Largest payload accepted on any topic but the operator command channel.
MAX_MESSAGE_BYTES = 64 * 1024
#: Largest payload accepted on :data:`COMMANDS` (a start carries a whole plan as Turtle text).
MAX_COMMAND_BYTES = 16 * 1024 * 1024
#: Longest identifier-like string (task IRI, the missions of control messages, …).
MAX_ID_LENGTH = 1024
#: Longest ``msg_id`` of a vehicle report: what the history keeps (``MSG_ID_LEN``), so that a report
#: the protocol accepts can always be stored (tests/test_protocol.py keeps them equal).
MAX_MSG_ID_LENGTH = 255
#: Longest vehicle codename (the history's ``NAME_LEN``; a codename is also an MQTT topic level).
MAX_CODENAME_LENGTH = 128
#: Longest mission id in a vehicle report (the history's ``ID_LEN``).
MAX_MISSION_ID_LENGTH = 200
#: Longest free-text string (event descriptions, reply errors, WKT targets).
MAX_TEXT_LENGTH = 16 * 1024
#: Longest Turtle text in a command (``plan``, ``fleet``).
MAX_TURTLE_LENGTH = MAX_COMMAND_BYTES
#: Deepest nesting of arrays/objects accepted in any payload.
MAX_DEPTH = 16

# --- Topics ---------------------------------------------------------------------------------------

PREFIX = "mtrr"
VEHICLES = f"{PREFIX}/vehicles"
NOTIFICATIONS = f"{PREFIX}/operator/notifications"
COMMANDS = f"{PREFIX}/operator/commands"
REPLIES = f"{PREFIX}/operator/replies"
#: Commands of one identified operator, ``mtrr/operator/{name}/commands``: with the broker ACL
#: ``pattern write mtrr/operator/%u/commands`` only broker user ``name`` can publish there, so the
#: topic proves who sent the command (docs/operations.md). :data:`COMMANDS` is the legacy shared
#: topic, whose sender is :data:`ANONYMOUS_OPERATOR`.
OPERATOR_COMMANDS = f"{PREFIX}/operator/+/commands"
ANONYMOUS_OPERATOR = "anonymous"
#: Levels of ``mtrr/operator/…`` that are not operator names (``replies/commands`` would be a reply).
_RESERVED_OPERATOR_NAMES = frozenset({"replies", "notifications", ANONYMOUS_OPERATOR})

#: The per-vehicle topic kinds, ``mtrr/vehicles/{v}/{kind}``.
VEHICLE_TOPIC_KINDS = ("tasks", "control", "task_status", "state", "events")

#: Subscription filters for everything vehicles send (used by the manager).
ALL_TASK_STATUS = f"{VEHICLES}/+/task_status"
ALL_STATE = f"{VEHICLES}/+/state"
ALL_EVENTS = f"{VEHICLES}/+/events"

#: Default QoS per topic kind (documented in docs/protocol.md; the caller passes it to publish).
QOS = {
    "tasks": 1,
    "control": 1,
    "task_status": 1,
    "state": 0,
    "events": 1,
    "notifications": 1,
    "commands": 1,
    "replies": 1,
}


def _check_codename(v: str) -> str:
    if not v or any(c in v for c in "/+#") or len(v) > MAX_CODENAME_LENGTH:
        raise MessageError(f"vehicle codename {v[:80]!r} cannot be an MQTT topic level")
    return v


def tasks_topic(v: str) -> str:
    """Manager → vehicle: tasks (one task, or a full plan)."""
    return f"{VEHICLES}/{_check_codename(v)}/tasks"


def control_topic(v: str) -> str:
    """Manager → vehicle: control commands (ABORT, REPORT_STATE)."""
    return f"{VEHICLES}/{_check_codename(v)}/control"


def status_topic(v: str) -> str:
    """Vehicle → manager: task status reports."""
    return f"{VEHICLES}/{_check_codename(v)}/task_status"


def state_topic(v: str) -> str:
    """Vehicle → manager: state vectors."""
    return f"{VEHICLES}/{_check_codename(v)}/state"


def events_topic(v: str) -> str:
    """Vehicle → manager: events."""
    return f"{VEHICLES}/{_check_codename(v)}/events"


def operator_commands_topic(name: str) -> str:
    """Operator → manager: the commands of operator ``name`` (its broker user name)."""
    return f"{PREFIX}/operator/{_check_operator(name)}/commands"


def operator_of(topic: str) -> str:
    """Who sent a command, from its topic: the name in ``mtrr/operator/{name}/commands``, or
    :data:`ANONYMOUS_OPERATOR` for the legacy :data:`COMMANDS`. MessageError for any other topic or
    a name that cannot be an operator's."""
    if topic == COMMANDS:
        return ANONYMOUS_OPERATOR
    parts = topic.split("/")
    if len(parts) != 4 or f"{parts[0]}/{parts[1]}" != f"{PREFIX}/operator" or parts[3] != "commands":
        raise MessageError(f"{topic}: not an operator command topic")
    return _check_operator(parts[2])


def _check_operator(name: str) -> str:
    if not name or any(c in name for c in "/+#") or len(name) > 128 or name in _RESERVED_OPERATOR_NAMES:
        raise MessageError(f"operator name {name[:80]!r} is not allowed in mtrr/operator/{{name}}/commands")
    return name


def reply_topic(request_id: str) -> str:
    """Manager → operator: the reply to command ``request_id``."""
    if not request_id or any(c in request_id for c in "/+#") or len(request_id) > MAX_ID_LENGTH:
        raise MessageError(f"request_id {request_id[:80]!r} cannot be an MQTT topic level")
    return f"{REPLIES}/{request_id}"


def vehicle_of(topic: str) -> tuple[str, str]:
    """``(codename, kind)`` of a ``mtrr/vehicles/{v}/{kind}`` topic; MessageError for any other topic."""
    parts = topic.split("/")
    if (
        len(parts) != 4
        or parts[0] != PREFIX
        or parts[1] != "vehicles"
        or not parts[2]
        or any(c in parts[2] for c in "+#")
        or parts[3] not in VEHICLE_TOPIC_KINDS
    ):
        raise MessageError(
            f"topic {topic[:200]!r} is not a vehicle topic mtrr/vehicles/{{v}}/{{kind}} "
            f"with kind one of {', '.join(VEHICLE_TOPIC_KINDS)}"
        )
    return parts[2], parts[3]


# --- Schemas ----------------------------------------------------------------------------------------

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

_VALIDATORS = {name: Draft202012Validator(schema) for name, schema in SCHEMAS.items()}
for _schema in SCHEMAS.values():
    Draft202012Validator.check_schema(_schema)


# jsonschema takes ~100 µs per state vector, too slow for the intake path. Each schema is therefore
# also compiled into a plain predicate (for the keywords SCHEMAS uses); only a message it rejects goes
# through jsonschema, to explain the error. tests/test_protocol.py checks that both always agree.
Check = Callable[[Any], bool]

_PY_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,),
    "array": (list,),
    "string": (str,),
    "boolean": (bool,),
    "null": (type(None),),
    "integer": (int,),
    "number": (int, float),
}
_KEYWORDS = {
    "$schema", "title", "type", "enum", "const", "minimum", "maximum", "minLength", "maxLength",
    "pattern", "maxItems", "items", "required", "properties", "allOf",
}  # fmt: skip


def _compile(schema: Mapping[str, Any]) -> Check:
    """A predicate equivalent to ``schema`` (JSON Schema 2020-12, the keywords in _KEYWORDS)."""
    unknown = set(schema) - _KEYWORDS
    if unknown:
        raise AssertionError(f"protocol schema keyword(s) {sorted(unknown)} are not compiled")
    declared = schema.get("type")
    names: list[str] = [declared] if isinstance(declared, str) else list(declared or [])
    types = frozenset(t for n in names for t in _PY_TYPES[n]) if names else None
    integral_floats = "integer" in names and "number" not in names  # 1.0 is an integer
    enum: tuple[Any, ...] | None = None
    if "enum" in schema or "const" in schema:
        enum = tuple(schema["enum"]) if "enum" in schema else (schema["const"],)
    lo, hi = schema.get("minimum"), schema.get("maximum")
    n_min, n_max = schema.get("minLength"), schema.get("maxLength")
    rx = re.compile(schema["pattern"]) if "pattern" in schema else None
    items_max = schema.get("maxItems")
    item = _compile(schema["items"]) if "items" in schema else None
    required = tuple(schema.get("required", ()))
    props = tuple((k, _compile(sub)) for k, sub in schema.get("properties", {}).items())
    branches = tuple((_compile(b["if"]), _compile(b["then"])) for b in schema.get("allOf", ()))

    def check(v: Any) -> bool:
        t = type(v)
        if types is not None and t not in types and not (integral_floats and t is float and v.is_integer()):
            return False
        if enum is not None and not any(type(e) is t and e == v for e in enum):
            return False
        if t is int or t is float:
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                return False
        elif t is str:
            if (n_min is not None and len(v) < n_min) or (n_max is not None and len(v) > n_max):
                return False
            if rx is not None and rx.search(v) is None:
                return False
        elif t is list:
            if items_max is not None and len(v) > items_max:
                return False
            if item is not None and not all(item(x) for x in v):
                return False
        elif t is dict:
            for k in required:
                if k not in v:
                    return False
            for k, c in props:
                if k in v and not c(v[k]):
                    return False
        return not branches or all(then(v) for cond, then in branches if cond(v))

    return check


_FAST: dict[str, Check] = {name: _compile(schema) for name, schema in SCHEMAS.items()}


def conforms(kind: str, obj: Any) -> bool:
    """Whether ``obj`` conforms to ``SCHEMAS[kind]`` (the fast predicate)."""
    return _FAST[kind](obj)


# --- Decoding and checking ------------------------------------------------------------------------


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


_DECODER = json.JSONDecoder(parse_constant=_reject_constant)


def _depth(value: Any) -> int:
    """Nesting depth of a decoded JSON value (iterative: never recursion-limited)."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(value, 1)]
    while stack:
        item, d = stack.pop()
        if isinstance(item, dict):
            deepest = max(deepest, d)
            stack.extend((v, d + 1) for v in item.values())
        elif isinstance(item, list):
            deepest = max(deepest, d)
            stack.extend((v, d + 1) for v in item)
    return deepest


def decode(topic: str, payload: bytes, *, max_bytes: int = MAX_MESSAGE_BYTES) -> dict[str, Any]:
    """Decode a payload into a JSON object, applying the size, encoding, number and depth rules."""
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MessageError(f"{topic}: payload must be bytes, got {type(payload).__name__}")
    if len(payload) > max_bytes:
        raise MessageError(f"{topic}: message of {len(payload)} bytes exceeds the limit of {max_bytes}")
    try:
        text = bytes(payload).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MessageError(f"{topic}: payload is not UTF-8 ({exc.reason} at byte {exc.start})") from None
    try:
        value = _DECODER.decode(text)
    except json.JSONDecodeError as exc:
        raise MessageError(
            f"{topic}: invalid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None
    except ValueError as exc:  # NaN / Infinity, or an integer too long to convert
        raise MessageError(f"{topic}: invalid JSON: {exc}") from None
    except RecursionError:
        raise MessageError(f"{topic}: nesting deeper than {MAX_DEPTH} levels") from None
    if not isinstance(value, dict):
        raise MessageError(f"{topic}: payload must be a JSON object, got {_json_type(value)}")
    nested = any(type(v) is dict or type(v) is list for v in value.values())
    if nested and _depth(value) > MAX_DEPTH:
        raise MessageError(f"{topic}: nesting deeper than {MAX_DEPTH} levels")
    if "\\u" in text:
        # A \uD800-style escape decodes to a lone surrogate: valid JSON, but not Unicode text that any
        # store can hold (it failed deep in the history driver). Only escapes can produce one.
        try:
            json.dumps(value, ensure_ascii=False).encode("utf-8")
        except UnicodeEncodeError:
            raise MessageError(
                f"{topic}: a string holds a lone surrogate escape (not valid Unicode)"
            ) from None
    return value


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    return "object"


def _short(value: Any) -> str:
    text = json.dumps(value, ensure_ascii=False) if not isinstance(value, dict | list) else _json_type(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _explain(error: ValidationError) -> tuple[str, str]:
    """(field path, what is wrong) for a schema error, without echoing large values."""
    path = "/".join(str(p) for p in error.absolute_path)
    kind = error.validator
    expected: Any = error.validator_value
    instance: Any = error.instance
    if kind == "required":
        missing = next((k for k in expected if k not in instance), "?")
        return (f"{path}/{missing}" if path else str(missing)), "missing"
    if kind == "type":
        wanted = " or ".join(expected) if isinstance(expected, list) else expected
        return path, f"expected {wanted}, got {_json_type(instance)}"
    if kind in ("enum", "const"):
        allowed = expected if kind == "enum" else [expected]
        return path, f"{_short(instance)} is not one of {', '.join(map(str, allowed))}"
    if kind == "maxLength":
        return path, f"longer than {expected} characters ({len(instance)})"
    if kind == "minLength":
        return path, "must not be empty" if expected == 1 else f"shorter than {expected} characters"
    if kind in ("minimum", "maximum"):
        side = "below the minimum" if kind == "minimum" else "above the maximum"
        return path, f"{_short(instance)} is {side} of {expected}"
    if kind == "maxItems":
        return path, f"more than {expected} items"
    if kind == "pattern":
        if expected == _TIME_PATTERN:
            return path, f"{_short(instance)} is not an RFC 3339 time with a timezone"
        return path, f"{_short(instance)} does not match {expected}"
    return path, error.message[:200]


def _validate(kind: str, topic: str, obj: Mapping[str, Any]) -> None:
    if _FAST[kind](obj):
        return
    error = best_match(_VALIDATORS[kind].iter_errors(obj))
    if error is not None:
        where, what = _explain(error)
        raise MessageError(f"{topic}: field {where!r}: {what}" if where else f"{topic}: {what}")


def _time_of(topic: str, name: str, text: str) -> datetime:
    try:
        value = datetime.fromisoformat(text.replace("z", "Z"))
    except ValueError:
        raise MessageError(f"{topic}: field {name!r}: {_short(text)} is not a valid RFC 3339 time") from None
    if value.tzinfo is None:  # the pattern requires an offset; kept as a guard
        raise MessageError(f"{topic}: field {name!r}: time {text!r} has no timezone")
    try:
        return value.astimezone(UTC)
    except OverflowError:
        raise MessageError(f"{topic}: field {name!r}: {_short(text)} is out of range in UTC") from None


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
    """A state vector from ``mtrr/vehicles/{v}/state``; MessageError if it is refused."""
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
