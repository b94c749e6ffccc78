"""The relational history on SQLite (always) and on real PostgreSQL and MariaDB servers (by URL).

PostgreSQL and MariaDB run when ``MTRR_TEST_POSTGRES_URL`` / ``MTRR_TEST_MYSQL_URL`` are set; each
test creates its own database with a random name on that server and drops it afterwards.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import pytest
import sqlalchemy as sa
from alembic import command

from mtrr_kg.errors import ConfigError, HistoryError, StoreUnavailable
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
from mtrr_kg.store.history import History, alembic_config
from tests.conftest import free_port, unavailable

T0 = datetime(2026, 5, 4, 10, 30, 15, 123456, tzinfo=UTC)
EX = "https://example.org/"
AUV = Vehicle(EX + "auv1", "AUV1", "AUV")
USV = Vehicle(EX + "usv1", "USV1", "USV")
VEHICLES = {AUV.iri: AUV, USV.iri: USV}


def mission(mission_id: str = "m1") -> Mission:
    actions = (
        Action(EX + f"{mission_id}/a1", "low", "GOTO_WAYPOINT", AUV.iri, 1),
        Action(EX + f"{mission_id}/a2", "low", "SURVEY", AUV.iri, 2, parent=EX + f"{mission_id}/h1"),
        Action(EX + f"{mission_id}/b1", "high", "TRANSIT", USV.iri, 1),
    )
    return Mission(EX + mission_id, mission_id, EX + f"{mission_id}/plan", (AUV.iri, USV.iri), actions)


def vector(n: int, vehicle: str = "AUV1", **kw: object) -> StateVector:
    base: dict[str, object] = {
        "vehicle": vehicle,
        "time": T0 + timedelta(seconds=n, microseconds=7),
        "lat": 59.1 + n * 1e-6,
        "lon": 10.2,
        "depth": 12.5,
        "altitude": 3.25,
        "speed": 1.5,
        "heading": 270.0,
        "msg_id": f"sv-{n}",
    }
    base.update(kw)
    return StateVector(**base)  # type: ignore[arg-type]


# --- databases -------------------------------------------------------------------------------------
def _server_database(env: str, request: pytest.FixtureRequest) -> Iterator[str]:
    admin_url = os.environ.get(env)
    if not admin_url:
        unavailable(f"{env} is not set")
    name = "mtrr_test_" + uuid.uuid4().hex[:12]
    admin = sa.create_engine(admin_url, isolation_level="AUTOCOMMIT")
    mysql = admin.dialect.name in ("mysql", "mariadb")
    try:
        with admin.connect() as conn:
            # The name is ours (hex), never user input; DDL cannot take it as a parameter.
            conn.exec_driver_sql(f"CREATE DATABASE {name}" + (" CHARACTER SET utf8mb4" if mysql else ""))
    except sa.exc.OperationalError as exc:
        admin.dispose()
        unavailable(f"{env} server cannot be reached: {exc.orig}")
    url = sa.engine.make_url(admin_url).set(database=name).render_as_string(hide_password=False)
    try:
        yield url
    finally:
        with admin.connect() as conn:
            conn.exec_driver_sql(f"DROP DATABASE {name}" + ("" if mysql else " WITH (FORCE)"))
        admin.dispose()


@pytest.fixture(params=["sqlite", "postgresql", "mysql"])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A fresh, empty database URL on each back end."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'history.sqlite'}"
    elif request.param == "postgresql":
        yield from _server_database("MTRR_TEST_POSTGRES_URL", request)
    else:
        yield from _server_database("MTRR_TEST_MYSQL_URL", request)


@pytest.fixture
def history(db_url: str) -> Iterator[History]:
    h = History(db_url)
    yield h
    h.close()


def started(history: History, mission_id: str = "m1") -> Mission:
    m = mission(mission_id)
    history.record_mission(
        m, VEHICLES, mode="task", plan_text="@prefix : <x:> . :a :b 'ü' .", state=MissionState.ACTIVE, time=T0
    )
    return m


# --- missions and tasks ----------------------------------------------------------------------------
def test_mission_round_trips_with_vehicles_and_microsecond_utc_times(history: History) -> None:
    m = started(history)
    rec = history.mission("m1")
    assert rec is not None
    assert (rec.id, rec.mission_id, rec.iri, rec.plan_iri, rec.mode) == (
        "m1",
        "m1",
        m.iri,
        m.plan_iri,
        "task",
    )
    assert rec.state is MissionState.ACTIVE
    assert rec.plan_text.endswith("'ü' .")
    assert dict(rec.vehicles) == {AUV.iri: "AUV1", USV.iri: "USV1"}
    assert rec.created == T0 and rec.created.tzinfo is not None and rec.created.utcoffset() == timedelta(0)
    assert history.mission("nope") is None
    assert history.task_states("m1") == {a.iri: TaskState.PENDING for a in m.actions}


def test_times_in_other_zones_are_stored_as_the_same_instant(history: History) -> None:
    started(history)
    later = datetime(2026, 5, 4, 14, 0, 0, 999999, tzinfo=timezone(timedelta(hours=2)))
    history.set_mission_state("m1", MissionState.PAUSED, later, "operator")
    rec = history.mission("m1")
    assert rec is not None and rec.updated == later and rec.updated.tzinfo == UTC


def test_recording_a_mission_twice_is_refused_and_changes_nothing(history: History) -> None:
    started(history)
    before = {t: history.count(t) for t in ("missions", "actions", "task_states", "graph_journal")}
    with pytest.raises(HistoryError, match="already recorded"):
        started(history)
    assert {t: history.count(t) for t in before} == before


def test_mission_states_are_set_logged_and_filtered(history: History) -> None:
    started(history, "m1")
    started(history, "m2")
    history.set_mission_state("m1", MissionState.ABORTED, T0 + timedelta(seconds=5), "operator abort")
    assert [r.id for r in history.missions([MissionState.ACTIVE, MissionState.PAUSED])] == ["m2"]
    assert [r.id for r in history.missions()] == ["m1", "m2"]
    assert history.missions([]) == []
    rec = history.mission("m1")
    assert rec is not None and rec.state is MissionState.ABORTED and rec.reason == "operator abort"
    assert [(c.state, c.reason) for c in history.mission_state_log("m1")] == [
        ("ACTIVE", None),
        ("ABORTED", "operator abort"),
    ]
    with pytest.raises(HistoryError, match="no mission 'zz'"):
        history.set_mission_state("zz", MissionState.ABORTED, T0)


def test_task_states_change_and_unknown_actions_are_refused(history: History) -> None:
    m = started(history)
    a1 = m.actions[0].iri
    history.set_task_state("m1", a1, TaskState.DISPATCHED, T0)
    history.set_task_state("m1", a1, TaskState.DISPATCHED, T0)  # same value again: still fine
    history.set_task_state("m1", a1, TaskState.RUNNING, T0 + timedelta(seconds=1))
    assert history.task_states("m1")[a1] is TaskState.RUNNING
    assert [c.state for c in history.task_state_log("m1") if c.action_iri == a1] == [
        "PENDING",
        "DISPATCHED",
        "DISPATCHED",
        "RUNNING",
    ]
    with pytest.raises(HistoryError, match="no action"):
        history.set_task_state("m1", EX + "other", TaskState.RUNNING, T0)


def test_dispatches_round_trip_their_task(history: History) -> None:
    m = started(history)
    task = Task("m1", m.actions[0].iri, "GOTO_WAYPOINT", "low", 1, {"target": "POINT(1 2)", "speed": 1.5})
    history.record_dispatch("m1", AUV.iri, task, T0)
    [d] = history.dispatches("m1")
    assert (d.vehicle_iri, d.task, d.time) == (AUV.iri, task, T0)
    with pytest.raises(HistoryError, match="not an absolute IRI"):
        history.record_dispatch("m1", AUV.iri, Task("m1", "not an iri", "X", "low", 2), T0)
    assert len(history.dispatches("m1")) == 1


# --- reports ---------------------------------------------------------------------------------------
def test_a_repeated_status_msg_id_is_detected_and_changes_nothing(history: History) -> None:
    m = started(history)
    r = TaskStatusReport("AUV1", "m1", m.actions[0].iri, TaskStatus.RUNNING, T0, "st-1", progress=40.0)
    assert history.append_status(r, accepted=True) is True
    journal = history.count("graph_journal")
    assert history.append_status(r, accepted=True) is False
    assert history.append_status(r, accepted=False, note="again") is False
    assert history.count("status_reports") == 1 and history.count("graph_journal") == journal
    refused = TaskStatusReport("AUV1", "m1", "bogus task", TaskStatus.COMPLETED, T0, "st-2")
    assert history.append_status(refused, accepted=False, note="unknown task") is True
    recs = history.status_reports("m1")
    assert [(s.report, s.accepted, s.note) for s in recs] == [
        (r, True, None),
        (refused, False, "unknown task"),
    ]
    assert history.count("graph_journal") == journal  # refused reports are not for the graph


def test_state_vectors_skip_repeats_within_and_across_calls(history: History) -> None:
    started(history)
    first = [(vector(1), "m1"), (vector(2), "m1"), (vector(1), "m1"), (vector(1, vehicle="USV1"), None)]
    assert history.append_state_vectors(first) == 3
    again = [(vector(2), "m1"), (vector(3, battery=80.5, salinity=35.1, temperature=4.25), "m1")]
    assert history.append_state_vectors(again) == 1
    assert history.append_state_vectors([]) == 0
    assert history.count("state_vectors") == 4
    stored = history.state_vectors(vehicle="AUV1")
    assert stored == [vector(1), vector(2), vector(3, battery=80.5, salinity=35.1, temperature=4.25)]
    assert history.state_vectors(mission_id="m1", limit=1) == [vector(1)]
    assert [v.vehicle for v in history.state_vectors()] == ["AUV1", "USV1", "AUV1", "AUV1"]


def test_many_state_vectors_in_one_call(history: History) -> None:
    items = [(vector(n, vehicle=f"V{n % 4}", msg_id=f"x{n}"), None) for n in range(1500)]
    assert history.append_state_vectors(items) == 1500
    assert history.append_state_vectors(items[:800]) == 0
    assert history.count("state_vectors") == 1500


def test_repeats_are_found_across_a_large_fleet_in_one_batch(history: History) -> None:
    # 700 vehicles x 2 vectors: the repeat check spans many vehicles and several statements.
    items = [(vector(n, vehicle=f"V{n % 700}", msg_id=f"m{n // 700}"), None) for n in range(1400)]
    assert history.append_state_vectors(items[:1000]) == 1000
    mixed = [*items[900:], (vector(9999, vehicle="NEW", msg_id="m0"), None)]
    assert history.append_state_vectors(mixed) == 401  # 400 of the 500 are new, and NEW
    assert history.count("state_vectors") == 1401


def test_events_notifications_and_timings(history: History) -> None:
    started(history)
    e = EventReport("AUV1", T0, "LOW_BATTERY", "warning", 'battery "low"\nreturn', "ev-1")
    assert history.append_event(e, "m1") is True
    assert history.append_event(e, "m1") is False
    outside = EventReport("USV1", T0, "LEAK", "critical", "", "ev-1")  # same msg_id, other vehicle
    assert history.append_event(outside, None) is True
    assert [(x.report, x.mission_id) for x in history.events("m1")] == [(e, "m1")]
    assert len(history.events()) == 2
    n = Notification(T0, "m1", "AUV1", "task_failed", {"task": EX + "a1", "n": [1, 2]})
    history.append_notification(n)
    history.append_notification(Notification(T0, None, None, "hello"))
    assert history.notifications("m1") == [n]
    assert len(history.notifications()) == 2
    history.record_timing("m1", "start", "validate", 12.5, T0)
    history.record_timing("m1", "task_report", "history", 40.0, T0, count=8)
    [a, b] = history.timings("m1")
    assert (a.activity, a.sub, a.ms, a.count, a.time) == ("start", "validate", 12.5, 1, T0)
    assert (b.sub, b.ms, b.count) == ("history", 40.0, 8)
    with pytest.raises(HistoryError, match="severity"):
        history.append_event(EventReport("AUV1", T0, "X", "fatal", "", "ev-9"), None)  # type: ignore[arg-type]
    with pytest.raises(HistoryError, match="JSON"):
        history.append_notification(Notification(T0, None, None, "bad", {"x": object()}))


# --- transactions and refusals ---------------------------------------------------------------------
def test_a_failed_batch_writes_nothing(history: History) -> None:
    with pytest.raises(RuntimeError, match="boom"), history.batch() as b:
        b.record_mission(mission(), VEHICLES, mode="full", plan_text="", state=MissionState.ACTIVE, time=T0)
        b.append_state_vectors([(vector(1), "m1")])
        raise RuntimeError("boom")
    assert history.mission("m1") is None
    assert history.count("state_vectors") == 0 and history.count("graph_journal") == 0
    # and a batch that is refused half-way by the history itself
    with pytest.raises(HistoryError), history.batch() as b:
        b.append_state_vectors([(vector(1), None)])
        b.set_task_state("m1", EX + "nope", TaskState.RUNNING, T0)
    assert history.count("state_vectors") == 0


def test_invalid_input_is_refused_with_a_clear_error(history: History) -> None:
    naive = datetime(2026, 1, 1, 12, 0)
    with pytest.raises(HistoryError, match="timezone-aware"):
        history.append_state_vectors([(vector(1, time=naive), None)])
    with pytest.raises(HistoryError, match="at most 255"):
        history.append_state_vectors([(vector(1, msg_id="x" * 300), None)])
    with pytest.raises(HistoryError, match="mode"):
        history.record_mission(
            mission(), VEHICLES, mode="all", plan_text="", state=MissionState.ACTIVE, time=T0
        )
    with pytest.raises(HistoryError, match="no vehicle record"):
        history.record_mission(mission(), {}, mode="task", plan_text="", state=MissionState.ACTIVE, time=T0)
    bad_iri = Mission("urn x", "m9", EX + "p", (), ())
    with pytest.raises(HistoryError, match="not an absolute IRI"):
        history.record_mission(bad_iri, {}, mode="task", plan_text="", state=MissionState.ACTIVE, time=T0)
    with pytest.raises(HistoryError, match="no history table"):
        history.count("sqlite_master")
    assert history.count("state_vectors") == 0 and history.count("missions") == 0


# --- the journal -----------------------------------------------------------------------------------
def test_everything_for_the_graph_is_journaled_in_order(history: History) -> None:
    m = started(history)
    history.record_dispatch("m1", AUV.iri, Task("m1", m.actions[0].iri, "GOTO_WAYPOINT", "low", 1), T0)
    history.append_state_vectors([(vector(1), "m1"), (vector(2), None)])
    history.append_event(EventReport("AUV1", T0, "LEAK", "critical", "", "e1"), "m1")
    history.set_mission_state("m1", MissionState.COMPLETED, T0)
    entries = history.journal_after(0, 100)
    assert [e.kind for e in entries] == [
        "mission",
        "task",
        "task",
        "task",
        "dispatch",
        "sv",
        "sv",
        "event",
        "mission",
    ]
    assert [e.seq for e in entries] == sorted(e.seq for e in entries)
    assert entries[6].mission_id is None and entries[5].mission_id == "m1"
    assert history.journal_head() == entries[-1].seq
    assert history.journal_after(entries[4].seq, 2) == entries[5:7]
    assert history.journal_backlog(entries[4].seq) == 4
    seen: list[int] = []
    history.add_journal_listener(seen.append)
    history.append_state_vectors([(vector(3), None), (vector(4), None)])
    history.append_notification(Notification(T0, None, None, "x"))  # not journaled: no call
    assert seen == [2]


def test_write_seconds_counts_the_time_in_write_transactions_committed_or_not(history: History) -> None:
    before = history.write_seconds
    with history.batch():
        time.sleep(0.05)
    after_commit = history.write_seconds
    assert after_commit - before >= 0.05
    with pytest.raises(RuntimeError), history.batch():
        time.sleep(0.05)
        raise RuntimeError("rolled back")
    after_rollback = history.write_seconds
    assert after_rollback - after_commit >= 0.05
    history.journal_head()  # reads are not counted
    assert history.write_seconds == after_rollback


def test_write_seconds_grows_by_at_most_the_time_elapsed_when_writes_overlap(history: History) -> None:
    """Two threads writing at once (the serve loop and the hand-over's commit) count once: the
    counter is the time at least one write was open, so its rate is a duty cycle of 0 to 1."""
    inside = threading.Barrier(2)

    def write() -> None:
        with history.batch():
            with contextlib.suppress(threading.BrokenBarrierError):
                inside.wait(timeout=0.5)  # both open at once where the database allows it
            time.sleep(0.2)

    before, started = history.write_seconds, time.perf_counter()
    threads = [threading.Thread(target=write) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    elapsed = time.perf_counter() - started
    grown = history.write_seconds - before
    assert 0.2 <= grown <= elapsed + 0.01


def test_watermarks_persist(history: History, db_url: str) -> None:
    assert history.watermark("graph") == 0
    history.set_watermark("graph", 41)
    history.set_watermark("graph", 42)
    with History(db_url) as again:
        assert again.watermark("graph") == 42
        with pytest.raises(HistoryError, match="reserved"):
            again.set_watermark("~journal", 1)


# --- URLs, servers, schema -------------------------------------------------------------------------
def test_bad_urls_raise_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not a database URL"):
        History("not a url")
    with pytest.raises(ConfigError, match="unsupported database"):
        History("oracle://scott@localhost/x")


def test_an_unreachable_server_raises_store_unavailable() -> None:
    port = free_port()
    with pytest.raises(StoreUnavailable, match="cannot be reached") as info:
        History(f"postgresql+psycopg://nobody:secret@127.0.0.1:{port}/x")
    assert "secret" not in str(info.value)


def test_sqlite_runs_in_wal_with_full_sync(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'sub' / 'h.sqlite'}"  # the folder is created
    with History(url) as h, h._engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL


def test_an_older_schema_is_upgraded_to_head_and_reopening_is_idempotent(db_url: str) -> None:
    # Build the database at the first revision, as an older mtrr-kg left it, with a mission in it.
    cfg = alembic_config()
    engine = sa.create_engine(db_url)
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "0001")
        conn.execute(
            sa.text(
                "INSERT INTO missions (id, iri, plan_iri, mode, state, plan_text, created, updated) "
                "VALUES (:id, :iri, :plan, 'task', 'ACTIVE', '', :t, :t)"
            ),
            {"id": "old", "iri": EX + "old", "plan": EX + "old/plan", "t": T0.replace(tzinfo=None)},
        )
    with engine.connect() as conn:
        assert conn.execute(sa.text("SELECT version_num FROM alembic_version")).scalars().all() == ["0001"]
        assert "graph_journal" not in sa.inspect(conn).get_table_names()
    with History(db_url) as h:
        assert h.revision() == "0005"
        rec = h.mission("old")
        assert rec is not None and rec.created == T0
        h.set_mission_state("old", MissionState.COMPLETED, T0)
        assert [e.kind for e in h.journal_after(0, 10)] == ["mission"]
    with History(db_url) as h:
        assert h.revision() == "0005" and h.count("graph_journal") == 1
    with engine.connect() as conn:
        assert conn.execute(sa.text("SELECT version_num FROM alembic_version")).scalars().all() == ["0005"]
    engine.dispose()


def test_last_vector_times_per_vehicle(history: History) -> None:
    history.append_state_vectors([(vector(n), None) for n in (3, 1, 2)])
    history.append_state_vectors([(vector(5, vehicle="AUV2"), "m")])
    last = history.last_vector_times(["AUV1", "AUV2", "NEVER"])
    assert last == {
        "AUV1": T0 + timedelta(seconds=3, microseconds=7),
        "AUV2": T0 + timedelta(seconds=5, microseconds=7),
    }
    assert all(t.tzinfo is not None for t in last.values())


# --- batch writes: one prepared executemany per table ----------------------------------------------
def _statements(history: History) -> list[str]:
    seen: list[str] = []
    sa.event.listen(history._engine, "before_cursor_execute", lambda c, cur, sql, *a: seen.append(sql))
    return seen


def test_a_task_report_batch_inserts_each_table_once(history: History) -> None:
    m = started(history)
    seen = _statements(history)
    report = TaskStatusReport("AUV1", "m1", m.actions[0].iri, TaskStatus.COMPLETED, T0, "st-1")
    with history.batch() as b:
        assert b.append_status(report, accepted=True, vehicle_iri=AUV.iri)
        for action in m.actions[:2]:
            b.set_task_state("m1", action.iri, TaskState.COMPLETED, T0)
        b.record_timing("m1", "report", "store", 1.5, T0)
    inserts = [s.split("(")[0].split()[-1] for s in seen if s.lstrip().upper().startswith("INSERT")]
    assert sorted(inserts) == ["graph_journal", "status_reports", "task_state_log", "timings"]
    # Everything arrived, and the journal in the order appended.
    assert history.task_states("m1")[m.actions[1].iri] is TaskState.COMPLETED
    assert [c.action_iri for c in history.task_state_log("m1")][-2:] == [a.iri for a in m.actions[:2]]
    kinds = [e.kind for e in history.journal_after(0, 100)]
    assert kinds[-3:] == ["status", "task", "task"]
    assert history.timings("m1")[0].ms == 1.5


def test_a_repeat_within_one_batch_is_seen_before_it_is_sent(history: History) -> None:
    m = started(history)
    report = TaskStatusReport("AUV1", "m1", m.actions[0].iri, TaskStatus.RUNNING, T0, "st-1")
    event = EventReport("AUV1", T0, "leak", "warning", "small", "ev-1")
    with history.batch() as b:
        assert b.append_status(report, accepted=True)
        assert not b.append_status(report, accepted=True)
        assert b.append_event(event, "m1")
        assert not b.append_event(event, "m1")
        assert b.append_state_vectors([(vector(1), "m1"), (vector(2), "m1")]) == 2
        assert b.append_state_vectors([(vector(2), "m1"), (vector(3), "m1")]) == 1
    assert len(history.status_reports("m1")) == 1 and len(history.events("m1")) == 1
    assert [v.msg_id for v in history.state_vectors()] == ["sv-1", "sv-2", "sv-3"]


def test_a_batch_that_fails_when_its_rows_are_sent_writes_nothing(history: History) -> None:
    m = started(history)
    before = history.count("graph_journal")

    def refuse_timings(conn: object, cursor: object, sql: str, *args: object) -> None:
        if "INSERT INTO timings" in sql:
            raise RuntimeError("disk full (test)")

    sa.event.listen(history._engine, "before_cursor_execute", refuse_timings)
    with pytest.raises(RuntimeError, match="disk full"), history.batch() as b:
        b.set_task_state("m1", m.actions[0].iri, TaskState.RUNNING, T0)  # written at once
        b.record_timing("m1", "report", "store", 1.5, T0)  # sent at the end, refused
    sa.event.remove(history._engine, "before_cursor_execute", refuse_timings)
    assert history.count("graph_journal") == before and history.count("task_state_log") == len(m.actions)
    assert history.task_states("m1")[m.actions[0].iri] is TaskState.PENDING
