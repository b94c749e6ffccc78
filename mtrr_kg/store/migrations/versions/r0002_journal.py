"""The graph journal (an outbox with one global sequence) and the graph writers' watermarks.

Everything destined for the graph is appended to ``graph_journal`` in the same transaction as its typed
history row; a writer copies entries past its ``writer_state.watermark`` into the graph. The row
``writer_state['~journal']`` is a lock row: every journaling transaction updates it first, so on
PostgreSQL and MariaDB sequence numbers become visible in commit order (no entry can appear below a
watermark a writer has already passed). On SQLite the write transaction itself is exclusive.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-12
"""

from __future__ import annotations

from datetime import datetime

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import mysql

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

LongText = sa.Text().with_variant(mysql.LONGTEXT(), "mysql", "mariadb")
Time = sa.DateTime().with_variant(mysql.DATETIME(fsp=6), "mysql", "mariadb")
BigId = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def upgrade() -> None:
    op.create_table(
        "graph_journal",
        sa.Column("seq", BigId, primary_key=True, autoincrement=True),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("mission_id", sa.String(200)),
        sa.Column("payload", LongText, nullable=False),
        # AUTOINCREMENT: SQLite must never reuse a sequence number, even after the journal is pruned.
        sqlite_autoincrement=True,
    )
    writer_state = op.create_table(
        "writer_state",
        sa.Column("name", sa.String(128), primary_key=True),
        sa.Column("watermark", sa.BigInteger, nullable=False),
        sa.Column("updated", Time, nullable=False),
    )
    op.bulk_insert(writer_state, [{"name": "~journal", "watermark": 0, "updated": datetime(1970, 1, 1)}])


def downgrade() -> None:
    op.drop_table("writer_state")
    op.drop_table("graph_journal")
