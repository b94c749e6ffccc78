"""Chaos replay: a simulated fleet whose links duplicate, reorder and delay messages drives a whole
mission through the manager (in-process bus, embedded graph, SQLite history). Result: no task
dispatched twice or skipped, no report stored twice in history or in the graph."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from mtrr_kg.limits import Limits
from mtrr_kg.manager import MissionManager
from mtrr_kg.plan import parse_fleet, read_rdf
from mtrr_kg.sim import Faults, SimFleet
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.transport import InProcessBus
from tests.reliability import (
    FLEET,
    check_task_log,
    figure,
    plan_order,
    plan_text,
    size,
    status_counts,
    sv_counts,
)


def distinct(sqlite_file: Path, table: str) -> tuple[int, int]:
    con = sqlite3.connect(sqlite_file)
    try:
        [(n, d)] = con.execute(f"SELECT COUNT(*), COUNT(DISTINCT vehicle || ' ' || msg_id) FROM {table}")
    finally:
        con.close()
    return int(n), int(d)


@pytest.mark.slow
def test_duplicated_reordered_delayed_reports_change_nothing(tmp_path: Path) -> None:
    target = size(2_000, 10_000)
    sqlite = tmp_path / "h.sqlite"
    graph = open_graph_store(f"oxigraph:{tmp_path / 'graph'}")
    history = History(f"sqlite:///{sqlite}")
    bus = InProcessBus()
    manager = MissionManager(graph, history, bus)
    manager.set_limits(Limits(max_report_rate=0))  # the replay runs far faster than real time
    manager.intake_batch = 50  # as mtrr serve group-commits vectors
    manager.attach()
    published = 0
    inner = bus.publish

    def counting(topic: str, payload: object, qos: int = 1, on_sent: object = None) -> None:
        nonlocal published
        if topic.startswith("mtrr/vehicles/") and topic.rsplit("/", 1)[1] in (
            "state",
            "task_status",
            "events",
        ):
            published += 1
        inner(topic, payload, qos, on_sent)  # type: ignore[arg-type]

    bus.publish = counting  # type: ignore[method-assign]
    faults = Faults(duplicate_prob=0.25, reorder_prob=0.25)
    vehicles = list(parse_fleet(read_rdf(FLEET)).values())
    sim = SimFleet(bus, vehicles, state_rate_hz=0.25, seed=4, faults=faults, log_state_vectors=False)
    try:
        plan = plan_text("chaos")
        assert manager.start_mission(plan, FLEET).accepted
        steps = 0
        while published < target and steps < 50_000:
            sim.step(4.0)
            bus.pump()
            steps += 1
        bus.pump()
        manager.flush_intake()
        manager.writer.flush()
        n_sv, d_sv = distinct(sqlite, "state_vectors")
        n_st, d_st = distinct(sqlite, "status_reports")
        assert (n_sv, n_st) == (d_sv, d_st), "a duplicated report was stored twice"
        assert sv_counts(graph) == (n_sv, n_sv)
        assert status_counts(graph) == (n_st, n_st)
        dup_status = len(sim.sent("mtrr/vehicles/+/task_status")) - n_st
        assert dup_status > 0, "the faults should have duplicated some task reports"
        tasks = 0
        for codename, planned in plan_order(plan).items():
            got, repeats = check_task_log(sim.tasks_received(codename), planned)
            assert repeats == 0, f"{codename} was sent a task twice"
            tasks += got
        assert tasks > 3
    finally:
        history.close()
        graph.close()
    figure("chaos.messages_replayed", published)
    figure("chaos.duplicate_task_reports_dropped", dup_status)
    figure("chaos.tasks_dispatched_once", tasks)
