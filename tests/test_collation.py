"""Identifiers compare byte for byte on every history back end (issue 14, item 2): msg_ids and
codenames that differ only in case or in a trailing space are different reports, on SQLite,
PostgreSQL and the real MariaDB (revision 0004's binary collation)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from datetime import timedelta

import pytest

from mtrr_kg.model import EventReport, MissionState, TaskStatus, TaskStatusReport
from mtrr_kg.store.history import History
from tests.test_history import AUV, T0, db_url, started, vector  # noqa: F401  (fixture)


@pytest.fixture
def history(db_url: str) -> Iterator[History]:  # noqa: F811
    h = History(db_url)
    yield h
    h.close()


def test_the_schema_is_at_revision_0004_or_later(history: History) -> None:
    revision = history.revision()
    assert revision is not None and revision >= "0004"


def test_every_table_compares_bytes_on_mariadb(history: History) -> None:
    """Revision 0004 converted the tables before it; a later revision's tables (0005's
    operator_commands) must be created with the same binary collation."""
    if history.dialect not in ("mysql", "mariadb"):
        return  # SQLite and PostgreSQL compare bytes already
    with history._engine.connect() as conn:
        rows = conn.exec_driver_sql(
            "SELECT TABLE_NAME, TABLE_COLLATION FROM information_schema.TABLES "
            "WHERE TABLE_SCHEMA = DATABASE() AND TABLE_NAME <> 'alembic_version'"
        ).all()
    assert rows and all(str(collation).endswith("_bin") for _, collation in rows), rows


def test_msg_ids_differing_in_case_or_trailing_space_are_different_status_reports(history: History) -> None:
    m = started(history)
    task = m.actions[0].iri

    def report(msg_id: str, status: TaskStatus) -> TaskStatusReport:
        return TaskStatusReport("AUV1", m.mission_id, task, status, T0, msg_id)

    assert history.append_status(report("ntnu-a", TaskStatus.RUNNING), accepted=True)
    # Stored, not taken for the RUNNING above (a case-insensitive collation dropped it as a repeat).
    assert history.append_status(report("NTNU-A", TaskStatus.COMPLETED), accepted=True)
    assert history.append_status(report("ntnu-a ", TaskStatus.COMPLETED), accepted=True)
    assert not history.append_status(report("ntnu-a", TaskStatus.COMPLETED), accepted=True)
    got = [(r.report.msg_id, r.report.status) for r in history.status_reports(m.mission_id)]
    assert got == [
        ("ntnu-a", TaskStatus.RUNNING),
        ("NTNU-A", TaskStatus.COMPLETED),
        ("ntnu-a ", TaskStatus.COMPLETED),
    ]


def test_vectors_of_v1_and_V1_in_one_batch_are_both_stored(history: History) -> None:
    batch = [
        (vector(1, vehicle="v1", msg_id="same"), None),
        (vector(2, vehicle="V1", msg_id="same"), None),
        (vector(3, vehicle="v1", msg_id="SAME"), None),
    ]
    assert history.append_state_vectors(batch) == 3  # raised a duplicate-key error on MariaDB
    assert history.append_state_vectors(batch) == 0
    assert len(history.state_vectors(vehicle="v1")) == 2
    assert [v.msg_id for v in history.state_vectors(vehicle="V1")] == ["same"]


def test_events_and_mission_ids_compare_byte_for_byte(history: History) -> None:
    e = EventReport("AUV1", T0, "LEAK", "warning", "water", "ev-1")
    assert history.append_event(e, None)
    assert history.append_event(replace(e, msg_id="EV-1"), None)
    assert len(history.events()) == 2
    started(history, "m1")
    started(history, "M1")  # a different mission id, not "already recorded"
    assert {m.id for m in history.missions([MissionState.ACTIVE])} == {"m1", "M1"}
    assert history.mission("m1 ") is None
    assert history.last_vector_times(["auv1"]) == {}
    history.append_state_vectors([(vector(1, vehicle=AUV.codename, time=T0 + timedelta(seconds=5)), None)])
    assert list(history.last_vector_times(["AUV1", "auv1"])) == ["AUV1"]
