"""Alembic environment for the history schema.

The history runs migrations programmatically (``History(url)`` upgrades to head) and hands its own
connection over in ``config.attributes["connection"]``; no ``alembic.ini`` is needed at run time. For
developers, ``alembic -x url=sqlite:///h.sqlite ...`` with ``script_location`` pointing here also works.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection, create_engine

config = context.config


def _run(connection: Connection) -> None:
    context.configure(connection=connection, render_as_batch=True, transaction_per_migration=False)
    with context.begin_transaction():
        context.run_migrations()


connection = config.attributes.get("connection")
if connection is not None:
    _run(connection)
else:
    url = context.get_x_argument(as_dictionary=True).get("url") or config.get_main_option("sqlalchemy.url")
    if not url:
        raise SystemExit("give the database URL: alembic -x url=... upgrade head")
    with create_engine(url).connect() as conn:
        _run(conn)
        conn.commit()
