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

The package: :mod:`~mtrr_kg.protocol.limits` (sizes), :mod:`~mtrr_kg.protocol.topics`,
:mod:`~mtrr_kg.protocol.schemas`, :mod:`~mtrr_kg.protocol.checks` (decoding and schema checks) and
:mod:`~mtrr_kg.protocol.messages` (parsers and encoders); every public name is re-exported here, as
before the split: ``from mtrr_kg import protocol; protocol.parse_state_vector(topic, payload)``.
"""

from mtrr_kg.errors import MessageError  # what every parser raises, as before the split
from mtrr_kg.protocol.checks import (
    Check,
    conforms,
    decode,
)
from mtrr_kg.protocol.limits import (
    MAX_CODENAME_LENGTH,
    MAX_COMMAND_BYTES,
    MAX_DEPTH,
    MAX_ID_LENGTH,
    MAX_MESSAGE_BYTES,
    MAX_MISSION_ID_LENGTH,
    MAX_MSG_ID_LENGTH,
    MAX_TEXT_LENGTH,
    MAX_TURTLE_LENGTH,
)
from mtrr_kg.protocol.messages import (
    CommandRejected,
    ControlCommand,
    OperatorCommand,
    Reply,
    TaskDelivery,
    command_message,
    control_message,
    event_message,
    format_time,
    full_plan_message,
    notification_message,
    parse_command,
    parse_control,
    parse_event,
    parse_notification,
    parse_reply,
    parse_state_vector,
    parse_task_status,
    parse_tasks,
    reply_message,
    state_message,
    status_message,
    task_message,
)
from mtrr_kg.protocol.schemas import (
    KNOWN_COMMANDS,
    SCHEMAS,
)
from mtrr_kg.protocol.topics import (
    ALL_EVENTS,
    ALL_STATE,
    ALL_TASK_STATUS,
    ANONYMOUS_OPERATOR,
    COMMANDS,
    NOTIFICATIONS,
    OPERATOR_COMMANDS,
    PREFIX,
    QOS,
    REPLIES,
    VEHICLE_TOPIC_KINDS,
    VEHICLES,
    control_topic,
    events_topic,
    operator_commands_topic,
    operator_of,
    reply_topic,
    state_topic,
    status_topic,
    tasks_topic,
    vehicle_of,
)

__all__ = [
    "ALL_EVENTS",
    "ALL_STATE",
    "ALL_TASK_STATUS",
    "ANONYMOUS_OPERATOR",
    "COMMANDS",
    "KNOWN_COMMANDS",
    "MAX_CODENAME_LENGTH",
    "MAX_COMMAND_BYTES",
    "MAX_DEPTH",
    "MAX_ID_LENGTH",
    "MAX_MESSAGE_BYTES",
    "MAX_MISSION_ID_LENGTH",
    "MAX_MSG_ID_LENGTH",
    "MAX_TEXT_LENGTH",
    "MAX_TURTLE_LENGTH",
    "NOTIFICATIONS",
    "OPERATOR_COMMANDS",
    "PREFIX",
    "QOS",
    "REPLIES",
    "SCHEMAS",
    "VEHICLES",
    "VEHICLE_TOPIC_KINDS",
    "Check",
    "CommandRejected",
    "ControlCommand",
    "MessageError",
    "OperatorCommand",
    "Reply",
    "TaskDelivery",
    "command_message",
    "conforms",
    "control_message",
    "control_topic",
    "decode",
    "event_message",
    "events_topic",
    "format_time",
    "full_plan_message",
    "notification_message",
    "operator_commands_topic",
    "operator_of",
    "parse_command",
    "parse_control",
    "parse_event",
    "parse_notification",
    "parse_reply",
    "parse_state_vector",
    "parse_task_status",
    "parse_tasks",
    "reply_message",
    "reply_topic",
    "state_message",
    "state_topic",
    "status_message",
    "status_topic",
    "task_message",
    "tasks_topic",
    "vehicle_of",
]
