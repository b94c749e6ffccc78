"""Prepared inserts: each append-only table's INSERT compiled once per dialect, sent as one executemany.

SQLAlchemy builds, caches and processes an ``insert()`` construct on every execution (cache key,
parameter construction per row); for the intake's batches that was a third of the history's time.
Here the statement is compiled once for the history's dialect, its columns' bind processors are
looked up once, and each batch goes to the driver with :meth:`Connection.exec_driver_sql` as one
``executemany`` (errors are still SQLAlchemy's, so :class:`History` maps them as before).
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from typing import Any

from sqlalchemy import Connection, Dialect, Table

from mtrr_kg.errors import HistoryError

__all__ = ["PreparedInserts"]


class _Insert:
    """One table's INSERT compiled for one dialect, with its columns' bind processors."""

    def __init__(self, table: Table, dialect: Dialect) -> None:
        columns = [c for c in table.columns if not (c.primary_key and c.autoincrement is True)]
        columns = [c for c in columns if not (c.primary_key and isinstance(c.autoincrement, str))]
        if any(c.default is not None or c.server_default is not None for c in columns):
            # A default would be overridden by the None sent for a missing key: not supported here.
            raise HistoryError(f"table {table.name}: prepared inserts do not support column defaults")
        keys = [c.name for c in columns]
        compiled = table.insert().compile(dialect=dialect, column_keys=keys, for_executemany=True)
        self.sql = compiled.string
        order = compiled.positiontup
        self.positional = order is not None
        self.keys = list(order) if order is not None else keys
        by_name = {c.name: c for c in columns}
        self.processors: list[tuple[str, Callable[[Any], Any] | None]] = [
            (key, by_name[key].type.dialect_impl(dialect).bind_processor(dialect)) for key in self.keys
        ]
        self._get = operator.itemgetter(*self.keys)
        self._converted = [(i, p) for i, (_, p) in enumerate(self.processors) if p is not None]

    def parameters(self, rows: list[dict[str, Any]]) -> list[Any]:
        procs = self.processors
        if self.positional:
            return [self._row(r) for r in rows]
        return [{k: p(r.get(k)) if p else r.get(k) for k, p in procs} for r in rows]

    def _row(self, r: dict[str, Any]) -> tuple[Any, ...]:
        # A row holding every column (the batches' own rows do) is read in one C call and only the
        # columns with a bind processor are touched; a row missing some takes the general path.
        try:
            values = self._get(r)
        except KeyError:
            return tuple([p(r.get(k)) if p else r.get(k) for k, p in self.processors])
        if not self._converted:
            return values if isinstance(values, tuple) else (values,)
        out = list(values) if isinstance(values, tuple) else [values]
        for i, p in self._converted:
            out[i] = p(out[i])
        return tuple(out)


class PreparedInserts:
    """Every append-only table's INSERT, prepared once for a history's dialect (on first use)."""

    def __init__(self, dialect: Dialect) -> None:
        self._dialect = dialect
        self._inserts: dict[str, _Insert] = {}

    def execute(self, conn: Connection, table: Table, rows: list[dict[str, Any]]) -> None:
        """Insert ``rows`` (dicts by column name; a missing key is NULL) with one executemany."""
        insert = self._inserts.get(table.name)
        if insert is None:
            insert = self._inserts[table.name] = _Insert(table, self._dialect)
        conn.exec_driver_sql(insert.sql, insert.parameters(rows))
