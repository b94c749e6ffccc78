"""Broker restart under load: ``mtrr serve`` and the simulated fleet reconnect by themselves (persistent
sessions); no QoS 1 message is lost (every task status the fleet sent is in history); nothing is stored
twice; no task is skipped (a task may arrive twice only as MQTT's at-least-once redelivery)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter
from mtrr_kg.testing import wait_until
from tests.mosquitto import Broker, mosquitto
from tests.reliability import (
    ServeProcess,
    SimThread,
    check_task_log,
    figure,
    history_ids,
    plan_order,
    size,
    status_counts,
    sv_counts,
)
from tests.test_crash import sent_status, start_mission

__all__ = ["mosquitto"]


@pytest.mark.slow
@pytest.mark.real
def test_broker_restart_under_load_loses_no_qos1_message(mosquitto: Broker, tmp_path: Path) -> None:
    restarts = size(1, 5)
    down = float(size(1, 5))
    serve = ServeProcess(mosquitto.url, tmp_path)
    serve.start()
    sim = SimThread(mosquitto.url, rate_hz=2.5, speedup=20.0).start()
    sqlite = tmp_path / "data" / "history.sqlite"
    try:
        plan = start_mission(mosquitto, "broker")
        for _ in range(restarts):
            time.sleep(2.0)
            mosquitto.stop()
            time.sleep(down)
            mosquitto.start()
            wait_until(lambda: sim.transport.connected, 60, "the simulator to reconnect")
        time.sleep(3.0)
        sim.fleet.stop()
        sent = sent_status(sim)
        wait_until(
            lambda: sent <= history_ids(sqlite, "status_reports")[1], 90, "every task status in history"
        )
        assert serve.alive, serve.tail()
    finally:
        sim.stop()
        serve.stop()
    n_sv, sv = history_ids(sqlite, "state_vectors")
    n_st, st = history_ids(sqlite, "status_reports")
    assert n_sv == len(sv) and n_st == len(st), "a report stored twice"
    with History(f"sqlite:///{sqlite}") as history:
        graph = open_graph_store(f"oxigraph:{tmp_path / 'data' / 'graph'}")
        try:
            GraphWriter(history, graph).flush()
            assert sv_counts(graph) == (n_sv, n_sv)
            assert status_counts(graph) == (n_st, n_st)
        finally:
            graph.close()
    tasks = repeats = 0
    for codename, planned in plan_order(plan).items():
        got, rep = check_task_log(sim.fleet.tasks_received(codename), planned)
        tasks += got
        repeats += rep
    assert tasks >= 3
    figure("broker.restarts_survived", restarts)
    figure("broker.task_status_delivered", len(sent))
    figure("broker.state_vectors_kept", n_sv)
    figure("broker.task_redeliveries", repeats)
