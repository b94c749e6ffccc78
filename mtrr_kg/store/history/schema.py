"""The history's tables, as SQLAlchemy Core metadata (the migrations under ``store/migrations`` create them).

Times are stored as naive UTC with microseconds (``DATETIME(6)`` on MariaDB/MySQL, ``timestamp`` on
PostgreSQL, ISO text on SQLite) and handed out timezone-aware; :class:`UtcDateTime` does the conversion.
Column lengths are bounded so that unique keys fit MariaDB's 3072-byte index limit; values longer than
:data:`LIMITS` are refused by the history before they reach the driver (the same on every back end).
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    BigInteger,
    Boolean,
    Column,
    DateTime,
    Dialect,
    Double,
    Integer,
    MetaData,
    String,
    Table,
    Text,
)
from sqlalchemy.dialects import mysql
from sqlalchemy.types import TypeDecorator

#: Maximum lengths of bounded text columns (characters).
ID_LEN = 200  # mission ids
IRI_LEN = 500  # IRIs of missions, plans, vehicles, actions
NAME_LEN = 128  # vehicle codenames, kinds, activity names
MSG_ID_LEN = 255

LIMITS = {"mission id": ID_LEN, "IRI": IRI_LEN, "codename": NAME_LEN, "msg_id": MSG_ID_LEN}

#: Long text: the plan's Turtle, notes, JSON details (MySQL's TEXT stops at 64 KiB).
LongText = Text().with_variant(mysql.LONGTEXT(), "mysql", "mariadb")
_DateTime6 = DateTime().with_variant(mysql.DATETIME(fsp=6), "mysql", "mariadb")
#: Autoincrement keys: 64-bit where the engine has them, INTEGER on SQLite (its rowid).
BigId = BigInteger().with_variant(Integer(), "sqlite")


class UtcDateTime(TypeDecorator[datetime]):
    """Timezone-aware UTC datetimes in and out, stored naive UTC with microseconds on every engine."""

    impl = _DateTime6
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        # The history API checks awareness before binding; this keeps the column honest anyway.
        return value.astimezone(UTC).replace(tzinfo=None)

    def process_result_value(self, value: Any, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if isinstance(value, str):  # SQLite returns text for expressions such as max()
            value = datetime.fromisoformat(value)
        out: datetime = value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
        return out


metadata = MetaData()

missions = Table(
    "missions",
    metadata,
    Column("id", String(ID_LEN), primary_key=True),
    Column("iri", String(IRI_LEN), nullable=False),
    Column("plan_iri", String(IRI_LEN), nullable=False),
    Column("mode", String(8), nullable=False),
    Column("state", String(16), nullable=False),
    Column("reason", LongText),
    Column("plan_text", LongText, nullable=False),
    Column("created", UtcDateTime, nullable=False),
    Column("updated", UtcDateTime, nullable=False),
)

mission_vehicles = Table(
    "mission_vehicles",
    metadata,
    Column("mission_id", String(ID_LEN), primary_key=True),
    Column("vehicle_iri", String(IRI_LEN), primary_key=True),
    Column("codename", String(NAME_LEN), nullable=False),
    Column("kind", String(NAME_LEN), nullable=False),
)

actions = Table(
    "actions",
    metadata,
    Column("mission_id", String(ID_LEN), primary_key=True),
    Column("iri", String(IRI_LEN), primary_key=True),
    Column("vehicle_iri", String(IRI_LEN), nullable=False),
    Column("level", String(8), nullable=False),
    Column("task_type", String(NAME_LEN), nullable=False),
    Column("seq", Integer, nullable=False),
    Column("parent_iri", String(IRI_LEN)),
)

mission_state_log = Table(
    "mission_state_log",
    metadata,
    Column("id", BigId, primary_key=True, autoincrement=True),
    Column("mission_id", String(ID_LEN), nullable=False),
    Column("state", String(16), nullable=False),
    Column("reason", LongText),
    Column("time", UtcDateTime, nullable=False),
)

task_states = Table(
    "task_states",
    metadata,
    Column("mission_id", String(ID_LEN), primary_key=True),
    Column("action_iri", String(IRI_LEN), primary_key=True),
    Column("state", String(16), nullable=False),
    Column("updated", UtcDateTime, nullable=False),
)

task_state_log = Table(
    "task_state_log",
    metadata,
    Column("id", BigId, primary_key=True, autoincrement=True),
    Column("mission_id", String(ID_LEN), nullable=False),
    Column("action_iri", String(IRI_LEN), nullable=False),
    Column("state", String(16), nullable=False),
    Column("time", UtcDateTime, nullable=False),
)

dispatches = Table(
    "dispatches",
    metadata,
    Column("id", BigId, primary_key=True, autoincrement=True),
    Column("mission_id", String(ID_LEN), nullable=False),
    Column("vehicle_iri", String(IRI_LEN), nullable=False),
    Column("action_iri", String(IRI_LEN), nullable=False),
    Column("task_type", String(NAME_LEN), nullable=False),
    Column("level", String(8), nullable=False),
    Column("seq", Integer, nullable=False),
    Column("params", LongText, nullable=False),  # JSON object
    Column("time", UtcDateTime, nullable=False),
)

status_reports = Table(
    "status_reports",
    metadata,
    Column("id", BigId, primary_key=True, autoincrement=True),
    Column("vehicle", String(NAME_LEN), nullable=False),
    Column("msg_id", String(MSG_ID_LEN), nullable=False),
    Column("mission_id", String(ID_LEN), nullable=False),
    Column("task", LongText, nullable=False),
    Column("status", String(16), nullable=False),
    Column("progress", Double),
    Column("time", UtcDateTime, nullable=False),
    Column("accepted", Boolean, nullable=False),
    Column("note", LongText),
)

state_vectors = Table(
    "state_vectors",
    metadata,
    Column("id", BigId, primary_key=True, autoincrement=True),
    Column("vehicle", String(NAME_LEN), nullable=False),
    Column("msg_id", String(MSG_ID_LEN), nullable=False),
    Column("mission_id", String(ID_LEN)),
    Column("time", UtcDateTime, nullable=False),
    Column("lat", Double, nullable=False),
    Column("lon", Double, nullable=False),
    Column("depth", Double, nullable=False),
    Column("altitude", Double, nullable=False),
    Column("speed", Double, nullable=False),
    Column("heading", Double, nullable=False),
    Column("battery", Double),
    Column("salinity", Double),
    Column("temperature", Double),
)

events = Table(
    "events",
    metadata,
    Column("id", BigId, primary_key=True, autoincrement=True),
    Column("vehicle", String(NAME_LEN), nullable=False),
    Column("msg_id", String(MSG_ID_LEN), nullable=False),
    Column("mission_id", String(ID_LEN)),
    Column("time", UtcDateTime, nullable=False),
    Column("type", String(NAME_LEN), nullable=False),
    Column("severity", String(16), nullable=False),
    Column("description", LongText, nullable=False),
)

notifications = Table(
    "notifications",
    metadata,
    Column("id", BigId, primary_key=True, autoincrement=True),
    Column("time", UtcDateTime, nullable=False),
    Column("mission_id", String(ID_LEN)),
    Column("vehicle", String(NAME_LEN)),
    Column("kind", String(NAME_LEN), nullable=False),
    Column("detail", LongText, nullable=False),  # JSON object
)

timings = Table(
    "timings",
    metadata,
    Column("id", BigId, primary_key=True, autoincrement=True),
    Column("mission_id", String(ID_LEN)),
    Column("activity", String(NAME_LEN), nullable=False),
    Column("sub", String(NAME_LEN), nullable=False),
    Column("ms", Double, nullable=False),
    Column("count", Integer, nullable=False),
    Column("time", UtcDateTime, nullable=False),
)

# --- Revision 0002: the graph journal (outbox) and the writers' watermarks. ---
graph_journal = Table(
    "graph_journal",
    metadata,
    Column("seq", BigId, primary_key=True, autoincrement=True),
    Column("kind", String(16), nullable=False),
    Column("mission_id", String(ID_LEN)),
    Column("payload", LongText, nullable=False),  # JSON array, see history.journal
)

writer_state = Table(
    "writer_state",
    metadata,
    Column("name", String(NAME_LEN), primary_key=True),
    Column("watermark", BigInteger, nullable=False),
    Column("updated", UtcDateTime, nullable=False),
)

# --- Revision 0003: plan changes (reassignments, edits) made while a mission runs. ---
plan_changes = Table(
    "plan_changes",
    metadata,
    Column("mission_id", String(ID_LEN), primary_key=True),
    Column("number", Integer, primary_key=True),  # 1, 2, … within the mission, in the order applied
    Column("kind", String(16), nullable=False),  # "reassign" | "edit"
    Column("agent", String(NAME_LEN), nullable=False),  # "manager" (policy auto) or "operator"
    Column("time", UtcDateTime, nullable=False),
    Column("detail", LongText, nullable=False),  # JSON object: what, why, from which trigger
    Column("removed", LongText, nullable=False),  # N-Triples taken out of the mission graph
    Column("added", LongText, nullable=False),  # N-Triples put into it
)

#: Tables :meth:`History.count` accepts.
TABLES = {t.name: t for t in metadata.sorted_tables}
