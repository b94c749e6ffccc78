"""The history's writes: input checks, and :class:`HistoryBatch`, the writes of one transaction.

Append-only rows (reports, state vectors, logs, dispatches, notifications, timings, the graph
journal) are not inserted one statement at a time: a batch collects them per table and, just before
its commit, sends each table's rows as **one executemany of a statement prepared once per history**
(:mod:`~mtrr_kg.store.history.prepared`). A task status report is then one statement per table it
touches, whatever else the batch holds, and a batch of state vectors two inserts (vectors, journal).
Rows that the batch itself must read back (missions, actions, task states, plan changes, watermarks)
are written at once, as before. Duplicate checks see the rows a batch has collected but not yet sent.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from datetime import UTC, datetime
from functools import lru_cache
from typing import Any

from sqlalchemy import Connection, Table, bindparam, select, update

from mtrr_kg.errors import HistoryError, HistoryRefused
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
from mtrr_kg.store.history.prepared import PreparedInserts

__all__ = ["IN_CHUNK", "JOURNAL_LOCK", "HistoryBatch"]

#: The writer_state row whose update serializes journaling transactions on server databases.
JOURNAL_LOCK = "~journal"
IN_CHUNK = 400  # bound parameters per IN (...) list, well under every engine's limit


# --- input checks (the same on every back end, before anything reaches the driver) ----------------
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


_REPORT_TABLES = {table.name: table for table in (t.status_reports, t.state_vectors, t.events)}


#: Placeholders of the drivers' paramstyles (SQLite qmark; psycopg and PyMySQL format/pyformat).
_PLACEHOLDER = {"qmark": "?", "format": "%s", "pyformat": "%s"}


@lru_cache(maxsize=512)
def _known_sql(table_name: str, sizes: tuple[int, ...], placeholder: str, quote: Callable[[str], str]) -> str:
    """Which (vehicle, msg_id) pairs a report table holds, for one group of ``sizes[i]`` msg ids per
    vehicle: an OR of per-vehicle ``vehicle = ? AND msg_id IN (…)`` (each served by the (vehicle,
    msg_id) index), as driver SQL with positional parameters (vehicle, then its ids, per group).

    Text, not an expression with expanding parameters: SQLAlchemy renders those anew on every
    execution (one literal per msg id), which cost the intake more than the query itself. Only
    placeholders and schema names go into it; every value is bound."""
    table = quote(table_name)
    vehicle, msg_id = quote("vehicle"), quote("msg_id")
    groups = [f"({vehicle} = {placeholder} AND {msg_id} IN ({', '.join([placeholder] * n)}))" for n in sizes]
    return f"SELECT {vehicle}, {msg_id} FROM {table} WHERE " + " OR ".join(groups)


_SET_TASK_STATE = (
    update(t.task_states)
    .where(t.task_states.c.mission_id == bindparam("m"), t.task_states.c.action_iri == bindparam("a"))
    .values(state=bindparam("s"), updated=bindparam("u"))
)


class HistoryBatch:
    """Writes inside one transaction (see :meth:`History.batch`); the same methods as :class:`History`.

    Journal entries written here become visible to the graph writer only when the batch commits.
    """

    def __init__(self, conn: Connection, dialect: str, inserts: PreparedInserts) -> None:
        self._c = conn
        self._dialect = dialect
        self._inserts = inserts
        #: Rows collected per table (first use first), sent by :meth:`flush`.
        self._pending: dict[str, tuple[Table, list[dict[str, Any]]]] = {}
        #: (vehicle, msg_id) of the collected report rows, per table, for the duplicate checks.
        self._pending_keys: dict[str, set[tuple[str, str]]] = {}
        self._journal_locked = False
        self.journaled = 0  #: journal entries appended in this batch

    @property
    def connection(self) -> Connection:
        """The batch's connection, for a module that keeps its own table (mtrr_kg/audit.py); the
        rows collected so far are sent first, so that what it reads includes them."""
        self.flush()
        return self._c

    # --- collected rows ---
    def _defer(self, table: Table, rows: list[dict[str, Any]]) -> None:
        if not rows:
            return
        entry = self._pending.get(table.name)
        if entry is None:
            self._pending[table.name] = (table, list(rows))
        else:
            entry[1].extend(rows)
        if table.name in _REPORT_TABLES:
            self._pending_keys.setdefault(table.name, set()).update((r["vehicle"], r["msg_id"]) for r in rows)

    def flush(self) -> None:
        """Send the collected rows: one prepared executemany per table, in the order the tables were
        first written, the graph journal last (its rows in the order appended, so sequence numbers
        follow them). :meth:`History.batch` calls it before committing."""
        pending, self._pending = self._pending, {}
        self._pending_keys.clear()
        journal_rows = pending.pop(t.graph_journal.name, None)
        for table, rows in pending.values():
            self._inserts.execute(self._c, table, rows)
        if journal_rows is not None:
            self._send_journal(journal_rows[1])

    def _send_journal(self, rows: list[dict[str, Any]]) -> None:
        if self._dialect != "sqlite" and not self._journal_locked:
            # Serialize journaling transactions so sequence numbers commit in order (see r0002): on
            # SQLite the write transaction (BEGIN IMMEDIATE) is exclusive already. Taken last, after
            # every other row (and the foreign-key locks those take on their mission), so that the lock
            # is held only for the journal insert and the commit, and never waited for while holding
            # a row another journaling transaction needs (MariaDB's parent-row locks would deadlock).
            self._c.execute(
                update(t.writer_state)
                .where(t.writer_state.c.name == JOURNAL_LOCK)
                .values(watermark=t.writer_state.c.watermark + 1)
            )
            self._journal_locked = True
        self._inserts.execute(self._c, t.graph_journal, rows)

    # --- the journal ---
    def _journal(self, kind: str, mission_id: str | None, payloads: Sequence[list[Any]]) -> None:
        if payloads:
            self._journal_rows(
                [{"kind": kind, "mission_id": mission_id, "payload": journal.dumps(p)} for p in payloads]
            )

    def _journal_rows(self, rows: list[dict[str, Any]]) -> None:
        self._defer(t.graph_journal, rows)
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
        self._defer(
            t.mission_state_log, [{"mission_id": mid, "state": state.value, "reason": None, "time": time}]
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
        self._defer(t.task_state_log, [{**r, "time": time} for r in rows])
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
        self._defer(
            t.mission_state_log,
            [{"mission_id": mission_id, "state": state.value, "reason": reason, "time": time}],
        )
        self._journal(journal.MISSION, mission_id, [[mission_iri, state.value, time.isoformat(), reason]])

    def set_task_state(self, mission_id: str, action_iri: str, state: TaskState, time: datetime) -> None:
        """Set the current state of one action of a recorded mission (and log the change).

        HistoryError when the mission has no such action.
        """
        time = _utc(time, "task state time")
        state = TaskState(state)
        done = self._c.execute(
            _SET_TASK_STATE, {"m": mission_id, "a": action_iri, "s": state.value, "u": time}
        )
        if done.rowcount == 0:
            raise HistoryError(f"mission {mission_id!r} has no action {action_iri!r} in the history")
        self._defer(
            t.task_state_log,
            [{"mission_id": mission_id, "action_iri": action_iri, "state": state.value, "time": time}],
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
        row = {
            "mission_id": mission_id,
            "vehicle_iri": vehicle_iri,
            "action_iri": task.task,
            "task_type": _bounded(task.type, t.NAME_LEN, "task type"),
            "level": task.level,
            "seq": task.seq,
            "params": _json(task.params, f"dispatch of {task.task}: params"),
            "time": time,
        }
        self._defer(t.dispatches, [row])
        self._journal(
            journal.DISPATCH,
            mission_id,
            [[vehicle_iri, task.task, task.type, task.level, task.seq, time.isoformat()]],
        )

    # --- reports ---
    def _known(self, table: Table, pairs: Iterable[tuple[str, str]]) -> set[tuple[str, str]]:
        """Which (vehicle, msg_id) pairs ``table`` already holds, or this batch has collected for it."""
        by_vehicle: dict[str, list[str]] = {}
        for vehicle, msg_id in pairs:
            by_vehicle.setdefault(vehicle, []).append(msg_id)
        pending = self._pending_keys.get(table.name, set())
        found = {(v, m) for v, ids in by_vehicle.items() for m in ids if (v, m) in pending}
        # One statement for many vehicles: a batch from a large fleet spans hundreds of vehicles, and
        # a statement per vehicle was most of the intake's time. At most IN_CHUNK parameters each.
        chunk: dict[str, list[str]] = {}
        size = 0
        for vehicle, ids in by_vehicle.items():
            for i in range(0, len(ids), IN_CHUNK):
                part = ids[i : i + IN_CHUNK]
                if size + len(part) + 1 > IN_CHUNK and chunk:
                    found |= self._known_in(table, chunk)
                    chunk, size = {}, 0
                chunk.setdefault(vehicle, []).extend(part)
                size += len(part) + 1
        if chunk:
            found |= self._known_in(table, chunk)
        return found

    def _known_in(self, table: Table, chunk: dict[str, list[str]]) -> set[tuple[str, str]]:
        dialect = self._c.dialect
        params: list[str] = []
        for vehicle, ids in chunk.items():
            params.append(vehicle)
            params.extend(ids)
        sizes = tuple(len(ids) for ids in chunk.values())
        mark = _PLACEHOLDER[dialect.paramstyle]
        sql = _known_sql(table.name, sizes, mark, dialect.identifier_preparer.quote)
        rows = self._c.exec_driver_sql(sql, tuple(params))
        return {(r[0], r[1]) for r in rows}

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
        row = {
            "vehicle": report.vehicle,
            "msg_id": report.msg_id,
            "mission_id": report.mission,
            "task": report.task,
            "status": status.value,
            "progress": report.progress,
            "time": time,
            "accepted": bool(accepted),
            "note": note,
        }
        self._defer(t.status_reports, [row])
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
        self._defer(t.state_vectors, rows)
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
        row = {
            "vehicle": report.vehicle,
            "msg_id": report.msg_id,
            "mission_id": mission_id,
            "time": time,
            "type": report.type,
            "severity": report.severity,
            "description": report.description,
        }
        self._defer(t.events, [row])
        self._journal(journal.EVENT, mission_id, [journal.event_payload(report, _vehicle_iri(vehicle_iri))])
        return True

    def append_notification(self, n: Notification) -> None:
        """Store a notification sent to the operator (history only; not journaled for the graph)."""
        row = {
            "time": _utc(n.time, "notification time"),
            "mission_id": n.mission,
            "vehicle": n.vehicle,
            "kind": _bounded(n.kind, t.NAME_LEN, "notification kind"),
            "detail": _json(n.detail, f"notification {n.kind!r}: detail"),
        }
        self._defer(t.notifications, [row])

    def record_timing(
        self, mission_id: str | None, activity: str, sub: str, ms: float, time: datetime, count: int = 1
    ) -> None:
        """Store how long step ``sub`` of ``activity`` took (ms), e.g. ("start", "validate", 12.5).

        ``count`` > 1 records an aggregate: ``ms`` is the total over that many occurrences.
        """
        if count < 1:
            raise HistoryError(f"timing {activity}/{sub}: count must be at least 1, got {count}")
        row = {
            "mission_id": mission_id,
            "activity": _bounded(activity, t.NAME_LEN, "timing activity"),
            "sub": _bounded(sub, t.NAME_LEN, "timing step"),
            "ms": float(ms),
            "count": int(count),
            "time": _utc(time, "timing time"),
        }
        self._defer(t.timings, [row])

    def set_watermark(self, name: str, seq: int, time: datetime | None = None) -> None:
        """Persist writer ``name``'s watermark (the last journal seq the graph holds)."""
        now = time or datetime.now(UTC)
        done = self._c.execute(
            update(t.writer_state).where(t.writer_state.c.name == name).values(watermark=seq, updated=now)
        )
        if done.rowcount == 0:
            self._c.execute(t.writer_state.insert().values(name=name, watermark=seq, updated=now))
