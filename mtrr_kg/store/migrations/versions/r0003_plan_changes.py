"""Plan changes: reassignments and edits applied to a running mission, in order.

Each row holds the triples the change took out of and put into the mission's plan (N-Triples), so a
restart replays them onto the stored plan and the graph, and its JSON detail (why, from which trigger).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-12
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import mysql

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

LongText = sa.Text().with_variant(mysql.LONGTEXT(), "mysql", "mariadb")
Time = sa.DateTime().with_variant(mysql.DATETIME(fsp=6), "mysql", "mariadb")


def upgrade() -> None:
    op.create_table(
        "plan_changes",
        sa.Column("mission_id", sa.String(200), primary_key=True),
        sa.Column("number", sa.Integer, primary_key=True),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("agent", sa.String(128), nullable=False),
        sa.Column("time", Time, nullable=False),
        sa.Column("detail", LongText, nullable=False),
        sa.Column("removed", LongText, nullable=False),
        sa.Column("added", LongText, nullable=False),
    )


def downgrade() -> None:
    op.drop_table("plan_changes")
