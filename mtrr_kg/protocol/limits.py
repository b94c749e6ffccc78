"""Size and length limits of the wire protocol (what the history can hold, what a broker carries)."""

from __future__ import annotations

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
