"""The history's engine: database URLs to SQLAlchemy engines, the schema, and :class:`History`.

:class:`History` is the front: it opens the engine, upgrades the schema, maps database errors to the
library's, runs each write in a transaction (:mod:`~mtrr_kg.store.history.writes` has the writes
themselves) and each read in a read transaction (:mod:`~mtrr_kg.store.history.reads`), and tells
journal listeners after a commit. See :mod:`mtrr_kg.store.history` for the contracts.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path
from typing import Any, TypeVar

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import ColumnElement, Connection, Engine, create_engine, event, select, text
from sqlalchemy import exc as sa_exc
from sqlalchemy.engine import make_url
from sqlalchemy.pool import StaticPool

from mtrr_kg import redaction
from mtrr_kg.errors import ConfigError, HistoryError, HistoryRefused, StoreUnavailable
from mtrr_kg.model import (
    EventReport,
    Mission,
    MissionState,
    Notification,
    StateVector,
    Task,
    TaskState,
    TaskStatusReport,
    Vehicle,
)
from mtrr_kg.store.history import reads
from mtrr_kg.store.history import schema as t
from mtrr_kg.store.history.prepared import PreparedInserts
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

__all__ = ["MIGRATIONS", "History", "alembic_config"]

log = logging.getLogger("mtrr_kg.store.history")
MIGRATIONS = Path(__file__).resolve().parent.parent / "migrations"
R = TypeVar("R")


def _redacted(url: str) -> str:
    try:
        return make_url(url).render_as_string(hide_password=True)
    except sa_exc.ArgumentError:
        return redaction.url(url)


def _make_engine(url: str) -> Engine:
    try:
        u = make_url(url)
    except sa_exc.ArgumentError as e:
        raise ConfigError(
            f"history URL {redaction.url(url)!r} is not a database URL",
            hint="use e.g. sqlite:///mtrr-data/history.sqlite or postgresql+psycopg://user@host/db",
        ) from e
    backend = u.get_backend_name()
    try:
        if backend == "sqlite":
            return _sqlite_engine(url, u.database)
        if backend in ("postgresql", "mysql", "mariadb"):
            args: dict[str, Any] = {}
            if backend != "postgresql" and "charset" not in u.query:
                args["charset"] = "utf8mb4"
            return create_engine(u, pool_pre_ping=True, connect_args=args)
    except (sa_exc.NoSuchModuleError, ModuleNotFoundError) as e:
        raise ConfigError(
            f"history URL {_redacted(url)}: database driver not installed ({e})",
            hint="pip install 'mtrr-kg[postgres]' or 'mtrr-kg[mysql]'",
        ) from e
    raise ConfigError(
        f"history URL {_redacted(url)}: unsupported database {backend!r}",
        hint="the history runs on SQLite, PostgreSQL and MariaDB/MySQL",
    )


def _sqlite_engine(url: str, database: str | None) -> Engine:
    memory = not database or database == ":memory:" or database.startswith("file::memory:")
    if not memory and database is not None:
        Path(database).expanduser().parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(
        url,
        connect_args={"check_same_thread": False, "timeout": 30.0},
        **({"poolclass": StaticPool} if memory else {}),
    )

    @event.listens_for(engine, "connect")
    def _connect(dbapi_conn: Any, _record: object) -> None:
        # Take transaction control from pysqlite, so that BEGIN is ours (below).
        dbapi_conn.isolation_level = None
        cur = dbapi_conn.cursor()
        if not memory:
            cur.execute("PRAGMA journal_mode=WAL")
        # FULL: a commit is on disk (the WAL is fsync'd) before it returns - an acknowledged report
        # survives power loss, not only a crash of the process.
        cur.execute("PRAGMA synchronous=FULL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Connection) -> None:
        # Write transactions take the write lock up front: a deferred transaction that reads (the
        # duplicate check) and then writes could otherwise fail with SQLITE_BUSY mid-way.
        write = conn.get_execution_options().get("mtrr_write", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if write else "BEGIN")

    return engine


def alembic_config() -> Config:
    """An alembic configuration for the shipped migrations (no ini file); pass a connection in
    ``config.attributes["connection"]`` to run commands on it."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    return cfg


class History:
    """The relational history at ``url`` (SQLAlchemy URL); see the module docstring.

    Each write method is its own transaction, committed durably before it returns; use
    :meth:`batch` to group several in one. Reads return the model's records with aware UTC times.
    """

    def __init__(self, url: str) -> None:
        self.url = url
        self._shown = _redacted(url)
        self._engine = _make_engine(url)
        self.dialect = self._engine.dialect.name
        self._inserts = PreparedInserts(self._engine.dialect)
        self._listeners: list[Callable[[int], None]] = []
        self._listeners_lock = threading.Lock()
        # wall seconds during which at least one write transaction was open (see write_seconds)
        self._writing = 0.0
        self._open_writes = 0
        self._open_since = 0.0
        with self._mapped("creating or upgrading the schema"):
            self._upgrade()

    # --- schema ---
    def _upgrade(self) -> None:
        cfg = alembic_config()
        head = ScriptDirectory.from_config(cfg).get_current_head()
        with self._engine.connect() as conn:
            conn.execution_options(mtrr_write=True)
            with conn.begin():
                current = MigrationContext.configure(conn).get_current_revision()
                if current == head:
                    return
                log.info("history %s: upgrading schema %s -> %s", self._shown, current, head)
                cfg.attributes["connection"] = conn
                command.upgrade(cfg, "head")

    def revision(self) -> str | None:
        """The schema's alembic revision (the head after construction)."""
        with self._read() as conn:
            return MigrationContext.configure(conn).get_current_revision()

    def close(self) -> None:
        """Release every connection; the history is unusable afterwards."""
        self._engine.dispose()

    def __enter__(self) -> History:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- transactions and error mapping ---
    @contextmanager
    def _mapped(self, what: str) -> Iterator[None]:
        try:
            yield
        except sa_exc.DBAPIError as e:
            reason = str(e.orig).strip().splitlines()[0] if e.orig is not None else str(e)
            if e.connection_invalidated or self._unreachable(e):
                raise StoreUnavailable(
                    f"history database {self._shown} cannot be reached while {what}: {reason}",
                    hint="check that the database server runs and the URL is right; retry later",
                ) from e
            if isinstance(e, sa_exc.IntegrityError | sa_exc.DataError):
                # A unique key, a length, a value the column cannot hold: the same input fails again.
                raise HistoryRefused(f"history database {self._shown} refused {what}: {reason}") from e
            raise HistoryError(f"history database {self._shown} refused {what}: {reason}") from e
        except sa_exc.SQLAlchemyError as e:
            raise HistoryError(f"history database {self._shown} failed {what}: {e}") from e

    def _unreachable(self, e: sa_exc.DBAPIError) -> bool:
        if not isinstance(e, sa_exc.OperationalError):
            return False
        if self.dialect == "sqlite":
            return "locked" in str(e.orig) or "busy" in str(e.orig)
        return True  # connection refused, lost, timed out; deadlocks and lock waits are retryable too

    @contextmanager
    def batch(self) -> Iterator[HistoryBatch]:
        """One transaction: committed (durably) when the block exits, rolled back on any exception.

        Journal listeners (the graph writer) are told after the commit. The block's wall time,
        committed or not, counts in :attr:`write_seconds`.
        """
        journaled = 0
        self._write_opened()
        try:
            with self._mapped("a write"), self._engine.connect() as conn:
                conn.execution_options(mtrr_write=True)
                with conn.begin():
                    b = HistoryBatch(conn, self.dialect, self._inserts)
                    yield b
                    b.flush()  # the collected rows, one executemany per table, inside the transaction
                    journaled = b.journaled
        finally:
            self._write_closed()
        if journaled:
            self._tell(journaled)

    def _write_opened(self) -> None:
        with self._listeners_lock:
            if self._open_writes == 0:
                self._open_since = time.perf_counter()
            self._open_writes += 1

    def _write_closed(self) -> None:
        with self._listeners_lock:
            self._open_writes -= 1
            if self._open_writes == 0:
                self._writing += time.perf_counter() - self._open_since

    @property
    def write_seconds(self) -> float:
        """Wall seconds since this history was opened during which at least one of its write
        transactions was open (building the rows, waiting for the database, committing): a
        counter that only grows, by at most the time elapsed, however many threads write at once.
        Its rate is the intake's duty cycle: near 1 when the intake commits back to back (a flood,
        or an intake slowed by other work on its cores), low for a steady fleet (the SPARQL
        endpoint's admission control reads it, mtrr_kg/web/intake_signal.py)."""
        with self._listeners_lock:
            open_now = time.perf_counter() - self._open_since if self._open_writes else 0.0
            return self._writing + open_now

    def _write(self, fn: Callable[[HistoryBatch], R]) -> R:
        with self.batch() as b:
            return fn(b)

    @contextmanager
    def _read(self) -> Iterator[Connection]:
        with self._mapped("a read"), self._engine.connect() as conn, conn.begin():
            yield conn

    # --- journal listeners ---
    def add_journal_listener(self, fn: Callable[[int], None]) -> None:
        """Call ``fn(n)`` after each commit that appended ``n`` journal entries (once per ``fn``)."""
        with self._listeners_lock:
            if fn not in self._listeners:
                self._listeners.append(fn)

    def remove_journal_listener(self, fn: Callable[[int], None]) -> None:
        with self._listeners_lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    def _tell(self, n: int) -> None:
        with self._listeners_lock:
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(n)
            except Exception:  # a listener must not turn a committed write into an error
                log.exception("journal listener %r failed", fn)

    # --- writes (each its own transaction; see HistoryBatch for the contracts) ---
    def record_mission(
        self,
        mission: Mission,
        vehicles: Mapping[str, Vehicle],
        *,
        mode: str,
        plan_text: str,
        state: MissionState,
        time: datetime,
    ) -> None:
        """See :meth:`HistoryBatch.record_mission`."""
        self._write(
            lambda b: b.record_mission(
                mission, vehicles, mode=mode, plan_text=plan_text, state=state, time=time
            )
        )

    def set_mission_state(
        self, mission_id: str, state: MissionState, time: datetime, reason: str | None = None
    ) -> None:
        """See :meth:`HistoryBatch.set_mission_state`."""
        self._write(lambda b: b.set_mission_state(mission_id, state, time, reason))

    def set_task_state(self, mission_id: str, action_iri: str, state: TaskState, time: datetime) -> None:
        """See :meth:`HistoryBatch.set_task_state`."""
        self._write(lambda b: b.set_task_state(mission_id, action_iri, state, time))

    def record_dispatch(self, mission_id: str, vehicle_iri: str, task: Task, time: datetime) -> None:
        """See :meth:`HistoryBatch.record_dispatch`."""
        self._write(lambda b: b.record_dispatch(mission_id, vehicle_iri, task, time))

    def append_status(
        self,
        report: TaskStatusReport,
        *,
        accepted: bool,
        note: str | None = None,
        vehicle_iri: str | None = None,
    ) -> bool:
        """See :meth:`HistoryBatch.append_status`."""
        return self._write(
            lambda b: b.append_status(report, accepted=accepted, note=note, vehicle_iri=vehicle_iri)
        )

    def append_state_vectors(
        self,
        items: Sequence[tuple[StateVector, str | None]],
        vehicle_iris: Mapping[str, str] | None = None,
    ) -> int:
        """See :meth:`HistoryBatch.append_state_vectors`."""
        return self._write(lambda b: b.append_state_vectors(items, vehicle_iris))

    def append_event(
        self, report: EventReport, mission_id: str | None, vehicle_iri: str | None = None
    ) -> bool:
        """See :meth:`HistoryBatch.append_event`."""
        return self._write(lambda b: b.append_event(report, mission_id, vehicle_iri))

    def append_notification(self, n: Notification) -> None:
        """See :meth:`HistoryBatch.append_notification`."""
        self._write(lambda b: b.append_notification(n))

    def record_timing(
        self, mission_id: str | None, activity: str, sub: str, ms: float, time: datetime, count: int = 1
    ) -> None:
        """See :meth:`HistoryBatch.record_timing`."""
        self._write(lambda b: b.record_timing(mission_id, activity, sub, ms, time, count))

    # --- reads (each in one read transaction; see mtrr_kg.store.history.reads) ---
    def mission(self, mission_id: str) -> MissionRecord | None:
        """The recorded mission ``mission_id``, or None."""
        found = self._missions(t.missions.c.id == mission_id)
        return found[0] if found else None

    def missions(self, states: Iterable[MissionState] | None = None) -> list[MissionRecord]:
        """Every recorded mission (only those in ``states`` when given), oldest first."""
        if states is None:
            return self._missions(None)
        wanted = [MissionState(s).value for s in states]
        return self._missions(t.missions.c.state.in_(wanted)) if wanted else []

    def _missions(self, where: ColumnElement[bool] | None) -> list[MissionRecord]:
        with self._read() as conn:
            return reads.missions(conn, where)

    def mission_iris(self, mission_ids: Iterable[str]) -> dict[str, str]:
        """Mission id → mission IRI for those of ``mission_ids`` that are recorded."""
        with self._read() as conn:
            return reads.mission_iris(conn, mission_ids)

    def task_states(self, mission_id: str) -> dict[str, TaskState]:
        """Action IRI → current state, for every action of the mission (empty for an unknown id)."""
        with self._read() as conn:
            return reads.task_states(conn, mission_id)

    def task_state_log(self, mission_id: str) -> list[StateChange]:
        """Every task state change of the mission, in the order recorded."""
        with self._read() as conn:
            return reads.state_log(conn, t.task_state_log, mission_id)

    def mission_state_log(self, mission_id: str) -> list[StateChange]:
        """Every state the mission went through, with reasons, in the order recorded."""
        with self._read() as conn:
            return reads.state_log(conn, t.mission_state_log, mission_id)

    def dispatches(self, mission_id: str) -> list[DispatchRecord]:
        """Every task sent in the mission, in the order sent."""
        with self._read() as conn:
            return reads.dispatches(conn, mission_id)

    def status_reports(self, mission_id: str) -> list[StatusRecord]:
        """Every task status report of the mission (accepted or not), in the order received."""
        with self._read() as conn:
            return reads.status_reports(conn, mission_id)

    def has_status(self, vehicle: str, msg_id: str) -> bool:
        """Whether task status report ``msg_id`` of ``vehicle`` is stored, accepted or not (one
        lookup by its unique key, in a read transaction: it never waits for a writer)."""
        c = t.status_reports.c
        with self._read() as conn:
            query = select(c.msg_id).where(c.vehicle == vehicle, c.msg_id == msg_id).limit(1)
            return conn.execute(query).first() is not None

    def last_vector_times(self, codenames: Iterable[str]) -> dict[str, datetime]:
        """codename → time of its latest stored state vector, for the vehicles that have one (one
        indexed lookup each: ``ix_state_vectors_vehicle_time``)."""
        with self._read() as conn:
            return reads.last_vector_times(conn, codenames)

    def state_vectors(
        self, *, vehicle: str | None = None, mission_id: str | None = None, limit: int | None = None
    ) -> list[StateVector]:
        """Stored state vectors (of one vehicle and/or mission), by time then arrival."""
        with self._read() as conn:
            return reads.state_vectors(conn, vehicle=vehicle, mission_id=mission_id, limit=limit)

    def events(self, mission_id: str | None = None) -> list[EventRecord]:
        """Vehicle event reports (of one mission when given), in the order received."""
        with self._read() as conn:
            return reads.events(conn, mission_id)

    def plan_changes(self, mission_id: str) -> list[PlanChangeRecord]:
        """The plan changes of a mission, in the order applied (empty for an unknown id)."""
        with self._read() as conn:
            return reads.plan_changes(conn, mission_id)

    def notifications(self, mission_id: str | None = None) -> list[Notification]:
        """Notifications sent to the operator (about one mission when given), in the order sent."""
        with self._read() as conn:
            return reads.notifications(conn, mission_id)

    def timings(self, mission_id: str) -> list[TimingRecord]:
        """Activity timings recorded for the mission, in the order recorded."""
        with self._read() as conn:
            return reads.timings(conn, mission_id)

    def count(self, table: str) -> int:
        """Number of rows in one history table (HistoryError for an unknown table name)."""
        with self._read() as conn:
            return reads.count(conn, table)

    # --- the graph journal (used by the graph writer) ---
    def journal_after(self, seq: int, limit: int) -> list[JournalEntry]:
        """Up to ``limit`` journal entries with sequence numbers above ``seq``, in order."""
        with self._read() as conn:
            return reads.journal_after(conn, seq, limit)

    def journal_head(self) -> int:
        """The highest journal sequence number (0 when the journal is empty)."""
        with self._read() as conn:
            return reads.journal_head(conn)

    def journal_backlog(self, seq: int) -> int:
        """How many journal entries lie above ``seq``."""
        with self._read() as conn:
            return reads.journal_backlog(conn, seq)

    def watermark(self, name: str) -> int:
        """Writer ``name``'s persisted watermark (0 when it has never written)."""
        with self._read() as conn:
            return reads.watermark(conn, name)

    def set_watermark(self, name: str, seq: int) -> None:
        """Persist writer ``name``'s watermark (durably, like every write)."""
        if name == JOURNAL_LOCK:
            raise HistoryError(f"{JOURNAL_LOCK!r} is reserved")
        self._write(lambda b: b.set_watermark(name, seq))

    def execute_sql(self, sql: str) -> None:
        """Run one literal SQL statement in a write transaction (maintenance and tests; no parameters)."""
        with self.batch() as b:
            b.connection.execute(text(sql))
