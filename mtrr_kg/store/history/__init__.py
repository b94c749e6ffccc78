"""The relational history: every mission, dispatch, state change and report, and the graph journal.

The history is the journal of record (DESIGN.md, "Stores"): a report is acknowledged once its
transaction here has committed, durably. Each write that concerns the graph also appends an entry to
``graph_journal`` in the same transaction; the graph writer (:mod:`mtrr_kg.store.writer`) feeds the
graph from it past a watermark. See ``docs/history.md``.

Back ends by SQLAlchemy URL: SQLite (default; WAL, ``synchronous=FULL``, write transactions
``BEGIN IMMEDIATE``), PostgreSQL (``postgresql+psycopg://``) and MariaDB/MySQL (``mysql+pymysql://``).
``History(url)`` creates or upgrades the schema to the newest alembic revision.

Errors: a bad URL raises :class:`ConfigError`; a server that cannot be reached raises
:class:`StoreUnavailable`; anything else the database refuses (and any invalid input: naive datetimes,
over-long ids, non-IRIs where the graph needs an IRI) raises :class:`HistoryError`. A failed call
writes nothing.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, Engine, and_, create_engine, event, func, or_, select, text, update
from sqlalchemy import exc as sa_exc
from sqlalchemy.engine import make_url
from sqlalchemy.pool import StaticPool

from mtrr_kg import redaction
from mtrr_kg.errors import ConfigError, HistoryError, HistoryRefused, StoreUnavailable
from mtrr_kg.model import (
    Action,
    EventReport,
    Mission,
    MissionState,
    Notification,
    StateVector,
    Task,
    TaskState,
    TaskStatus,
    TaskStatusReport,
    Vehicle,
)
from mtrr_kg.store import rdfmap
from mtrr_kg.store.history import journal
from mtrr_kg.store.history import schema as t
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

__all__ = [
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

log = logging.getLogger(__name__)
MIGRATIONS = Path(__file__).resolve().parent.parent / "migrations"
JOURNAL_LOCK = "~journal"
_IN_CHUNK = 400  # bound parameters per IN (...) list, well under every engine's limit
R = TypeVar("R")


def _redacted(url: str) -> str:
    try:
        return make_url(url).render_as_string(hide_password=True)
    except sa_exc.ArgumentError:
        return redaction.url(url)


def _utc(value: datetime, what: str) -> datetime:
    if not isinstance(value, datetime) or value.tzinfo is None:
        raise HistoryRefused(f"{what}: {value!r} is not a timezone-aware datetime")
    return value.astimezone(UTC)


def _bounded(value: str, limit: int, what: str) -> str:
    if not isinstance(value, str) or not value:
        raise HistoryRefused(f"{what} must be a non-empty string, got {value!r}")
    if len(value) > limit:
        raise HistoryRefused(f"{what} is {len(value)} characters long; the history keeps at most {limit}")
    return value


def _iri(value: str, what: str) -> str:
    _bounded(value, t.IRI_LEN, what)
    if not rdfmap.is_iri(value):
        raise HistoryRefused(f"{what} {value!r} is not an absolute IRI")
    return value


def _vehicle_iri(value: str | None) -> str | None:
    """A vehicle IRI to journal with a report (None when not known); HistoryRefused for a non-IRI."""
    return None if value is None else _iri(value, "reporting vehicle IRI")


def _json(value: Mapping[str, Any], what: str) -> str:
    try:
        return json.dumps(dict(value), sort_keys=True, ensure_ascii=False)
    except (TypeError, ValueError) as e:
        raise HistoryRefused(f"{what} cannot be stored as JSON: {e}") from e


class HistoryBatch:
    """Writes inside one transaction (see :meth:`History.batch`); the same methods as :class:`History`.

    Journal entries written here become visible to the graph writer only when the batch commits.
    """

    def __init__(self, history: History, conn: Connection) -> None:
        self._h = history
        self._c = conn
        self._journal_locked = False
        self.journaled = 0  #: journal entries appended in this batch

    @property
    def connection(self) -> Connection:
        """The batch's connection, for a module that keeps its own table (mtrr_kg/audit.py)."""
        return self._c

    # --- the journal ---
    def _journal(self, kind: str, mission_id: str | None, payloads: Sequence[list[Any]]) -> None:
        if payloads:
            self._journal_rows(
                [{"kind": kind, "mission_id": mission_id, "payload": journal.dumps(p)} for p in payloads]
            )

    def _journal_rows(self, rows: list[dict[str, Any]]) -> None:
        if not self._journal_locked and self._h.dialect != "sqlite":
            # Serialize journaling transactions so sequence numbers commit in order (see r0002): on
            # SQLite the write transaction (BEGIN IMMEDIATE) is exclusive already.
            self._c.execute(
                update(t.writer_state)
                .where(t.writer_state.c.name == JOURNAL_LOCK)
                .values(watermark=t.writer_state.c.watermark + 1)
            )
            self._journal_locked = True
        self._c.execute(t.graph_journal.insert(), rows)
        self.journaled += len(rows)

    def _mission_iri(self, mission_id: str) -> str:
        row = self._c.execute(select(t.missions.c.iri).where(t.missions.c.id == mission_id)).first()
        if row is None:
            raise HistoryError(f"no mission {mission_id!r} in the history")
        return str(row[0])

    # --- missions and tasks ---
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
        """Record a started mission, its vehicles (IRI → Vehicle) and actions (each PENDING).

        HistoryError when the id is already recorded, ``mode`` is not ``task``/``full``, or an
        assigned vehicle is missing from ``vehicles``.
        """
        mid = _bounded(mission.mission_id, t.ID_LEN, "mission id")
        time = _utc(time, "mission time")
        state = MissionState(state)
        if mode not in ("task", "full"):
            raise HistoryError(f"mission {mid!r}: mode must be 'task' or 'full', got {mode!r}")
        _iri(mission.iri, f"mission {mid!r}: IRI")
        _iri(mission.plan_iri, f"mission {mid!r}: plan IRI")
        missing = [v for v in mission.vehicles if v not in vehicles]
        if missing:
            raise HistoryError(f"mission {mid!r}: no vehicle record for {', '.join(missing)}")
        if self._c.execute(select(t.missions.c.id).where(t.missions.c.id == mid)).first() is not None:
            raise HistoryError(f"mission {mid!r} is already recorded in the history")
        self._c.execute(
            t.missions.insert().values(
                id=mid,
                iri=mission.iri,
                plan_iri=mission.plan_iri,
                mode=mode,
                state=state.value,
                plan_text=plan_text,
                created=time,
                updated=time,
            )
        )
        self._c.execute(
            t.mission_vehicles.insert(),
            [
                {
                    "mission_id": mid,
                    "vehicle_iri": _iri(iri, f"mission {mid!r}: vehicle IRI"),
                    "codename": _bounded(vehicles[iri].codename, t.NAME_LEN, "codename"),
                    "kind": vehicles[iri].kind,
                }
                for iri in dict.fromkeys(mission.vehicles)
            ],
        )
        self._c.execute(
            t.mission_state_log.insert().values(mission_id=mid, state=state.value, reason=None, time=time)
        )
        self._journal(journal.MISSION, mid, [[mission.iri, state.value, time.isoformat(), None]])
        self._insert_actions(mid, mission.actions, time)

    def record_plan_change(
        self,
        mission_id: str,
        number: int,
        *,
        kind: str,
        agent: str,
        time: datetime,
        detail: Mapping[str, Any],
        removed: str,
        added: str,
        actions: Sequence[Action] = (),
    ) -> None:
        """Record change ``number`` (1, 2, … in the order applied) of a running mission's plan: the
        N-Triples it took out of (``removed``) and put into (``added``) the mission graph, and the
        ``actions`` it created, each recorded PENDING like the plan's own; the change is journaled for
        the graph writer in the same transaction.

        HistoryError for an unknown mission, a number already recorded, or an action already known.
        """
        time = _utc(time, "plan change time")
        self._mission_iri(mission_id)
        pc = t.plan_changes
        taken = self._c.execute(
            select(pc.c.number).where(pc.c.mission_id == mission_id, pc.c.number == number)
        ).first()
        if taken is not None:
            raise HistoryError(f"mission {mission_id!r}: plan change {number} is already recorded")
        self._c.execute(
            pc.insert().values(
                mission_id=mission_id,
                number=number,
                kind=_bounded(kind, 16, "plan change kind"),
                agent=_bounded(agent, t.NAME_LEN, "plan change agent"),
                time=time,
                detail=_json(detail, f"plan change {number}: detail"),
                removed=removed,
                added=added,
            )
        )
        # The graph takes the change from the journal, like every other fact (store/writer.py).
        self._journal(journal.PLAN, mission_id, [[number, removed, added]])
        self._insert_actions(mission_id, actions, time)

    def _insert_actions(self, mission_id: str, actions: Sequence[Action], time: datetime) -> None:
        """Record actions of a mission, each PENDING (state, state log and graph journal)."""
        if not actions:
            return
        self._c.execute(
            t.actions.insert(),
            [
                {
                    "mission_id": mission_id,
                    "iri": _iri(a.iri, f"mission {mission_id!r}: action IRI"),
                    "vehicle_iri": _iri(a.vehicle, f"action {a.iri}: vehicle IRI"),
                    "level": a.level,
                    "task_type": _bounded(a.task_type, t.NAME_LEN, f"action {a.iri}: type"),
                    "seq": a.sequence,
                    "parent_iri": a.parent if a.parent is None else _iri(a.parent, "parent action"),
                }
                for a in actions
            ],
        )
        pending = TaskState.PENDING.value
        rows = [{"mission_id": mission_id, "action_iri": a.iri, "state": pending} for a in actions]
        self._c.execute(t.task_states.insert(), [{**r, "updated": time} for r in rows])
        self._c.execute(t.task_state_log.insert(), [{**r, "time": time} for r in rows])
        self._journal(journal.TASK, mission_id, [[a.iri, pending, time.isoformat()] for a in actions])

    def set_mission_state(
        self, mission_id: str, state: MissionState, time: datetime, reason: str | None = None
    ) -> None:
        """Set a recorded mission's state (logged with ``reason``); HistoryError for an unknown id."""
        time = _utc(time, "mission state time")
        state = MissionState(state)
        mission_iri = self._mission_iri(mission_id)
        self._c.execute(
            update(t.missions)
            .where(t.missions.c.id == mission_id)
            .values(state=state.value, updated=time, reason=reason)
        )
        self._c.execute(
            t.mission_state_log.insert().values(
                mission_id=mission_id, state=state.value, reason=reason, time=time
            )
        )
        self._journal(journal.MISSION, mission_id, [[mission_iri, state.value, time.isoformat(), reason]])

    def set_task_state(self, mission_id: str, action_iri: str, state: TaskState, time: datetime) -> None:
        """Set the current state of one action of a recorded mission (and log the change).

        HistoryError when the mission has no such action.
        """
        time = _utc(time, "task state time")
        state = TaskState(state)
        done = self._c.execute(
            update(t.task_states)
            .where(t.task_states.c.mission_id == mission_id, t.task_states.c.action_iri == action_iri)
            .values(state=state.value, updated=time)
        )
        if done.rowcount == 0:
            raise HistoryError(f"mission {mission_id!r} has no action {action_iri!r} in the history")
        self._c.execute(
            t.task_state_log.insert().values(
                mission_id=mission_id, action_iri=action_iri, state=state.value, time=time
            )
        )
        self._journal(journal.TASK, mission_id, [[action_iri, state.value, time.isoformat()]])

    def record_dispatch(self, mission_id: str, vehicle_iri: str, task: Task, time: datetime) -> None:
        """Record a task sent to a vehicle; HistoryError for an unknown mission or a non-IRI task."""
        time = _utc(time, "dispatch time")
        self._mission_iri(mission_id)
        _iri(vehicle_iri, "dispatch vehicle IRI")
        _iri(task.task, "dispatched task")
        if task.level not in ("high", "low"):
            raise HistoryError(f"dispatch of {task.task}: level must be 'high' or 'low', got {task.level!r}")
        self._c.execute(
            t.dispatches.insert().values(
                mission_id=mission_id,
                vehicle_iri=vehicle_iri,
                action_iri=task.task,
                task_type=_bounded(task.type, t.NAME_LEN, "task type"),
                level=task.level,
                seq=task.seq,
                params=_json(task.params, f"dispatch of {task.task}: params"),
                time=time,
            )
        )
        self._journal(
            journal.DISPATCH,
            mission_id,
            [[vehicle_iri, task.task, task.type, task.level, task.seq, time.isoformat()]],
        )

    # --- reports ---
    def _known(self, table: Any, pairs: Iterable[tuple[str, str]]) -> set[tuple[str, str]]:
        """Which (vehicle, msg_id) pairs ``table`` already holds."""
        by_vehicle: dict[str, list[str]] = {}
        for vehicle, msg_id in pairs:
            by_vehicle.setdefault(vehicle, []).append(msg_id)
        found: set[tuple[str, str]] = set()
        # One statement for many vehicles (an OR of per-vehicle IN lists, each served by the
        # (vehicle, msg_id) index): a batch from a large fleet spans hundreds of vehicles, and a
        # statement per vehicle was most of the intake's time.
        clauses: list[Any] = []
        size = 0

        def run() -> None:
            rows = self._c.execute(select(table.c.vehicle, table.c.msg_id).where(or_(*clauses)))
            found.update((r[0], r[1]) for r in rows)
            clauses.clear()

        for vehicle, ids in by_vehicle.items():
            for i in range(0, len(ids), _IN_CHUNK):
                chunk = ids[i : i + _IN_CHUNK]
                if size + len(chunk) + 1 > _IN_CHUNK and clauses:
                    run()
                    size = 0
                clauses.append(and_(table.c.vehicle == vehicle, table.c.msg_id.in_(chunk)))
                size += len(chunk) + 1
        if clauses:
            run()
        return found

    def append_status(
        self,
        report: TaskStatusReport,
        *,
        accepted: bool,
        note: str | None = None,
        vehicle_iri: str | None = None,
    ) -> bool:
        """Store a task status report; False (nothing written) when its msg_id is a repeat.

        Only accepted reports are journaled for the graph; refused ones are kept for audit.
        ``vehicle_iri`` (the IRI the manager knows the vehicle by) is journaled with it, for the graph.
        """
        _bounded(report.vehicle, t.NAME_LEN, "report vehicle")
        _bounded(report.msg_id, t.MSG_ID_LEN, "report msg_id")
        _bounded(report.mission, t.ID_LEN, "report mission id")
        time = _utc(report.time, f"status report {report.msg_id!r}: time")
        status = TaskStatus(report.status)
        if accepted:
            _iri(report.task, f"status report {report.msg_id!r}: task")
        if self._known(t.status_reports, [(report.vehicle, report.msg_id)]):
            return False
        self._c.execute(
            t.status_reports.insert().values(
                vehicle=report.vehicle,
                msg_id=report.msg_id,
                mission_id=report.mission,
                task=report.task,
                status=status.value,
                progress=report.progress,
                time=time,
                accepted=bool(accepted),
                note=note,
            )
        )
        if accepted:
            payload = journal.status_payload(report, _vehicle_iri(vehicle_iri))
            self._journal(journal.STATUS, report.mission, [payload])
        return True

    def append_state_vectors(
        self,
        items: Sequence[tuple[StateVector, str | None]],
        vehicle_iris: Mapping[str, str] | None = None,
    ) -> int:
        """Store state vectors (each with its mission id or None) with one executemany.

        Returns how many were newly stored: repeats of a stored (vehicle, msg_id), and repeats within
        ``items`` after the first, are skipped. ``vehicle_iris`` (codename → IRI, as the manager knows
        them) are journaled with the vectors, for the graph.
        """
        fresh: dict[tuple[str, str], tuple[StateVector, str | None]] = {}
        for v, mission_id in items:
            key = (v.vehicle, v.msg_id)
            if key in fresh:
                continue
            _bounded(v.vehicle, t.NAME_LEN, "state vector vehicle")
            _bounded(v.msg_id, t.MSG_ID_LEN, "state vector msg_id")
            if mission_id is not None:
                _bounded(mission_id, t.ID_LEN, "state vector mission id")
            _utc(v.time, f"state vector {v.msg_id!r}: time")
            fresh[key] = (v, mission_id)
        # Each vehicle's IRI checked once per call, not once per vector.
        known_iris = vehicle_iris or {}
        iris = {c: _vehicle_iri(known_iris.get(c)) for c in {v.vehicle for v, _ in fresh.values()}}
        for key in self._known(t.state_vectors, fresh):
            # pop: a back end that does not compare bytes hands back its own spelling of the key.
            fresh.pop(key, None)
        if not fresh:
            return 0
        rows = []
        entries = []
        for v, mission_id in fresh.values():
            rows.append(
                {
                    "vehicle": v.vehicle,
                    "msg_id": v.msg_id,
                    "mission_id": mission_id,
                    "time": v.time,
                    "lat": v.lat,
                    "lon": v.lon,
                    "depth": v.depth,
                    "altitude": v.altitude,
                    "speed": v.speed,
                    "heading": v.heading,
                    "battery": v.battery,
                    "salinity": v.salinity,
                    "temperature": v.temperature,
                }
            )
            entries.append(
                {
                    "kind": journal.SV,
                    "mission_id": mission_id,
                    "payload": journal.dumps(journal.sv_payload(v, iris.get(v.vehicle))),
                }
            )
        self._c.execute(t.state_vectors.insert(), rows)
        self._journal_rows(entries)
        return len(rows)

    def append_event(
        self, report: EventReport, mission_id: str | None, vehicle_iri: str | None = None
    ) -> bool:
        """Store a vehicle event report; False (nothing written) when its msg_id is a repeat.
        ``vehicle_iri`` is journaled with it, for the graph."""
        _bounded(report.vehicle, t.NAME_LEN, "event vehicle")
        _bounded(report.msg_id, t.MSG_ID_LEN, "event msg_id")
        _bounded(report.type, t.NAME_LEN, "event type")
        time = _utc(report.time, f"event {report.msg_id!r}: time")
        if report.severity not in ("info", "warning", "critical"):
            raise HistoryRefused(f"event {report.msg_id!r}: unknown severity {report.severity!r}")
        if self._known(t.events, [(report.vehicle, report.msg_id)]):
            return False
        self._c.execute(
            t.events.insert().values(
                vehicle=report.vehicle,
                msg_id=report.msg_id,
                mission_id=mission_id,
                time=time,
                type=report.type,
                severity=report.severity,
                description=report.description,
            )
        )
        self._journal(journal.EVENT, mission_id, [journal.event_payload(report, _vehicle_iri(vehicle_iri))])
        return True

    def append_notification(self, n: Notification) -> None:
        """Store a notification sent to the operator (history only; not journaled for the graph)."""
        self._c.execute(
            t.notifications.insert().values(
                time=_utc(n.time, "notification time"),
                mission_id=n.mission,
                vehicle=n.vehicle,
                kind=_bounded(n.kind, t.NAME_LEN, "notification kind"),
                detail=_json(n.detail, f"notification {n.kind!r}: detail"),
            )
        )

    def record_timing(
        self, mission_id: str | None, activity: str, sub: str, ms: float, time: datetime, count: int = 1
    ) -> None:
        """Store how long step ``sub`` of ``activity`` took (ms), e.g. ("start", "validate", 12.5).

        ``count`` > 1 records an aggregate: ``ms`` is the total over that many occurrences.
        """
        if count < 1:
            raise HistoryError(f"timing {activity}/{sub}: count must be at least 1, got {count}")
        self._c.execute(
            t.timings.insert().values(
                mission_id=mission_id,
                activity=_bounded(activity, t.NAME_LEN, "timing activity"),
                sub=_bounded(sub, t.NAME_LEN, "timing step"),
                ms=float(ms),
                count=int(count),
                time=_utc(time, "timing time"),
            )
        )

    def set_watermark(self, name: str, seq: int, time: datetime | None = None) -> None:
        """Persist writer ``name``'s watermark (the last journal seq the graph holds)."""
        now = time or datetime.now(UTC)
        done = self._c.execute(
            update(t.writer_state).where(t.writer_state.c.name == name).values(watermark=seq, updated=now)
        )
        if done.rowcount == 0:
            self._c.execute(t.writer_state.insert().values(name=name, watermark=seq, updated=now))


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
        self._listeners: list[Callable[[int], None]] = []
        self._listeners_lock = threading.Lock()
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

        Journal listeners (the graph writer) are told after the commit.
        """
        with self._mapped("a write"), self._engine.connect() as conn:
            conn.execution_options(mtrr_write=True)
            with conn.begin():
                b = HistoryBatch(self, conn)
                yield b
        if b.journaled:
            self._tell(b.journaled)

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

    # --- reads ---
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

    def _missions(self, where: Any) -> list[MissionRecord]:
        m, mv = t.missions, t.mission_vehicles
        with self._read() as conn:
            q = select(m).order_by(m.c.created, m.c.id)
            rows = conn.execute(q if where is None else q.where(where)).all()
            ids = [r.id for r in rows]
            vehicles: dict[str, dict[str, str]] = {i: {} for i in ids}
            for i in range(0, len(ids), _IN_CHUNK):
                q2 = select(mv).where(mv.c.mission_id.in_(ids[i : i + _IN_CHUNK])).order_by(mv.c.vehicle_iri)
                for v in conn.execute(q2):
                    vehicles[v.mission_id][v.vehicle_iri] = v.codename
        return [
            MissionRecord(
                id=r.id,
                iri=r.iri,
                plan_iri=r.plan_iri,
                mode=r.mode,
                state=MissionState(r.state),
                plan_text=r.plan_text,
                vehicles=vehicles[r.id],
                created=r.created,
                updated=r.updated,
                reason=r.reason,
            )
            for r in rows
        ]

    def mission_iris(self, mission_ids: Iterable[str]) -> dict[str, str]:
        """Mission id → mission IRI for those of ``mission_ids`` that are recorded."""
        ids = list(dict.fromkeys(mission_ids))
        out: dict[str, str] = {}
        with self._read() as conn:
            for i in range(0, len(ids), _IN_CHUNK):
                q = select(t.missions.c.id, t.missions.c.iri).where(
                    t.missions.c.id.in_(ids[i : i + _IN_CHUNK])
                )
                out.update((r.id, r.iri) for r in conn.execute(q))
        return out

    def task_states(self, mission_id: str) -> dict[str, TaskState]:
        """Action IRI → current state, for every action of the mission (empty for an unknown id)."""
        ts = t.task_states
        with self._read() as conn:
            rows = conn.execute(select(ts.c.action_iri, ts.c.state).where(ts.c.mission_id == mission_id))
            return {r.action_iri: TaskState(r.state) for r in rows}

    def task_state_log(self, mission_id: str) -> list[StateChange]:
        """Every task state change of the mission, in the order recorded."""
        log_ = t.task_state_log
        with self._read() as conn:
            rows = conn.execute(select(log_).where(log_.c.mission_id == mission_id).order_by(log_.c.id))
            return [StateChange(state=r.state, time=r.time, action_iri=r.action_iri) for r in rows]

    def mission_state_log(self, mission_id: str) -> list[StateChange]:
        """Every state the mission went through, with reasons, in the order recorded."""
        log_ = t.mission_state_log
        with self._read() as conn:
            rows = conn.execute(select(log_).where(log_.c.mission_id == mission_id).order_by(log_.c.id))
            return [StateChange(state=r.state, time=r.time, reason=r.reason) for r in rows]

    def dispatches(self, mission_id: str) -> list[DispatchRecord]:
        """Every task sent in the mission, in the order sent."""
        d = t.dispatches
        with self._read() as conn:
            rows = conn.execute(select(d).where(d.c.mission_id == mission_id).order_by(d.c.id)).all()
        return [
            DispatchRecord(
                mission_id=r.mission_id,
                vehicle_iri=r.vehicle_iri,
                task=Task(
                    mission_id=r.mission_id,
                    task=r.action_iri,
                    type=r.task_type,
                    level="high" if r.level == "high" else "low",
                    seq=r.seq,
                    params=json.loads(r.params),
                ),
                time=r.time,
            )
            for r in rows
        ]

    def status_reports(self, mission_id: str) -> list[StatusRecord]:
        """Every task status report of the mission (accepted or not), in the order received."""
        s = t.status_reports
        with self._read() as conn:
            rows = conn.execute(select(s).where(s.c.mission_id == mission_id).order_by(s.c.id)).all()
        return [
            StatusRecord(
                report=TaskStatusReport(
                    vehicle=r.vehicle,
                    mission=r.mission_id,
                    task=r.task,
                    status=TaskStatus(r.status),
                    time=r.time,
                    msg_id=r.msg_id,
                    progress=r.progress,
                ),
                accepted=bool(r.accepted),
                note=r.note,
            )
            for r in rows
        ]

    def last_vector_times(self, codenames: Iterable[str]) -> dict[str, datetime]:
        """codename → time of its latest stored state vector, for the vehicles that have one (one
        indexed lookup each: ``ix_state_vectors_vehicle_time``)."""
        sv = t.state_vectors
        out: dict[str, datetime] = {}
        with self._read() as conn:
            for codename in codenames:
                last = conn.execute(select(func.max(sv.c.time)).where(sv.c.vehicle == codename)).scalar()
                if last is not None:
                    out[codename] = t.UtcDateTime().process_result_value(last, conn.dialect) or last
        return out

    def state_vectors(
        self, *, vehicle: str | None = None, mission_id: str | None = None, limit: int | None = None
    ) -> list[StateVector]:
        """Stored state vectors (of one vehicle and/or mission), by time then arrival."""
        sv = t.state_vectors
        q = select(sv).order_by(sv.c.time, sv.c.id)
        if vehicle is not None:
            q = q.where(sv.c.vehicle == vehicle)
        if mission_id is not None:
            q = q.where(sv.c.mission_id == mission_id)
        if limit is not None:
            q = q.limit(limit)
        with self._read() as conn:
            rows = conn.execute(q).all()
        return [
            StateVector(
                vehicle=r.vehicle,
                time=r.time,
                lat=r.lat,
                lon=r.lon,
                depth=r.depth,
                altitude=r.altitude,
                speed=r.speed,
                heading=r.heading,
                msg_id=r.msg_id,
                battery=r.battery,
                salinity=r.salinity,
                temperature=r.temperature,
            )
            for r in rows
        ]

    def events(self, mission_id: str | None = None) -> list[EventRecord]:
        """Vehicle event reports (of one mission when given), in the order received."""
        e = t.events
        q = select(e).order_by(e.c.id)
        if mission_id is not None:
            q = q.where(e.c.mission_id == mission_id)
        with self._read() as conn:
            rows = conn.execute(q).all()
        return [
            EventRecord(
                report=EventReport(
                    vehicle=r.vehicle,
                    time=r.time,
                    type=r.type,
                    severity=r.severity,
                    description=r.description,
                    msg_id=r.msg_id,
                ),
                mission_id=r.mission_id,
            )
            for r in rows
        ]

    def plan_changes(self, mission_id: str) -> list[PlanChangeRecord]:
        """The plan changes of a mission, in the order applied (empty for an unknown id)."""
        pc = t.plan_changes
        with self._read() as conn:
            rows = conn.execute(select(pc).where(pc.c.mission_id == mission_id).order_by(pc.c.number)).all()
        return [
            PlanChangeRecord(
                mission_id=r.mission_id,
                number=r.number,
                kind=r.kind,
                agent=r.agent,
                time=r.time,
                detail=json.loads(r.detail),
                removed=r.removed,
                added=r.added,
            )
            for r in rows
        ]

    def notifications(self, mission_id: str | None = None) -> list[Notification]:
        """Notifications sent to the operator (about one mission when given), in the order sent."""
        n = t.notifications
        q = select(n).order_by(n.c.id)
        if mission_id is not None:
            q = q.where(n.c.mission_id == mission_id)
        with self._read() as conn:
            rows = conn.execute(q).all()
        return [
            Notification(
                time=r.time, mission=r.mission_id, vehicle=r.vehicle, kind=r.kind, detail=json.loads(r.detail)
            )
            for r in rows
        ]

    def timings(self, mission_id: str) -> list[TimingRecord]:
        """Activity timings recorded for the mission, in the order recorded."""
        tm = t.timings
        with self._read() as conn:
            rows = conn.execute(select(tm).where(tm.c.mission_id == mission_id).order_by(tm.c.id)).all()
        return [
            TimingRecord(
                mission_id=r.mission_id,
                activity=r.activity,
                sub=r.sub,
                ms=r.ms,
                time=r.time,
                count=r._mapping["count"],
            )
            for r in rows
        ]

    def count(self, table: str) -> int:
        """Number of rows in one history table (HistoryError for an unknown table name)."""
        if table not in t.TABLES:
            raise HistoryError(f"no history table {table!r}; tables: {', '.join(sorted(t.TABLES))}")
        with self._read() as conn:
            return int(conn.execute(select(func.count()).select_from(t.TABLES[table])).scalar_one())

    # --- the graph journal (used by the graph writer) ---
    def journal_after(self, seq: int, limit: int) -> list[JournalEntry]:
        """Up to ``limit`` journal entries with sequence numbers above ``seq``, in order."""
        j = t.graph_journal
        with self._read() as conn:
            rows = conn.execute(select(j).where(j.c.seq > seq).order_by(j.c.seq).limit(limit)).all()
        return [JournalEntry(r.seq, r.kind, r.mission_id, journal.loads(r.payload)) for r in rows]

    def journal_head(self) -> int:
        """The highest journal sequence number (0 when the journal is empty)."""
        with self._read() as conn:
            return int(conn.execute(select(func.max(t.graph_journal.c.seq))).scalar() or 0)

    def journal_backlog(self, seq: int) -> int:
        """How many journal entries lie above ``seq``."""
        j = t.graph_journal
        with self._read() as conn:
            return int(conn.execute(select(func.count()).select_from(j).where(j.c.seq > seq)).scalar_one())

    def watermark(self, name: str) -> int:
        """Writer ``name``'s persisted watermark (0 when it has never written)."""
        ws = t.writer_state
        with self._read() as conn:
            value = conn.execute(select(ws.c.watermark).where(ws.c.name == name)).scalar()
        return int(value or 0)

    def set_watermark(self, name: str, seq: int) -> None:
        """Persist writer ``name``'s watermark (durably, like every write)."""
        if name == JOURNAL_LOCK:
            raise HistoryError(f"{JOURNAL_LOCK!r} is reserved")
        self._write(lambda b: b.set_watermark(name, seq))

    def execute_sql(self, sql: str) -> None:
        """Run one literal SQL statement in a write transaction (maintenance and tests; no parameters)."""
        with self.batch() as b:
            b._c.execute(text(sql))
