"""Store benchmark: state vectors through history + batched writer, against the raw engine and the seed.

Run: ``python -m benchmarks.bench_store [--quick]`` (never part of ``make test``). Writes
``benchmarks/results/store.md``. What is measured, side by side in one run:

1. Write path, embedded pyoxigraph on disk: (a) the engine's raw bulk load of the same N-Quads
   (text made beforehand, only the engine timed); (b) ours, sequential: history intake alone (one
   durable SQLite commit per 500 vectors, WAL + synchronous=FULL), then the writer alone draining the
   journal into the graph (read, rebuild, load, pointer update, flush + watermark); (c) ours, pipelined:
   intake with the writer thread running, timed until ``stop()`` has flushed everything.
2. The same with a real ``oxigraph serve`` (raw: one Graph Store POST of everything).
3. The seed's architecture rebuilt: per vector one committed SQLite INSERT and one SPARQL UPDATE to
   the server - on a sample, rates extrapolated.
4. Reads on a large store (embedded, on disk; loaded with the bulk loader to save time): where every
   vehicle is now (the current-state pointer) and one vehicle's track in a 10-minute window (track
   buckets), with the unindexed alternatives once for comparison.
"""

from __future__ import annotations

import argparse
import math
import random
import shutil
import sqlite3
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import pyoxigraph as ox

from mtrr_kg import vocab
from mtrr_kg.model import StateVector
from mtrr_kg.queries import load_query, run_select
from mtrr_kg.store import rdfmap
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.oxigraph import OxigraphStore, bind
from mtrr_kg.store.writer import GraphWriter

RESULTS = Path(__file__).resolve().parent / "results" / "store.md"
T0 = datetime(2026, 3, 1, 8, 0, tzinfo=UTC)
VEHICLES = ("NTNU", "SAGA", "ALBA", "EXPL")
MISSION = "bench"
CHUNK = 500  # vectors per history commit


def synth(n: int, first: int = 0) -> list[StateVector]:
    """State vectors ``first`` to ``first + n`` of 4 vehicles reporting at 1 Hz each, on smooth tracks."""
    out = []
    for k in range(first, first + n):
        i, step = k % len(VEHICLES), k // len(VEHICLES)
        out.append(
            StateVector(
                vehicle=VEHICLES[i],
                time=T0 + timedelta(seconds=step, microseconds=1000 * i),
                lat=59.4 + 0.01 * i + 1e-5 * math.sin(step / 50),
                lon=10.5 + 1e-5 * step,
                depth=20.0 + 5 * math.sin(step / 300),
                altitude=10.0 - 2 * math.cos(step / 200),
                speed=1.5,
                heading=(step * 0.1) % 360,
                msg_id=f"{VEHICLES[i]}-{step}",
                battery=100.0 - step * 1e-4,
                salinity=34.0 + math.sin(step / 1000),
                temperature=6.0 + math.cos(step / 800),
            )
        )
    return out


def vehicle_iri(codename: str) -> str:
    return f"https://example.org/fleet/{codename}"


def nquads(vectors: list[StateVector]) -> str:
    graph = vocab.mission_graph(MISSION)
    mission = str(vocab.data_iri("mission", MISSION))
    return "".join(rdfmap.state_vector_nquads(v, vehicle_iri(v.vehicle), mission, graph) for v in vectors)


def timed(fn: Callable[[], object]) -> float:
    started = time.perf_counter()
    fn()
    return time.perf_counter() - started


# --- the write path ------------------------------------------------------------------------------
def intake(history: History, vectors: list[StateVector]) -> None:
    for i in range(0, len(vectors), CHUNK):
        history.append_state_vectors([(v, MISSION) for v in vectors[i : i + CHUNK]])


def ours_sequential(history: History, graph: GraphStore, vectors: list[StateVector]) -> tuple[float, float]:
    """(intake seconds, writer seconds): history alone, then the writer draining the journal."""
    writer = GraphWriter(history, graph, vehicle_iris=vehicle_iri, replay=False)
    t_intake = timed(lambda: intake(history, vectors))
    t_writer = timed(writer.flush)
    writer.stop()
    return t_intake, t_writer


def ours_pipelined(history: History, graph: GraphStore, vectors: list[StateVector]) -> float:
    """Seconds from the first intake to the writer thread's final flush."""
    writer = GraphWriter(history, graph, vehicle_iris=vehicle_iri, replay=False)
    started = time.perf_counter()
    writer.start()
    intake(history, vectors)
    writer.stop()
    return time.perf_counter() - started


def raw_bulk_load(path: Path, text: str) -> None:
    store = ox.Store(str(path))
    store.bulk_load(text, ox.RdfFormat.N_QUADS)
    store.flush()


def count_vectors(graph: GraphStore) -> int:
    rows = graph.select(f"SELECT (COUNT(?v) AS ?n) WHERE {{ GRAPH ?g {{ ?v a <{vocab.StateVector}> }} }}")
    return int(str(rows[0]["n"]))


def seed_architecture(server_http: str, folder: Path, vectors: list[StateVector]) -> float:
    """Seconds for the seed's path on ``vectors``: per vector one committed SQLite INSERT and one
    SPARQL UPDATE (INSERT DATA, keep-alive) to the server."""
    db = sqlite3.connect(folder / "seed.sqlite", isolation_level=None)
    db.execute("PRAGMA journal_mode=WAL")
    db.execute("PRAGMA synchronous=FULL")
    db.execute(
        "CREATE TABLE sv (vehicle TEXT, msg_id TEXT, time TEXT, lat REAL, lon REAL, depth REAL,"
        " altitude REAL, speed REAL, heading REAL, battery REAL, salinity REAL, temperature REAL,"
        " UNIQUE(vehicle, msg_id))"
    )
    graph = rdfmap.iri(vocab.mission_graph(MISSION))
    with httpx.Client(timeout=30.0) as client:
        started = time.perf_counter()
        for v in vectors:
            db.execute("BEGIN")
            db.execute(
                "INSERT INTO sv VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                (v.vehicle, v.msg_id, v.time.isoformat(), v.lat, v.lon, v.depth, v.altitude, v.speed,
                 v.heading, v.battery, v.salinity, v.temperature),
            )  # fmt: skip
            db.execute("COMMIT")
            triples = nquads([v]).replace(f" {graph} .\n", " .\n")
            response = client.post(
                f"{server_http}/update", data={"update": f"INSERT DATA {{ GRAPH {graph} {{\n{triples}}} }}"}
            )
            response.raise_for_status()
        elapsed = time.perf_counter() - started
    db.close()
    return elapsed


@contextmanager
def oxigraph_server(folder: Path) -> Iterator[Any]:
    from mtrr_kg.testing.servers import find_oxigraph, start_oxigraph

    binary = find_oxigraph()
    if binary is None:
        raise RuntimeError("the oxigraph server binary is not installed (pip install oxigraph)")
    folder.mkdir(parents=True)
    with start_oxigraph(binary, folder) as server:
        yield server


# --- reads on a large store ------------------------------------------------------------------------
def build_large_store(path: Path, n: int, compact: bool = False) -> None:
    """``n`` vectors bulk-loaded in chunks, plus each vehicle's codename and current-state pointer.

    ``compact``: then compact the whole store (``Store.optimize``). Why: a bulk load leaves RocksDB's
    levels unbalanced, and it goes on compacting them for minutes after the store is opened again,
    competing for the cores and slowing every read (measured at 1,000,000 vectors: the 10-minute
    track 100 ms on a fresh bulk load, 38 ms once compacted). A station's store grows by small
    transactions and is compacted as it goes; a benchmark of a station's reads wants that state."""
    store = ox.Store(str(path))
    chunk = 50_000
    latest: dict[str, StateVector] = {}
    for i in range(0, n, chunk):
        vectors = synth(min(chunk, n - i), i)
        store.bulk_load(nquads(vectors), ox.RdfFormat.N_QUADS)
        for v in vectors:
            latest[v.vehicle] = v
    fleet = rdfmap.iri(vocab.FLEET_GRAPH)
    lines = []
    for code, v in latest.items():
        node = rdfmap.iri(vocab.data_iri("sv", code, v.msg_id))
        lines.append(f"{rdfmap.iri(vehicle_iri(code))} {rdfmap.iri(vocab.currentState)} {node} {fleet} .\n")
        lines.append(
            f"{rdfmap.iri(vehicle_iri(code))} {rdfmap.iri(vocab.codename)} {rdfmap.string(code)} {fleet} .\n"
        )
    store.load("".join(lines), ox.RdfFormat.N_QUADS)
    store.flush()
    if compact:
        store.optimize()
    del store


def median_ms(fn: Callable[[], object], runs: int) -> float:
    fn()  # warm caches
    return statistics.median(timed(fn) for _ in range(runs)) * 1000.0


LATEST_BY_AGGREGATE = f"""PREFIX mtrr: <{vocab.MTRR_NS}>
SELECT ?vehicle (MAX(?time) AS ?latest)
WHERE {{ GRAPH ?g {{ ?v mtrr:reportedBy ?vehicle ; mtrr:time ?time }} }}
GROUP BY ?vehicle"""


def reads(path: Path, n: int, runs: int) -> dict[str, float]:
    graph = open_graph_store(f"oxigraph:{path}")
    out: dict[str, float] = {}
    try:
        rows = run_select(graph, "analyst/where-is-everyone")
        assert len(rows) == len(VEHICLES), rows
        out["pointer"] = median_ms(lambda: run_select(graph, "analyst/where-is-everyone"), runs)
        span = n // len(VEHICLES)  # seconds of track per vehicle
        rng = random.Random(7)
        windows = [T0 + timedelta(seconds=rng.randrange(0, max(1, span - 600))) for _ in range(runs)]
        sizes = []

        def track(start: datetime, name: str = "analyst/vehicle-track-10min") -> int:
            end = start + timedelta(minutes=10)
            first, *rest = rdfmap.track_buckets("NTNU", start, end)
            params: dict[str, object] = {"start": start, "end": end}
            if name.endswith("10min"):
                params |= {"firstBucket": first, "lastBucket": rest[-1] if rest else first}
            else:
                params["vehicle"] = vehicle_iri("NTNU")
            return len(run_select(graph, name, **params))

        track(windows[0])
        times = []
        for w in windows:
            started = time.perf_counter()
            sizes.append(track(w))
            times.append((time.perf_counter() - started) * 1000.0)
        out["track"] = statistics.median(times)
        # The engine alone (results left as pyoxigraph terms, no conversion to rdflib terms).
        query = load_query("analyst/vehicle-track-10min")
        engine: list[float] = []
        for w in windows:
            end = w + timedelta(minutes=10)
            buckets = rdfmap.track_buckets("NTNU", w, end)
            text = bind(
                query.text,
                query.bind(firstBucket=buckets[0], lastBucket=buckets[-1], start=w, end=end),
            )
            assert isinstance(graph, OxigraphStore)
            started = time.perf_counter()
            solutions = graph.store.query(text)
            assert isinstance(solutions, ox.QuerySolutions)
            list(solutions)
            engine.append((time.perf_counter() - started) * 1000.0)
        out["track_engine"] = statistics.median(engine)
        out["track_rows"] = statistics.median(sizes)
        out["track_unbucketed"] = timed(lambda: track(windows[0], "analyst/vehicle-track")) * 1000.0
        out["latest_aggregate"] = timed(lambda: graph.select(LATEST_BY_AGGREGATE)) * 1000.0
    finally:
        graph.close()
    return out


# --- the run ---------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="small sizes (a minute or so)")
    parser.add_argument("--vectors", type=int, help="state vectors for the write path (100,000)")
    parser.add_argument("--seed-sample", type=int, help="vectors for the seed architecture (5,000)")
    parser.add_argument("--read-vectors", type=int, help="vectors in the store for the reads (1,000,000)")
    parser.add_argument("--no-server", action="store_true", help="skip the Oxigraph server parts")
    parser.add_argument("--out", type=Path, default=RESULTS, help="where to write the Markdown results")
    args = parser.parse_args(argv)
    n = args.vectors or (10_000 if args.quick else 100_000)
    sample = min(n, args.seed_sample or (1_000 if args.quick else 5_000))
    n_read = args.read_vectors or (100_000 if args.quick else 1_000_000)
    root = Path(tempfile.mkdtemp(prefix="mtrr-bench-store-"))
    lines: list[str] = []

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    try:
        vectors = synth(n)
        t_gen = timed(lambda: nquads(vectors))
        text = nquads(vectors)
        triples = text.count("\n")
        kind = "quick" if args.quick else "full"
        say(f"# Store benchmark ({kind} run, {datetime.now(UTC):%Y-%m-%d %H:%M} UTC)")
        say()
        say(f"{n:,} state vectors of {len(VEHICLES)} vehicles, {triples / n:.0f} triples each;")
        say(f"history commits of {CHUNK} vectors (SQLite WAL, synchronous=FULL);")
        say(f"N-Quads text for the raw loads made beforehand in {t_gen:.2f} s.")
        say()
        rows: list[tuple[str, float]] = []

        t_raw = timed(lambda: raw_bulk_load(root / "raw", text))
        rows.append(("embedded: raw bulk load of the same triples (engine only)", n / t_raw))

        h = History(f"sqlite:///{root / 'seq.sqlite'}")
        g = open_graph_store(f"oxigraph:{root / 'seq-graph'}")
        t_in, t_wr = ours_sequential(h, g, vectors)
        assert count_vectors(g) == n
        g.close()
        h.close()
        rows.append(("history intake alone (durable commits)", n / t_in))
        rows.append(("embedded: writer alone, journal → graph", n / t_wr))

        h = History(f"sqlite:///{root / 'pipe.sqlite'}")
        g = open_graph_store(f"oxigraph:{root / 'pipe-graph'}")
        t_pipe = ours_pipelined(h, g, vectors)
        assert count_vectors(g) == n
        g.close()
        h.close()
        rows.append(("**embedded: ours end to end (intake + writer thread, durable)**", n / t_pipe))

        t_srv_raw = t_srv_pipe = t_seed = math.nan
        if not args.no_server:
            with oxigraph_server(root / "srv-raw") as server:
                remote = open_graph_store(f"{server.url}?timeout=900")
                t_srv_raw = timed(lambda: remote.load(text, "nquads"))
                remote.close()
            rows.append(("server: raw load, one Graph Store POST of everything", n / t_srv_raw))
            with oxigraph_server(root / "srv-ours") as server:
                h = History(f"sqlite:///{root / 'srv.sqlite'}")
                remote = open_graph_store(f"{server.url}?timeout=900")
                t_srv_pipe = ours_pipelined(h, remote, vectors)
                assert count_vectors(remote) == n
                remote.close()
                h.close()
            rows.append(("**server: ours end to end (intake + writer thread, durable)**", n / t_srv_pipe))
            with oxigraph_server(root / "srv-seed") as server:
                t_seed = seed_architecture(server.http, root, vectors[:sample])
            rows.append((f"seed architecture (sampled on {sample:,} vectors, extrapolated)", sample / t_seed))

        say("## Write path")
        say()
        say("| path | vectors/s |")
        say("|---|---:|")
        for name, rate in rows:
            say(f"| {name} | {rate:,.0f} |")
        say()
        table: list[tuple[str, str, str]] = [
            ("embedded, ours end to end (vectors/s)", f"{n / t_pipe:,.0f}", "≥ 10,000"),
            ("embedded, writer time / raw bulk load time", f"{t_wr / t_raw:.2f}×", "≤ 1.5×"),
            ("embedded, end-to-end time / raw bulk load time", f"{t_pipe / t_raw:.2f}×", ""),
        ]
        if not args.no_server:
            seed_rate = sample / t_seed
            table += [
                ("server, end-to-end time / raw load time", f"{t_srv_pipe / t_srv_raw:.2f}×", ""),
                (
                    "server, ours / seed architecture (same server)",
                    f"{n / t_srv_pipe / seed_rate:.1f}×",
                    "≥ 20×",
                ),
                ("embedded, ours / seed architecture", f"{n / t_pipe / seed_rate:.1f}×", "≥ 20×"),
                (f"seed architecture, extrapolated time for {n:,} vectors", f"{n / seed_rate:,.0f} s", ""),
            ]
        say("| ratio | value | target |")
        say("|---|---:|---:|")
        for cells in table:
            say("| " + " | ".join(cells) + " |")
        say()

        big = root / "big"
        t_build = timed(lambda: build_large_store(big, n_read))
        r = reads(big, n_read, runs=20)
        say(f"## Reads on {n_read:,} stored vectors (embedded, on disk; bulk-loaded in {t_build:.0f} s)")
        say()
        reads_table = [
            (
                "where every vehicle is now (`analyst/where-is-everyone`, pointer), median",
                r["pointer"],
                "≤ 5",
            ),
            (
                f"one vehicle's track in a 10-minute window (`analyst/vehicle-track-10min`, buckets),"
                f" median of 20 windows of {r['track_rows']:.0f} rows",
                r["track"],
                "≤ 50",
            ),
            ("the same, engine time alone (results left as pyoxigraph terms)", r["track_engine"], ""),
            (
                "for comparison: the same window without buckets (`analyst/vehicle-track`)",
                r["track_unbucketed"],
                "",
            ),
            ("for comparison: latest per vehicle by GROUP BY/MAX", r["latest_aggregate"], ""),
        ]
        say("| query | ms | target |")
        say("|---|---:|---:|")
        for name, ms, target in reads_table:
            say(f"| {name} | {ms:.2f} | {target} |")
        say()
        say("The machine is shared (2 cores, other work running): rates vary between runs; the ratios")
        say("compare paths measured minutes apart in the same run.")
    finally:
        shutil.rmtree(root, ignore_errors=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")  # what was measured, even on failure
        print(f"\nwritten to {args.out}")


if __name__ == "__main__":
    main(sys.argv[1:])
