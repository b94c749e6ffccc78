"""Kill -9 of ``mtrr serve`` under load: nothing acknowledged is lost, nothing is stored twice, no task
is skipped or dispatched out of order (checked against the simulator's own log of tasks received).

The manager runs as a child process on a private Mosquitto with an embedded graph and a SQLite history
in a temporary folder; a simulated fleet sends >= 1,000 reports/s. After each SIGKILL the history is
read straight from its file, then the manager is restarted (it replays the graph and restores the
mission). See docs/operations.md, "Crash of the manager".
"""

from __future__ import annotations

import math
import random
import statistics
import time
from pathlib import Path

import pytest

from mtrr_kg import protocol
from mtrr_kg.config import BrokerSettings
from mtrr_kg.operator import OperatorClient
from mtrr_kg.station import Station
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter
from mtrr_kg.testing import wait_until
from mtrr_kg.transport import InProcessBus
from mtrr_kg.transport.mqtt import MqttTransport
from tests.graph_compare import compare_with_crash_free
from tests.mosquitto import Broker, mosquitto
from tests.reliability import (
    FLEET,
    LONG,
    ServeProcess,
    SimThread,
    check_task_log,
    figure,
    history_ids,
    plan_order,
    plan_text,
    size,
    status_counts,
    sv_counts,
)

__all__ = ["mosquitto"]

# State vectors per vehicle per simulated second, x 4 vehicles x SPEEDUP = vectors/s nominal: 1,500 in
# the long run (375 per vehicle, under the default rate limit of 500), 200 in make test. The long run
# goes at x10 so that the fig4 mission is still running at the last kills (at x50 and x20 it was over
# by the 14th of 20).
RATE_HZ = 37.5 if LONG else 2.5
SPEEDUP = float(size(20, 10))
#: The issue's load: the long run fails if the fleet sent fewer reports per second than this.
MIN_RATE = 1000 if LONG else 0


def start_mission(broker: Broker, mission_id: str) -> str:
    plan = plan_text(mission_id)
    with MqttTransport(BrokerSettings(url=broker.url), client_id=f"op-{mission_id}", clean_start=True) as t:
        reply = OperatorClient(t, timeout=60).request("start", plan=plan, fleet=FLEET.read_text())
    assert reply.ok and reply.result["accepted"], reply
    return plan


def sent_status(sim: SimThread) -> set[tuple[str, str]]:
    """(vehicle, msg_id) of every task status the simulator sent."""
    out = set()
    for e in sim.fleet.sent("mtrr/vehicles/+/task_status"):
        if isinstance(e.payload, dict):
            out.add((str(e.payload["vehicle"]), str(e.payload["msg_id"])))
    return out


@pytest.mark.slow
@pytest.mark.real
def test_sigkill_under_load_loses_nothing_and_dispatches_each_task_once(
    mosquitto: Broker, tmp_path: Path
) -> None:
    kills = size(2, 20)
    rng = random.Random(20261212)
    serve = ServeProcess(mosquitto.url, tmp_path)
    serve.start()
    sim = SimThread(mosquitto.url, rate_hz=RATE_HZ, speedup=SPEEDUP).start()
    sqlite = tmp_path / "data" / "history.sqlite"
    t0 = time.monotonic()
    restarts: list[float] = []
    try:
        plan = start_mission(mosquitto, "crash")
        t0, sent0 = time.monotonic(), sim.published()
        stored0 = sum(history_ids(sqlite, table)[0] for table in ("state_vectors", "status_reports"))
        seen_sv: set[tuple[str, str]] = set()
        seen_status: set[tuple[str, str]] = set()
        for _ in range(kills):
            time.sleep(rng.uniform(0.3, 1.5))
            serve.kill()
            # What history acknowledged before the crash is all still there, each once.
            n_sv, sv = history_ids(sqlite, "state_vectors")
            n_st, st = history_ids(sqlite, "status_reports")
            assert n_sv == len(sv) and n_st == len(st), "a report stored twice"
            assert seen_sv <= sv and seen_status <= st, "an acknowledged report was lost"
            seen_sv, seen_status = sv, st
            t_restart = time.monotonic()
            serve.start()
            restarts.append(time.monotonic() - t_restart)
            print(f"[reliability] restart in {restarts[-1]:.1f} s")
        elapsed = time.monotonic() - t0
        rate = (sim.published() - sent0) / elapsed
        # What the manager took in over the same time, downtime included (QoS 0 vectors sent while it
        # is down are lost by design): reports committed to its history per second.
        stored = sum(history_ids(sqlite, table)[0] for table in ("state_vectors", "status_reports"))
        intake = (stored - stored0) / (time.monotonic() - t0)
        sim.fleet.stop()
        sent = sent_status(sim)
        # The manager drains what the broker queued for it; a message it took but had not acknowledged
        # when killed is redelivered by the broker on reconnect.
        wait_until(lambda: sent <= history_ids(sqlite, "status_reports")[1], 60, "the queued reports")
    finally:
        sim.stop()
        serve.stop()
    assert not serve.alive
    # Every QoS 1 task status the simulator sent reached the history (redelivered after a crash).
    n_sv, sv = history_ids(sqlite, "state_vectors")
    n_st, st = history_ids(sqlite, "status_reports")
    assert n_sv == len(sv) and n_st == len(st)
    assert seen_sv <= sv and seen_status <= st
    assert sent <= st, f"task status reports lost: {sorted(sent - st)[:5]}"
    # The graph holds every report of the history exactly once (after the writer's replay).
    data = tmp_path / "data"
    with History(f"sqlite:///{sqlite}") as history:
        graph = open_graph_store(f"oxigraph:{data / 'graph'}")
        try:
            GraphWriter(history, graph).flush()
            assert sv_counts(graph) == (n_sv, n_sv)
            assert status_counts(graph) == (n_st, n_st)
        finally:
            graph.close()
        recorded = {d.task.task for d in history.dispatches("crash")}
    # The graph's *content* equals what a crash-free writer makes of the same accepted reports
    # (issue 14, item 18): not only as many nodes, the same quads, modulo times.
    missing, extra = compare_with_crash_free(sqlite, data / "graph", FLEET, tmp_path / "crash-free")
    received = {t for codename in sim.fleet.vehicles for t in sim.fleet.tasks_received(codename)}
    # Window (1) of docs/operations.md: recorded as dispatched, never delivered (a stall, not a skip).
    undelivered = len(recorded - received)
    assert received <= recorded, "a task reached a vehicle without a dispatch record"
    # No task skipped, none dispatched twice out of turn (the simulator's log is the witness).
    order = plan_order(plan)
    tasks = repeats = 0
    for codename, planned in order.items():
        got, rep = check_task_log(sim.fleet.tasks_received(codename), planned)
        tasks += got
        repeats += rep
    assert tasks >= len(order), "no task reached the vehicles"
    assert rate >= MIN_RATE, f"the fleet sent {rate:.0f} reports/s, under the {MIN_RATE} asked for"
    print(
        f"[reliability] crash: {rate:.0f} msg/s sent, {intake:.0f} reports/s stored over {elapsed:.0f} s; "
        f"restart {min(restarts):.1f}-{max(restarts):.1f} s (median {statistics.median(restarts):.1f}); "
        f"tasks {tasks}, repeats {repeats}"
    )
    figure("crash.messages_per_second", int(rate))
    figure("crash.reports_stored_per_second", int(intake))
    figure("crash.restart_seconds_max", math.ceil(max(restarts)))
    figure("crash.sigkills_survived", kills)
    figure("crash.state_vectors_kept", n_sv)
    figure("crash.task_status_kept", n_st)
    figure("crash.tasks_dispatched", tasks)
    figure("crash.tasks_resent_after_restart", repeats)
    figure("crash.tasks_recorded_but_undelivered", undelivered)
    print(f"[reliability] crash: {rate:.0f} msgs/s sent by the simulator; serve log tail:\n{serve.tail(5)}")
    figure("crash.graph_quads_differing", len(missing) + len(extra))
    check_graph_content(missing, extra)


def check_graph_content(missing: set[str], extra: set[str]) -> None:
    """Fail on any difference between the crashed graph and a crash-free one. (Before issue 14 item 3
    was fixed, replayed vectors were mtrr:reportedBy a minted .../id/vehicle/CODENAME instead of the
    fleet IRI; this check found it.)"""
    if not missing and not extra:
        return
    raise AssertionError(
        f"the graph differs from a crash-free run: {len(missing)} quads missing, e.g. "
        f"{sorted(missing)[:3]}; {len(extra)} extra, e.g. {sorted(extra)[:3]}"
    )


def test_station_takes_a_resumed_sessions_backlog_with_the_serve_settings(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A resumed session delivers its backlog while the station opens, as soon as the manager subscribes.
    # mtrr serve used to set the intake batch after the open: that backlog was committed one vector at
    # a time, slower than it arrived under load, and a restart took 20-60 s (docs/operations.md).
    from mtrr_kg.manager import MissionManager
    from mtrr_kg.station import Station
    from mtrr_kg.transport import InProcessBus

    seen: list[tuple[int, bool]] = []
    attach = MissionManager.attach

    def spy(self: MissionManager) -> None:
        seen.append((self.intake_batch, self.propagate_store_errors))
        attach(self)

    monkeypatch.setattr(MissionManager, "attach", spy)
    station = Station.open(
        InProcessBus(), data=tmp_path, threaded_writer=False, intake_batch=200, propagate_store_errors=True
    )
    station.close()
    assert seen == [(200, True)]


def test_wait_until_reports_what_it_waited_for() -> None:
    with pytest.raises(AssertionError, match="the sky"):
        wait_until(lambda: False, 0.05, "the sky")


def test_graph_comparison_is_empty_without_crashes_and_sees_a_lost_quad(tmp_path: Path) -> None:
    # The comparator of the crash test: a clean run equals its crash-free reference; a quad the
    # graph lost (as a kill -9 before a replay would leave it) is reported missing.
    data = tmp_path / "data"
    bus = InProcessBus()
    station = Station.open(bus, data=data, threaded_writer=False)
    try:
        assert station.manager.start_mission(plan_text("clean"), FLEET.read_text()).accepted
        for n in range(5):
            vector = {"vehicle": "NTNU", "time": f"2026-12-12T10:00:0{n}Z", "lat": 63.44,
                      "lon": 10.35, "depth": 5.0, "altitude": 20.0, "speed": 1.5, "heading": 90.0,
                      "msg_id": f"v{n}"}  # fmt: skip
            bus.publish(protocol.state_topic("NTNU"), vector, qos=0)
        bus.pump()
    finally:
        station.close()
    sqlite = data / "history.sqlite"
    assert compare_with_crash_free(sqlite, data / "graph", FLEET, tmp_path / "ref1") == (set(), set())
    graph = open_graph_store(f"oxigraph:{data / 'graph'}")
    try:
        graph.update("DELETE WHERE { GRAPH ?g { ?sv <https://w3id.org/mtrr#reportedBy> ?v } }")
        graph.flush()
    finally:
        graph.close()
    missing, extra = compare_with_crash_free(sqlite, data / "graph", FLEET, tmp_path / "ref2")
    assert len(missing) == 5 and not extra
