"""The history's reads: rows to the model's records, each read inside one read transaction.

Each function takes an open connection (:meth:`History._read` gives one) and selects exactly the
columns a record has, labelled with the record's field names, so a row becomes its record with
``Record(**row._mapping)``: no field-by-field copy to keep in step with the schema. Times come back
aware, in UTC (:class:`~mtrr_kg.store.history.schema.UtcDateTime`).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable, Mapping
from datetime import datetime
from typing import Any, TypeVar

from sqlalchemy import ColumnElement, Connection, Select, Table, func, select

from mtrr_kg.errors import HistoryError
from mtrr_kg.model import (
    EventReport,
    MissionState,
    Notification,
    StateVector,
    Task,
    TaskState,
    TaskStatus,
    TaskStatusReport,
)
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
from mtrr_kg.store.history.writes import IN_CHUNK

R = TypeVar("R")


def _columns(table: Table, record: type[Any], *, skip: Iterable[str] = (), **renamed: str) -> list[Any]:
    """The columns of ``table`` that fill ``record``'s fields (``renamed``: field → column name),
    each labelled with its field's name; fields in ``skip`` are filled otherwise."""
    left_out = set(skip)
    return [
        table.c[renamed.get(f.name, f.name)].label(f.name)
        for f in dataclasses.fields(record)
        if f.name not in left_out
    ]


def _rows(conn: Connection, query: Select[Any]) -> list[dict[str, Any]]:
    return [dict(row._mapping) for row in conn.execute(query)]


def _records(
    conn: Connection, query: Select[Any], record: Callable[..., R], **convert: Callable[[Any], Any]
) -> list[R]:
    """``record(**row)`` for every row of ``query``, with ``convert``'s fields passed through their
    function first (JSON text → mapping, a state name → its enum)."""
    if not convert:
        return [record(**row._mapping) for row in conn.execute(query)]
    out = []
    for row in _rows(conn, query):
        for name, fn in convert.items():
            row[name] = fn(row[name])
        out.append(record(**row))
    return out


def missions(conn: Connection, where: ColumnElement[bool] | None) -> list[MissionRecord]:
    """The missions matching ``where`` (all when None), oldest first, with their vehicles."""
    m, mv = t.missions, t.mission_vehicles
    q = select(*_columns(m, MissionRecord, skip=["vehicles"])).order_by(m.c.created, m.c.id)
    rows = _rows(conn, q if where is None else q.where(where))
    ids = [r["id"] for r in rows]
    vehicles: dict[str, dict[str, str]] = {i: {} for i in ids}
    for i in range(0, len(ids), IN_CHUNK):
        q2 = select(mv).where(mv.c.mission_id.in_(ids[i : i + IN_CHUNK])).order_by(mv.c.vehicle_iri)
        for v in conn.execute(q2):
            vehicles[v.mission_id][v.vehicle_iri] = v.codename
    return [
        MissionRecord(**{**r, "state": MissionState(r["state"]), "vehicles": vehicles[r["id"]]}) for r in rows
    ]


def mission_iris(conn: Connection, mission_ids: Iterable[str]) -> dict[str, str]:
    """Mission id → mission IRI for those of ``mission_ids`` that are recorded."""
    ids = list(dict.fromkeys(mission_ids))
    out: dict[str, str] = {}
    for i in range(0, len(ids), IN_CHUNK):
        q = select(t.missions.c.id, t.missions.c.iri).where(t.missions.c.id.in_(ids[i : i + IN_CHUNK]))
        out.update((r.id, r.iri) for r in conn.execute(q))
    return out


def task_states(conn: Connection, mission_id: str) -> dict[str, TaskState]:
    """Action IRI → current state, for every action of the mission (empty for an unknown id)."""
    ts = t.task_states
    rows = conn.execute(select(ts.c.action_iri, ts.c.state).where(ts.c.mission_id == mission_id))
    return {r.action_iri: TaskState(r.state) for r in rows}


def state_log(conn: Connection, table: Table, mission_id: str) -> list[StateChange]:
    """Every entry of a state-change log (``task_state_log`` or ``mission_state_log``) of the
    mission, in the order recorded (fields the log does not have stay None)."""
    fields = [f.name for f in dataclasses.fields(StateChange)]
    q = select(*(table.c[f].label(f) for f in fields if f in table.c))
    q = q.where(table.c.mission_id == mission_id).order_by(table.c.id)
    return _records(conn, q, StateChange)


def _task(row: Mapping[str, Any]) -> Task:
    return Task(
        mission_id=row["mission_id"],
        task=row["action_iri"],
        type=row["task_type"],
        level="high" if row["level"] == "high" else "low",
        seq=row["seq"],
        params=json.loads(row["params"]),
    )


def dispatches(conn: Connection, mission_id: str) -> list[DispatchRecord]:
    """Every task sent in the mission, in the order sent."""
    d = t.dispatches
    rows = _rows(conn, select(d).where(d.c.mission_id == mission_id).order_by(d.c.id))
    return [DispatchRecord(r["mission_id"], r["vehicle_iri"], _task(r), r["time"]) for r in rows]


def status_reports(conn: Connection, mission_id: str) -> list[StatusRecord]:
    """Every task status report of the mission (accepted or not), in the order received."""
    s = t.status_reports
    q = select(*_columns(s, TaskStatusReport, mission="mission_id"), s.c.accepted, s.c.note)
    out = []
    for r in _rows(conn, q.where(s.c.mission_id == mission_id).order_by(s.c.id)):
        accepted, note = bool(r.pop("accepted")), r.pop("note")
        out.append(StatusRecord(TaskStatusReport(**{**r, "status": TaskStatus(r["status"])}), accepted, note))
    return out


def last_vector_times(conn: Connection, codenames: Iterable[str]) -> dict[str, datetime]:
    """codename → time of its latest stored state vector (one indexed lookup each)."""
    sv = t.state_vectors
    out: dict[str, datetime] = {}
    for codename in codenames:
        last = conn.execute(select(func.max(sv.c.time)).where(sv.c.vehicle == codename)).scalar()
        if last is not None:
            out[codename] = t.UtcDateTime().process_result_value(last, conn.dialect) or last
    return out


def state_vectors(
    conn: Connection, *, vehicle: str | None, mission_id: str | None, limit: int | None
) -> list[StateVector]:
    """Stored state vectors (of one vehicle and/or mission), by time then arrival."""
    sv = t.state_vectors
    q = select(*_columns(sv, StateVector)).order_by(sv.c.time, sv.c.id)
    if vehicle is not None:
        q = q.where(sv.c.vehicle == vehicle)
    if mission_id is not None:
        q = q.where(sv.c.mission_id == mission_id)
    if limit is not None:
        q = q.limit(limit)
    return _records(conn, q, StateVector)


def events(conn: Connection, mission_id: str | None) -> list[EventRecord]:
    """Vehicle event reports (of one mission when given), in the order received."""
    e = t.events
    q = select(*_columns(e, EventReport), e.c.mission_id).order_by(e.c.id)
    if mission_id is not None:
        q = q.where(e.c.mission_id == mission_id)
    out = []
    for r in _rows(conn, q):
        mission = r.pop("mission_id")
        out.append(EventRecord(EventReport(**r), mission))
    return out


def plan_changes(conn: Connection, mission_id: str) -> list[PlanChangeRecord]:
    """The plan changes of a mission, in the order applied (empty for an unknown id)."""
    pc = t.plan_changes
    q = select(*_columns(pc, PlanChangeRecord)).where(pc.c.mission_id == mission_id).order_by(pc.c.number)
    return _records(conn, q, PlanChangeRecord, detail=json.loads)


def notifications(conn: Connection, mission_id: str | None) -> list[Notification]:
    """Notifications sent to the operator (about one mission when given), in the order sent."""
    n = t.notifications
    q = select(*_columns(n, Notification, mission="mission_id")).order_by(n.c.id)
    if mission_id is not None:
        q = q.where(n.c.mission_id == mission_id)
    return _records(conn, q, Notification, detail=json.loads)


def timings(conn: Connection, mission_id: str) -> list[TimingRecord]:
    """Activity timings recorded for the mission, in the order recorded."""
    tm = t.timings
    q = select(*_columns(tm, TimingRecord)).where(tm.c.mission_id == mission_id).order_by(tm.c.id)
    return _records(conn, q, TimingRecord)


def count(conn: Connection, table: str) -> int:
    """Number of rows in one history table (HistoryError for an unknown table name)."""
    if table not in t.TABLES:
        raise HistoryError(f"no history table {table!r}; tables: {', '.join(sorted(t.TABLES))}")
    return int(conn.execute(select(func.count()).select_from(t.TABLES[table])).scalar_one())


# --- the graph journal (used by the graph writer) ---
def journal_after(conn: Connection, seq: int, limit: int) -> list[JournalEntry]:
    """Up to ``limit`` journal entries with sequence numbers above ``seq``, in order."""
    j = t.graph_journal
    q = select(*_columns(j, JournalEntry)).where(j.c.seq > seq).order_by(j.c.seq).limit(limit)
    # The writer's hot read (a batch of thousands): the columns are the record's fields in order.
    loads = journal.loads
    return [JournalEntry(n, kind, mission, loads(payload)) for n, kind, mission, payload in conn.execute(q)]


def journal_head(conn: Connection) -> int:
    """The highest journal sequence number (0 when the journal is empty)."""
    return int(conn.execute(select(func.max(t.graph_journal.c.seq))).scalar() or 0)


def journal_backlog(conn: Connection, seq: int) -> int:
    """How many journal entries lie above ``seq``."""
    j = t.graph_journal
    return int(conn.execute(select(func.count()).select_from(j).where(j.c.seq > seq)).scalar_one())


def watermark(conn: Connection, name: str) -> int:
    """Writer ``name``'s persisted watermark (0 when it has never written)."""
    ws = t.writer_state
    return int(conn.execute(select(ws.c.watermark).where(ws.c.name == name)).scalar() or 0)
