"""Identifiers compare byte for byte on MariaDB/MySQL: a binary, no-pad collation for every table.

MariaDB and MySQL create text columns with the database's default collation, usually a
case-insensitive and trailing-space-insensitive one (``utf8mb4_general_ci``): ``NTNU-A`` equalled
``ntnu-a`` and ``'m1 '`` equalled ``'m1'``, so a report whose msg_id differed from an earlier one only in
case was dropped as a duplicate, and two such vectors in one batch broke a unique key. SQLite
(``BINARY``) and PostgreSQL (deterministic collations) already compare bytes. This revision converts every
history table to the first binary collation the server has that does not pad: ``utf8mb4_nopad_bin``
(MariaDB), ``utf8mb4_0900_bin`` (MySQL 8), else ``utf8mb4_bin`` (which still ignores trailing spaces).
Nothing happens on the other back ends.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15
"""

from __future__ import annotations

from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

# Every table of revisions 0001-0003 (frozen here: migrations never import the live schema).
TABLES = (
    "missions",
    "mission_vehicles",
    "actions",
    "mission_state_log",
    "task_states",
    "task_state_log",
    "dispatches",
    "status_reports",
    "state_vectors",
    "events",
    "notifications",
    "timings",
    "graph_journal",
    "writer_state",
    "plan_changes",
)
#: Binary collations, best first: no pad (trailing spaces count), then the padding one.
BINARY_COLLATIONS = ("utf8mb4_nopad_bin", "utf8mb4_0900_bin", "utf8mb4_bin")
#: What a downgrade goes back to (the collation revisions 0001-0003 got from a default database).
DEFAULT_COLLATION = "utf8mb4_general_ci"


def _is_mysql() -> bool:
    return op.get_bind().dialect.name in ("mysql", "mariadb")


def binary_collation() -> str:
    """The best binary collation of :data:`BINARY_COLLATIONS` this MariaDB/MySQL server has."""
    bind = op.get_bind()
    for name in BINARY_COLLATIONS:
        # The names are ours, constants above; SHOW COLLATION takes no bound parameter.
        if bind.exec_driver_sql(f"SHOW COLLATION WHERE Collation = '{name}'").first() is not None:
            return name
    raise RuntimeError("this MariaDB/MySQL server has no utf8mb4 binary collation")


def _foreign_keys() -> list[tuple[str, str, str, str, str]]:
    """(table, constraint, column, referenced table, referenced column) of every foreign key here."""
    rows = op.get_bind().exec_driver_sql(
        "SELECT TABLE_NAME, CONSTRAINT_NAME, COLUMN_NAME, REFERENCED_TABLE_NAME, REFERENCED_COLUMN_NAME "
        "FROM information_schema.KEY_COLUMN_USAGE "
        "WHERE TABLE_SCHEMA = DATABASE() AND REFERENCED_TABLE_NAME IS NOT NULL "
        "ORDER BY TABLE_NAME, CONSTRAINT_NAME, ORDINAL_POSITION"
    )
    return [(r[0], r[1], r[2], r[3], r[4]) for r in rows]


def _convert(collation: str) -> None:
    bind = op.get_bind()
    # MariaDB refuses to change the collation of a column a foreign key uses (missions.id and the
    # mission_id columns that reference it), even with the checks off: the keys are dropped, the
    # tables converted, and the same keys (same names) created again. Names come from the server's
    # catalogue and our constants; DDL takes no bound parameters.
    keys = [k for k in _foreign_keys() if k[0] in TABLES]
    for table, name, *_ in keys:
        bind.exec_driver_sql(f"ALTER TABLE `{table}` DROP FOREIGN KEY `{name}`")
    for table in TABLES:
        bind.exec_driver_sql(f"ALTER TABLE `{table}` CONVERT TO CHARACTER SET utf8mb4 COLLATE {collation}")
    for table, name, column, ref_table, ref_column in keys:
        bind.exec_driver_sql(
            f"ALTER TABLE `{table}` ADD CONSTRAINT `{name}` FOREIGN KEY (`{column}`) "
            f"REFERENCES `{ref_table}` (`{ref_column}`)"
        )


def upgrade() -> None:
    if _is_mysql():
        _convert(binary_collation())


def downgrade() -> None:
    if _is_mysql():
        _convert(DEFAULT_COLLATION)
