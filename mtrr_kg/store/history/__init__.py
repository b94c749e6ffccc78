"""The relational history: every mission, dispatch, state change and report, and the graph journal.

The history is the journal of record (DESIGN.md, "Stores"): a report is acknowledged once its
transaction here has committed, durably. Each write that concerns the graph also appends an entry to
``graph_journal`` in the same transaction; the graph writer (:mod:`mtrr_kg.store.writer`) feeds the
graph from it past a watermark. See ``docs/history.md``.

Back ends by SQLAlchemy URL: SQLite (default; WAL, ``synchronous=FULL``, write transactions
``BEGIN IMMEDIATE``), PostgreSQL (``postgresql+psycopg://``) and MariaDB/MySQL (``mysql+pymysql://``).
``History(url)`` creates or upgrades the schema to the newest alembic revision.

The package: :mod:`.engine` (URLs, engines, the schema, the :class:`History` front), :mod:`.writes`
(input checks and :class:`HistoryBatch`: one prepared executemany per table and transaction),
:mod:`.reads` (rows to records), :mod:`.schema`, :mod:`.records`, :mod:`.journal`. Import from here.

Errors: a bad URL raises :class:`ConfigError`; a server that cannot be reached raises
:class:`StoreUnavailable`; anything else the database refuses (and any invalid input: naive datetimes,
over-long ids, non-IRIs where the graph needs an IRI) raises :class:`HistoryError`. A failed call
writes nothing.
"""

from __future__ import annotations

from mtrr_kg.store.history.engine import MIGRATIONS, History, alembic_config
from mtrr_kg.store.history.records import (
    DispatchRecord,
    EventRecord,
    JournalEntry,
    MissionRecord,
    PlanChangeRecord,
    StateChange,
    StatusRecord,
    TimingRecord,
)
from mtrr_kg.store.history.writes import JOURNAL_LOCK, HistoryBatch

__all__ = [
    "JOURNAL_LOCK",
    "MIGRATIONS",
    "DispatchRecord",
    "EventRecord",
    "History",
    "HistoryBatch",
    "JournalEntry",
    "MissionRecord",
    "PlanChangeRecord",
    "StateChange",
    "StatusRecord",
    "TimingRecord",
    "alembic_config",
]
