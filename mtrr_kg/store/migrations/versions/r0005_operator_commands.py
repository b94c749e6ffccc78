"""Operator commands: the audit of who commanded what, when, and with which result.

One row per command received from the console (HTTP) or the MQTT command channel: the operator's
name (a token name, or "anonymous"), the channel, the command and its target, a JSON summary of its
arguments (sizes of uploaded texts, not the texts), whether it succeeded and the manager's answer.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-15
"""

from __future__ import annotations

from typing import Any

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import mysql

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

LongText = sa.Text().with_variant(mysql.LONGTEXT(), "mysql", "mariadb")
Time = sa.DateTime().with_variant(mysql.DATETIME(fsp=6), "mysql", "mariadb")
BigId = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def _table_options() -> dict[str, Any]:
    """On MariaDB/MySQL, the binary no-pad collation revision 0004 gave every other table (names compare
    byte for byte); nothing elsewhere."""
    bind = op.get_bind()
    if bind.dialect.name not in ("mysql", "mariadb"):
        return {}
    for name in ("utf8mb4_nopad_bin", "utf8mb4_0900_bin", "utf8mb4_bin"):
        # Our constants; SHOW COLLATION takes no bound parameter.
        if bind.exec_driver_sql(f"SHOW COLLATION WHERE Collation = '{name}'").first() is not None:
            return {"mysql_charset": "utf8mb4", "mysql_collate": name}
    return {}


def upgrade() -> None:
    op.create_table(
        "operator_commands",
        sa.Column("id", BigId, primary_key=True, autoincrement=True),
        sa.Column("time", Time, nullable=False),
        sa.Column("operator", sa.String(128), nullable=False),
        sa.Column("via", sa.String(16), nullable=False),
        sa.Column("command", sa.String(64), nullable=False),
        sa.Column("mission_id", sa.String(200)),
        sa.Column("vehicle", sa.String(128)),
        sa.Column("args", LongText, nullable=False),
        sa.Column("ok", sa.Boolean, nullable=False),
        sa.Column("result", LongText, nullable=False),
        **_table_options(),
    )
    op.create_index("ix_operator_commands_time", "operator_commands", ["time"])


def downgrade() -> None:
    op.drop_index("ix_operator_commands_time", "operator_commands")
    op.drop_table("operator_commands")
