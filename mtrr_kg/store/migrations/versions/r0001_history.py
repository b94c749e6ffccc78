"""History tables: missions, their vehicles and actions, task states, dispatches and every report.

Revision ID: 0001
Revises:
Create Date: 2026-12-12
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import mysql

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

# Frozen copies of the column types of this revision (migrations never import the live schema).
LongText = sa.Text().with_variant(mysql.LONGTEXT(), "mysql", "mariadb")
Time = sa.DateTime().with_variant(mysql.DATETIME(fsp=6), "mysql", "mariadb")
BigId = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
ID, IRI, NAME, MSG = 200, 500, 128, 255


def _id() -> sa.Column[int]:
    return sa.Column("id", BigId, primary_key=True, autoincrement=True)


def upgrade() -> None:
    op.create_table(
        "missions",
        sa.Column("id", sa.String(ID), primary_key=True),
        sa.Column("iri", sa.String(IRI), nullable=False),
        sa.Column("plan_iri", sa.String(IRI), nullable=False),
        sa.Column("mode", sa.String(8), nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("reason", LongText),
        sa.Column("plan_text", LongText, nullable=False),
        sa.Column("created", Time, nullable=False),
        sa.Column("updated", Time, nullable=False),
        sa.CheckConstraint("mode IN ('task', 'full')", name="ck_missions_mode"),
    )
    op.create_index("ix_missions_state", "missions", ["state"])
    op.create_table(
        "mission_vehicles",
        sa.Column("mission_id", sa.String(ID), sa.ForeignKey("missions.id"), primary_key=True),
        sa.Column("vehicle_iri", sa.String(IRI), primary_key=True),
        sa.Column("codename", sa.String(NAME), nullable=False),
        sa.Column("kind", sa.String(NAME), nullable=False),
    )
    op.create_table(
        "actions",
        sa.Column("mission_id", sa.String(ID), sa.ForeignKey("missions.id"), primary_key=True),
        sa.Column("iri", sa.String(IRI), primary_key=True),
        sa.Column("vehicle_iri", sa.String(IRI), nullable=False),
        sa.Column("level", sa.String(8), nullable=False),
        sa.Column("task_type", sa.String(NAME), nullable=False),
        sa.Column("seq", sa.Integer, nullable=False),
        sa.Column("parent_iri", sa.String(IRI)),
    )
    op.create_table(
        "mission_state_log",
        _id(),
        sa.Column("mission_id", sa.String(ID), sa.ForeignKey("missions.id"), nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("reason", LongText),
        sa.Column("time", Time, nullable=False),
    )
    op.create_index("ix_mission_state_log_mission", "mission_state_log", ["mission_id"])
    op.create_table(
        "task_states",
        sa.Column("mission_id", sa.String(ID), sa.ForeignKey("missions.id"), primary_key=True),
        sa.Column("action_iri", sa.String(IRI), primary_key=True),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("updated", Time, nullable=False),
    )
    op.create_table(
        "task_state_log",
        _id(),
        sa.Column("mission_id", sa.String(ID), sa.ForeignKey("missions.id"), nullable=False),
        sa.Column("action_iri", sa.String(IRI), nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("time", Time, nullable=False),
    )
    op.create_index("ix_task_state_log_mission", "task_state_log", ["mission_id"])
    op.create_table(
        "dispatches",
        _id(),
        sa.Column("mission_id", sa.String(ID), sa.ForeignKey("missions.id"), nullable=False),
        sa.Column("vehicle_iri", sa.String(IRI), nullable=False),
        sa.Column("action_iri", sa.String(IRI), nullable=False),
        sa.Column("task_type", sa.String(NAME), nullable=False),
        sa.Column("level", sa.String(8), nullable=False),
        sa.Column("seq", sa.Integer, nullable=False),
        sa.Column("params", LongText, nullable=False),
        sa.Column("time", Time, nullable=False),
    )
    op.create_index("ix_dispatches_mission", "dispatches", ["mission_id"])
    op.create_table(
        "status_reports",
        _id(),
        sa.Column("vehicle", sa.String(NAME), nullable=False),
        sa.Column("msg_id", sa.String(MSG), nullable=False),
        sa.Column("mission_id", sa.String(ID), nullable=False),
        sa.Column("task", LongText, nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("progress", sa.Double),
        sa.Column("time", Time, nullable=False),
        sa.Column("accepted", sa.Boolean, nullable=False),
        sa.Column("note", LongText),
        sa.UniqueConstraint("vehicle", "msg_id", name="uq_status_reports_msg"),
    )
    op.create_index("ix_status_reports_mission", "status_reports", ["mission_id"])
    op.create_table(
        "state_vectors",
        _id(),
        sa.Column("vehicle", sa.String(NAME), nullable=False),
        sa.Column("msg_id", sa.String(MSG), nullable=False),
        sa.Column("mission_id", sa.String(ID)),
        sa.Column("time", Time, nullable=False),
        *(
            sa.Column(n, sa.Double, nullable=False)
            for n in ("lat", "lon", "depth", "altitude", "speed", "heading")
        ),
        *(sa.Column(n, sa.Double) for n in ("battery", "salinity", "temperature")),
        sa.UniqueConstraint("vehicle", "msg_id", name="uq_state_vectors_msg"),
    )
    op.create_index("ix_state_vectors_vehicle_time", "state_vectors", ["vehicle", "time"])
    op.create_index("ix_state_vectors_mission", "state_vectors", ["mission_id"])
    op.create_table(
        "events",
        _id(),
        sa.Column("vehicle", sa.String(NAME), nullable=False),
        sa.Column("msg_id", sa.String(MSG), nullable=False),
        sa.Column("mission_id", sa.String(ID)),
        sa.Column("time", Time, nullable=False),
        sa.Column("type", sa.String(NAME), nullable=False),
        sa.Column("severity", sa.String(16), nullable=False),
        sa.Column("description", LongText, nullable=False),
        sa.UniqueConstraint("vehicle", "msg_id", name="uq_events_msg"),
    )
    op.create_index("ix_events_mission", "events", ["mission_id"])
    op.create_table(
        "notifications",
        _id(),
        sa.Column("time", Time, nullable=False),
        sa.Column("mission_id", sa.String(ID)),
        sa.Column("vehicle", sa.String(NAME)),
        sa.Column("kind", sa.String(NAME), nullable=False),
        sa.Column("detail", LongText, nullable=False),
    )
    op.create_index("ix_notifications_mission", "notifications", ["mission_id"])
    op.create_table(
        "timings",
        _id(),
        sa.Column("mission_id", sa.String(ID)),
        sa.Column("activity", sa.String(NAME), nullable=False),
        sa.Column("sub", sa.String(NAME), nullable=False),
        sa.Column("ms", sa.Double, nullable=False),
        sa.Column("count", sa.Integer, nullable=False, server_default="1"),
        sa.Column("time", Time, nullable=False),
    )
    op.create_index("ix_timings_mission", "timings", ["mission_id"])


def downgrade() -> None:
    for name in (
        "timings",
        "notifications",
        "events",
        "state_vectors",
        "status_reports",
        "dispatches",
        "task_state_log",
        "task_states",
        "mission_state_log",
        "actions",
        "mission_vehicles",
        "missions",
    ):
        op.drop_table(name)
