"""The batched graph writer: step by step, layout, pointer, replay, outages, threads and kill -9."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import pytest
from rdflib import Graph, Literal, URIRef

from mtrr_kg import vocab
from mtrr_kg.errors import StoreUnavailable
from mtrr_kg.model import EventReport, MissionState, Task, TaskState, TaskStatus, TaskStatusReport
from mtrr_kg.store import rdfmap
from mtrr_kg.store.base import Bindings, GraphStore, Quad, Row
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.memory import MemoryStore
from mtrr_kg.store.writer import GraphWriter
from tests.conftest import REPO
from tests.servers import Server, oxigraph_server
from tests.test_history import AUV, T0, USV, db_url, started, vector

__all__ = ["db_url", "oxigraph_server"]  # fixtures used here

COUNT_SV = f"""SELECT (COUNT(?sv) AS ?n) (COUNT(DISTINCT ?sv) AS ?d)
WHERE {{ GRAPH ?g {{ ?sv a <{vocab.StateVector}> }} }}"""
POINTERS = f"""SELECT ?v ?sv WHERE {{ GRAPH <{vocab.FLEET_GRAPH}> {{ ?v <{vocab.currentState}> ?sv }} }}"""


def sv_count(graph: GraphStore) -> tuple[int, int]:
    [row] = graph.select(COUNT_SV)
    return int(row["n"]), int(row["d"])  # type: ignore[call-overload]


def pointers(graph: GraphStore) -> dict[str, str]:
    rows = graph.select(POINTERS)
    assert len(rows) == len({str(r["v"]) for r in rows}), "one pointer per vehicle"
    return {str(r["v"]): str(r["sv"]) for r in rows}


@pytest.fixture
def history(tmp_path: Path) -> Iterator[History]:
    h = History(f"sqlite:///{tmp_path / 'h.sqlite'}")
    yield h
    h.close()


@pytest.fixture
def graph() -> Iterator[GraphStore]:
    g = open_graph_store("memory:")
    yield g
    g.close()


class FlakyStore(GraphStore):
    """Delegates to ``inner``; raises StoreUnavailable on writes while ``down`` is true."""

    def __init__(self, inner: GraphStore) -> None:
        self.inner = inner
        self.url = inner.url
        self.down = False
        self.refused = 0

    def _check(self) -> None:
        if self.down:
            self.refused += 1
            raise StoreUnavailable("graph down (test)")

    def add(self, quads: Iterable[Quad]) -> int:
        self._check()
        return self.inner.add(quads)

    def load(self, data: str | bytes, format: str = "nquads", graph: URIRef | None = None) -> None:
        self._check()
        self.inner.load(data, format, graph)

    def select(self, query: str, bindings: Bindings | None = None) -> list[Row]:
        return self.inner.select(query, bindings)

    def ask(self, query: str, bindings: Bindings | None = None) -> bool:
        return self.inner.ask(query, bindings)

    def construct(self, query: str, bindings: Bindings | None = None) -> Graph:
        return self.inner.construct(query, bindings)

    def update(self, update: str, bindings: Bindings | None = None) -> None:
        self._check()
        self.inner.update(update, bindings)

    def clear(self, graph: URIRef | None = None) -> None:
        self.inner.clear(graph)

    def export(self, format: str = "nquads", graph: URIRef | None = None) -> bytes:
        return self.inner.export(format, graph)

    def count(self, graph: URIRef | None = None) -> int:
        return self.inner.count(graph)


def test_pump_writes_one_batch_at_a_time_past_the_watermark(history: History, graph: GraphStore) -> None:
    started(history)
    w = GraphWriter(history, graph, batch_size=500)
    first = w.watermark  # the mission and its tasks were replayed on construction
    assert first == history.journal_head() and w.backlog == 0
    history.append_state_vectors([(vector(n), "m1") for n in range(1200)])
    assert w.backlog == 1200
    assert [w.pump(), w.pump(), w.pump(), w.pump()] == [500, 500, 200, 0]
    assert sv_count(graph) == (1200, 1200)
    assert w.backlog == 0 and w.watermark == history.journal_head()
    assert (w.stats.batches, w.stats.entries, w.stats.errors) == (4, 1204, 0)


def test_a_state_vector_is_one_node_with_direct_properties(history: History, graph: GraphStore) -> None:
    m = started(history)
    odd = 'id "quoted" \\ é/ü?#x'
    v = vector(3, msg_id=odd, battery=80.5, temperature=4.125, lat=0.1 + 0.2)
    history.append_state_vectors([(v, "m1"), (vector(4, vehicle="X9"), None)])
    GraphWriter(history, graph).flush()
    node = vocab.data_iri("sv", "AUV1", odd)
    mg = vocab.mission_graph("m1")
    rows = graph.select(f"SELECT ?p ?o WHERE {{ GRAPH <{mg}> {{ <{node}> ?p ?o }} }}")
    props = {str(r["p"]): r["o"] for r in rows}
    assert len(rows) == 14  # 11 always, inMission, battery, temperature (no salinity)
    assert props[str(vocab.reportedBy)] == URIRef(AUV.iri)  # from the mission's recorded vehicles
    assert props[str(vocab.inMission)] == URIRef(m.iri)
    assert props[str(vocab.msgId)] == Literal(odd)
    latitude, time = props[str(vocab.latitude)], props[str(vocab.time)]
    assert isinstance(latitude, Literal) and isinstance(time, Literal)
    assert latitude.toPython() == 0.1 + 0.2  # exact round trip
    assert latitude.datatype == vocab.XSD.double
    assert time.toPython() == v.time
    assert props[str(rdfmap.trackBucket)] == rdfmap.track_bucket("AUV1", v.time)
    outside = vocab.data_iri("sv", "X9", "sv-4")
    ask = "ASK { GRAPH ?g { ?s ?p ?v } }"
    fallback = vocab.data_iri("vehicle", "X9")  # no resolver, no mission: the minted vehicle IRI
    assert graph.ask(
        ask, {"g": rdfmap.OBSERVATIONS_GRAPH, "s": outside, "p": vocab.reportedBy, "v": fallback}
    )


def test_vehicle_iris_come_from_the_resolver_first(history: History, graph: GraphStore) -> None:
    history.append_state_vectors([(vector(1, vehicle="USV1"), None)])
    GraphWriter(history, graph, vehicle_iris={"USV1": USV.iri}).flush()
    assert pointers(graph) == {USV.iri: str(vocab.data_iri("sv", "USV1", "sv-1"))}


def test_the_pointer_moves_to_the_latest_vector_by_time(history: History, graph: GraphStore) -> None:
    started(history)
    w = GraphWriter(history, graph, batch_size=3)
    history.append_state_vectors([(vector(n), "m1") for n in (5, 2, 7, 1)])  # out of order
    history.append_state_vectors([(vector(n, vehicle="USV1"), "m1") for n in (1, 2)])
    w.pump()
    assert pointers(graph) == {AUV.iri: str(vocab.data_iri("sv", "AUV1", "sv-7"))}
    w.flush()
    assert pointers(graph) == {
        AUV.iri: str(vocab.data_iri("sv", "AUV1", "sv-7")),  # the late sv-1 does not move it back
        USV.iri: str(vocab.data_iri("sv", "USV1", "sv-2")),
    }
    history.append_state_vectors([(vector(9), "m1")])
    w.flush()
    assert pointers(graph)[AUV.iri] == str(vocab.data_iri("sv", "AUV1", "sv-9"))


def test_statuses_events_dispatches_and_states_reach_the_graph(history: History, graph: GraphStore) -> None:
    m = started(history)
    a1 = m.actions[0].iri
    history.record_dispatch("m1", AUV.iri, Task("m1", a1, "GOTO_WAYPOINT", "low", 1), T0)
    history.set_task_state("m1", a1, TaskState.DISPATCHED, T0)
    report = TaskStatusReport("AUV1", "m1", a1, TaskStatus.COMPLETED, T0, "st-1", progress=100.0)
    history.append_status(report, accepted=True)
    history.set_task_state("m1", a1, TaskState.COMPLETED, T0)
    history.append_event(EventReport("AUV1", T0, "LEAK", "critical", "water\nin hull", "e-1"), "m1")
    history.set_mission_state("m1", MissionState.COMPLETED, T0)
    GraphWriter(history, graph).flush()
    mg = vocab.mission_graph("m1")

    def values(s: str, p: URIRef) -> list[str]:
        return sorted(
            str(r["o"]) for r in graph.select(f"SELECT ?o WHERE {{ GRAPH <{mg}> {{ <{s}> <{p}> ?o }} }}")
        )

    assert values(a1, vocab.taskState) == [str(vocab.TaskCompleted)]  # one current value, the latest
    assert values(m.actions[1].iri, vocab.taskState) == [str(vocab.TaskPending)]
    assert values(m.iri, vocab.missionState) == [str(vocab.MissionCompleted)]
    status = vocab.data_iri("status", "AUV1", "st-1")
    assert values(status, vocab.status) == [str(vocab.COMPLETED)]
    assert values(status, vocab.aboutAction) == [a1]
    assert values(vocab.data_iri("event", "AUV1", "e-1"), vocab.description) == ["water\nin hull"]
    dispatch = graph.select(f"SELECT ?d WHERE {{ GRAPH <{mg}> {{ ?d <{vocab.dispatchedAction}> <{a1}> }} }}")
    assert len(dispatch) == 1


def test_replaying_from_an_old_watermark_adds_nothing(history: History, graph: GraphStore) -> None:
    started(history)
    history.append_state_vectors([(vector(n), "m1") for n in range(300)])
    history.set_mission_state("m1", MissionState.PAUSED, T0)
    GraphWriter(history, graph).flush()
    before = graph.count()
    history.set_watermark("graph", 0)  # as if the graph write happened but the watermark was lost
    again = GraphWriter(history, graph, batch_size=64)
    assert again.stats.entries == history.journal_head()
    assert graph.count() == before and sv_count(graph) == (300, 300)


def test_the_watermark_is_persisted_after_the_graph_has_the_batch(
    history: History, graph: GraphStore
) -> None:
    history.append_state_vectors([(vector(n), None) for n in range(10)])
    w = GraphWriter(history, graph, replay=False, checkpoint_every=3600.0)
    assert w.pump() == 10
    # the memory store is not durable: the persisted watermark waits for a checkpoint
    assert history.watermark("graph") == 0 and w.watermark == 10
    w.flush()
    assert history.watermark("graph") == 10


def test_an_unavailable_graph_stalls_the_writer_not_the_intake(history: History, graph: GraphStore) -> None:
    flaky = FlakyStore(graph)
    w = GraphWriter(history, flaky, batch_size=100, retry_base=0.5, retry_max=2.0)
    flaky.down = True
    assert history.append_state_vectors([(vector(n), None) for n in range(250)]) == 250  # intake goes on
    for expected_delay in (0.5, 1.0, 2.0, 2.0):
        with pytest.raises(StoreUnavailable):
            w.pump()
        assert w.retry_delay == expected_delay  # doubling, capped
    assert w.watermark == 0 and w.backlog == 250 and w.stats.errors == 4
    flaky.down = False
    assert w.flush() == 250
    assert sv_count(graph) == (250, 250) and w.retry_delay == 0.0 and w.backlog == 0


def test_the_thread_honours_thresholds_and_catches_up_after_an_outage(
    history: History, graph: GraphStore
) -> None:
    flaky = FlakyStore(graph)
    w = GraphWriter(history, flaky, batch_size=50, max_delay=0.05, retry_base=0.02, retry_max=0.1)
    w.start()
    try:
        history.append_state_vectors([(vector(1), None)])  # fewer than a batch: written by the timer
        _wait(lambda: w.backlog == 0)
        flaky.down = True
        for n in range(2, 400, 20):
            history.append_state_vectors([(vector(k), None) for k in range(n, n + 20)])
        _wait(lambda: flaky.refused >= 3)
        assert w.backlog > 0
        flaky.down = False
        _wait(lambda: w.backlog == 0)
    finally:
        w.stop()
    assert sv_count(graph) == (401, 401) and w.stats.errors >= 3
    assert history.watermark("graph") == history.journal_head()  # stop() persisted it


def test_the_idle_thread_waits_even_after_more_notifications_than_entries(
    history: History, graph: GraphStore
) -> None:
    # Regression: notifications counted beyond what was journaled kept the thread from ever waiting;
    # it re-read the empty journal in a loop that starved every other thread of the GIL.
    reads = 0
    real = history.journal_after

    def counting(seq: int, limit: int) -> list[Any]:
        nonlocal reads
        reads += 1
        return real(seq, limit)

    history.journal_after = counting  # type: ignore[method-assign]
    w = GraphWriter(history, graph, batch_size=10, max_delay=0.2)
    w.start()
    try:
        for _ in range(100):
            w.notify()  # nothing journaled behind them
        time.sleep(1.0)
    finally:
        w.stop()
    assert reads < 30, f"the idle writer read the journal {reads} times in one second"


def _wait(condition: object, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():  # type: ignore[operator]
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached in time")
        time.sleep(0.01)


CHILD = textwrap.dedent(
    """
    import os
    import sys
    from datetime import UTC, datetime, timedelta
    from pathlib import Path
    from mtrr_kg.model import StateVector
    from mtrr_kg.store.graph import open_graph_store
    from mtrr_kg.store.history import History
    from mtrr_kg.store.writer import GraphWriter

    folder = Path(sys.argv[1])
    history = History(f"sqlite:///{folder / 'h.sqlite'}")
    graph = open_graph_store(f"oxigraph:{folder / 'graph'}")
    writer = GraphWriter(history, graph, batch_size=100, max_delay=0.01, checkpoint_every=0.05)
    writer.start()
    t0 = datetime(2026, 1, 1, tzinfo=UTC)
    acked, tmp = folder / "acked", folder / "acked.tmp"
    n = 0
    while True:
        chunk = [(StateVector(f"V{k % 4}", t0 + timedelta(seconds=k), 1.0, 2.0, 3.0, 0.0, 1.0, 90.0,
                              f"m{k}"), None) for k in range(n, n + 25)]
        n += history.append_state_vectors(chunk)
        tmp.write_text(str(n))
        os.replace(tmp, acked)  # acknowledged: committed to the history (renamed atomically)
    """
)


@pytest.mark.slow
def test_kill_9_mid_write_loses_nothing_and_duplicates_nothing(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path)], env=env, stderr=subprocess.PIPE)
    acked = tmp_path / "acked"
    try:
        deadline = time.monotonic() + 60
        while not (acked.exists() and int(acked.read_text()) >= 3000):
            if child.poll() is not None:
                raise AssertionError(f"child died: {child.stderr.read().decode() if child.stderr else ''}")
            assert time.monotonic() < deadline, "child too slow"
            time.sleep(0.02)
        child.send_signal(signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
    acknowledged = int(acked.read_text())
    with History(f"sqlite:///{tmp_path / 'h.sqlite'}") as history:
        stored = history.count("state_vectors")
        assert stored >= acknowledged >= 3000  # every acknowledged vector survived
        graph = open_graph_store(f"oxigraph:{tmp_path / 'graph'}")
        try:
            lag = history.journal_head() - history.watermark("graph")
            print(f"killed with {stored} vectors stored, {lag} journal entries past the watermark")
            writer = GraphWriter(history, graph)  # replays past the watermark
            assert writer.stats.entries == lag
            assert sv_count(graph) == (stored, stored)
            assert len(pointers(graph)) == 4
        finally:
            graph.close()


def test_catching_up_uses_larger_batches(history: History, graph: GraphStore) -> None:
    history.append_state_vectors([(vector(n), None) for n in range(2500)])
    w = GraphWriter(history, graph, batch_size=100, max_batch=1000)  # replays on construction
    assert (w.stats.batches, w.stats.entries) == (3, 2500)
    assert sv_count(graph) == (2500, 2500)


@pytest.mark.long
def test_bench_store_smoke(tmp_path: Path) -> None:
    from benchmarks.bench_store import main

    out = tmp_path / "store.md"
    main(
        [
            "--vectors",
            "400",
            "--seed-sample",
            "20",
            "--read-vectors",
            "2000",
            "--no-server",
            "--out",
            str(out),
        ]
    )
    text = out.read_text()
    assert "| **embedded: ours end to end" in text and "where every vehicle is now" in text


def test_the_writer_runs_on_every_history_back_end(db_url: str, graph: GraphStore) -> None:
    with History(db_url) as h:
        m = started(h)
        h.append_state_vectors([(vector(n), "m1") for n in range(120)])
        h.set_task_state("m1", m.actions[0].iri, TaskState.RUNNING, T0)
        w = GraphWriter(h, graph, batch_size=50)
        assert w.backlog == 0 and h.watermark("graph") == h.journal_head()
        assert sv_count(graph) == (120, 120)
        assert pointers(graph) == {AUV.iri: str(vocab.data_iri("sv", "AUV1", "sv-119"))}


def test_the_writer_feeds_a_real_oxigraph_server(oxigraph_server: Server, history: History) -> None:
    remote = open_graph_store(oxigraph_server.url)
    try:
        remote.clear()
        m = started(history)
        history.append_state_vectors([(vector(n), "m1") for n in range(300)])
        history.append_state_vectors([(vector(n, vehicle="USV1"), "m1") for n in (3, 1)])
        history.set_mission_state("m1", MissionState.PAUSED, T0)
        w = GraphWriter(history, remote, batch_size=100)
        assert w.stats.entries == history.journal_head()
        history.set_watermark("graph", 0)
        GraphWriter(history, remote)  # a replay over HTTP adds nothing either
        assert sv_count(remote) == (302, 302)
        assert pointers(remote) == {
            AUV.iri: str(vocab.data_iri("sv", "AUV1", "sv-299")),
            USV.iri: str(vocab.data_iri("sv", "USV1", "sv-3")),
        }
        rows = remote.select(
            "SELECT ?s WHERE { GRAPH ?g { ?m ?p ?s } }",
            {"g": vocab.mission_graph("m1"), "m": URIRef(m.iri), "p": vocab.missionState},
        )
        assert [r["s"] for r in rows] == [vocab.MissionPaused]
    finally:
        remote.clear()
        remote.close()


class CountingStore(MemoryStore):
    """The in-memory store, counting atomic loads and bulk loads."""

    def __init__(self) -> None:
        super().__init__()
        self.loads = 0
        self.bulk_loads = 0

    def load(self, data: str | bytes, format: str = "nquads", graph: URIRef | None = None) -> None:
        self.loads += 1
        super().load(data, format, graph)

    def bulk_load(self, nquads: str) -> None:
        self.bulk_loads += 1
        super().bulk_load(nquads)


def test_a_large_write_goes_through_the_store_bulk_load_capability(history: History) -> None:
    store = CountingStore()
    history.append_state_vectors([(vector(n), None) for n in range(30)])
    GraphWriter(history, store, bulk_min=10, replay=False).flush()
    assert store.bulk_loads >= 1 and store.loads == 0
    assert sv_count(store) == (30, 30)
    small = CountingStore()
    GraphWriter(history, small, bulk=False, bulk_min=10, replay=False, name="second").flush()
    assert small.bulk_loads == 0 and small.loads >= 1 and sv_count(small) == (30, 30)


def test_bulk_load_defaults_to_the_atomic_load() -> None:
    class Plain(FlakyStore):
        pass

    inner = open_graph_store("memory:")
    store = Plain(inner)
    store.bulk_load(
        rdfmap.state_vector_nquads(vector(1), "https://example.org/v", None, rdfmap.OBSERVATIONS_GRAPH)
    )
    assert inner.count() > 10


class RecordingStore(FlakyStore):
    """Delegates to ``inner``, recording every update and select text."""

    def __init__(self, inner: GraphStore) -> None:
        super().__init__(inner)
        self.updates: list[str] = []
        self.selects: list[str] = []

    def select(self, query: str, bindings: Bindings | None = None) -> list[Row]:
        self.selects.append(query)
        return super().select(query, bindings)

    def update(self, update: str, bindings: Bindings | None = None) -> None:
        self.updates.append(update)
        super().update(update, bindings)


def test_a_known_pointer_moves_without_reading_the_graph(history: History, graph: GraphStore) -> None:
    started(history)
    store = RecordingStore(graph)
    w = GraphWriter(history, store, batch_size=10)
    history.append_state_vectors([(vector(n), "m1") for n in (1, 2)])
    w.flush()
    assert len(store.selects) == 1  # the first batch with AUV1 reads its pointer (none yet)
    for n in (3, 4, 5):
        history.append_state_vectors([(vector(n), "m1")])
        w.flush()
    assert len(store.selects) == 1, "a pointer the writer set is not read back"
    moves = [u for u in store.updates if "currentState" in u]
    # Each move removes the old pointer by pattern, with no lookup of the vectors' times.
    assert len(moves) == 4 and all(str(vocab.time) not in u for u in moves), moves
    assert pointers(graph) == {AUV.iri: str(vocab.data_iri("sv", "AUV1", "sv-5"))}
    history.append_state_vectors([(vector(0), "m1")])  # a late report: the pointer stays
    w.flush()
    assert pointers(graph) == {AUV.iri: str(vocab.data_iri("sv", "AUV1", "sv-5"))}


def test_a_new_writer_reads_the_pointers_the_graph_holds(history: History, graph: GraphStore) -> None:
    started(history)
    history.append_state_vectors([(vector(n), "m1") for n in (7, 9)])
    GraphWriter(history, graph).flush()
    # A second pointer, as an older graph could hold: the first batch with the vehicle leaves one.
    stale = vocab.data_iri("sv", "AUV1", "sv-7")
    graph.add([(URIRef(AUV.iri), vocab.currentState, stale, vocab.FLEET_GRAPH)])
    history.append_state_vectors([(vector(3), "m1")])  # earlier than what the graph points to
    fresh = GraphWriter(history, graph, name="graph")  # knows nothing: reads the graph's pointers
    assert pointers(graph) == {AUV.iri: str(vocab.data_iri("sv", "AUV1", "sv-9"))}
    history.append_state_vectors([(vector(11), "m1")])
    fresh.flush()
    assert pointers(graph) == {AUV.iri: str(vocab.data_iri("sv", "AUV1", "sv-11"))}


def test_a_refused_pointer_move_is_decided_again_from_the_graph(history: History, graph: GraphStore) -> None:
    started(history)
    store = FlakyStore(graph)
    w = GraphWriter(history, store)
    history.append_state_vectors([(vector(1), "m1")])
    w.flush()
    history.append_state_vectors([(vector(2), "m1")])
    store.down = True
    with pytest.raises(StoreUnavailable):
        w.flush()
    store.down = False
    history.append_state_vectors([(vector(4), "m1")])
    w.flush()
    assert pointers(graph) == {AUV.iri: str(vocab.data_iri("sv", "AUV1", "sv-4"))}
    assert sv_count(graph) == (3, 3)
