"""MQTT topics of the protocol: names, filters, default QoS, and reading a vehicle topic back."""

from __future__ import annotations

from mtrr_kg.errors import MessageError
from mtrr_kg.protocol.limits import MAX_CODENAME_LENGTH, MAX_ID_LENGTH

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


#: Vehicle topics already read (each is read by the gate, the announcement and the parser of every
#: message); emptied when full, since topics are untrusted.
_READ: dict[str, tuple[str, str]] = {}
_READ_MAX = 65_536


def vehicle_of(topic: str) -> tuple[str, str]:
    """``(codename, kind)`` of a ``mtrr/vehicles/{v}/{kind}`` topic; MessageError for any other topic."""
    found = _READ.get(topic)
    if found is None:
        found = _vehicle_of(topic)
        if len(_READ) >= _READ_MAX:
            _READ.clear()
        _READ[topic] = found
    return found


def _vehicle_of(topic: str) -> tuple[str, str]:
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
