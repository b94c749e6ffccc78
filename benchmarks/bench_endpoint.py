"""Endpoint benchmark: analysts on the live graph while the writer ingests (issue 16, item 6).

Run: ``python -m benchmarks.bench_endpoint [--quick] [--vectors N]`` (never part of ``make test``).
Writes ``benchmarks/results/endpoint.md``. In one process, as in ``mtrr serve``: an embedded store on
disk holding N state vectors (default 1,000,000, bulk-loaded then compacted, as a station's store that
grew by transactions would be; ``--no-compact`` leaves it as loaded, ``--store-cache DIR`` keeps it
for the next run), the history + graph writer thread
ingesting new vectors, and the SPARQL endpoint on uvicorn (its own thread) reading the same store.

1. **Round trips** over HTTP (keep-alive client, one at a time) while the writer ingests 1,000
   vectors/s: ``/queries/analyst/where-is-everyone`` and a 10-minute track
   (``/queries/analyst/vehicle-track-10min``, random windows), p50 and p99.
2. **Ingest rate** (vectors per second from the first history commit to the writer's final flush, as
   fast as it goes) alone, and with 10 analysts querying in a loop (both queries, alternately; the
   analysts are threads of another process, as other programs would be).

Targets (issue 16): where-is-everyone ≤ 10 ms, 10-minute track ≤ 50 ms, ingest slowed by ≤ 10 %.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import httpx
import psutil

from benchmarks.bench_store import CHUNK, MISSION, VEHICLES, build_large_store, synth, vehicle_iri
from benchmarks.endpoint_analysts import Analysts, round_trips
from mtrr_kg.store import rdfmap
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter
from mtrr_kg.web.server import WebContext, WebServer, WebSettings, create_app

RESULTS = Path(__file__).resolve().parent / "results" / "endpoint.md"
RATE = 1_000  # vectors per second, paced, during the round-trip measurement


def percentile(samples: list[float], p: float) -> float:
    ordered = sorted(samples)
    return ordered[min(len(ordered) - 1, round(p / 100 * (len(ordered) - 1)))]


class Ingest:
    """The writer thread fed through the history: paced (``rate`` vectors/s) or as fast as it goes."""

    def __init__(self, history: History, graph: Any, first: int, station: Any = None) -> None:
        self.history = history
        self.writer = GraphWriter(history, graph, vehicle_iris=vehicle_iri, replay=False)
        if station is not None:  # the endpoint's admission control reads the station's writer
            station.writer = self.writer
        self.next = first
        self.stop = threading.Event()
        self.sent = 0

    def _batch(self, n: int) -> None:
        vectors = synth(n, self.next)
        self.next += n
        self.history.append_state_vectors([(v, MISSION) for v in vectors])
        self.sent += n

    def paced(self, rate: int) -> threading.Thread:
        def run() -> None:
            tick = 0.1
            per_tick = max(1, int(rate * tick))
            started = time.perf_counter()
            k = 0
            while not self.stop.is_set():
                self._batch(per_tick)
                k += 1
                delay = started + k * tick - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)

        thread = threading.Thread(target=run, daemon=True)
        self.writer.start()
        thread.start()
        return thread

    def burst(self, n: int) -> tuple[float, float, float]:
        """``n`` vectors flat out: (seconds until the history had them all, seconds until the graph
        had them all, seconds the writer's stop took after that).

        Why the graph's time stops before the writer's stop: the stop's checkpoint flushes RocksDB's
        memtable, which waits for the store's compaction; measured on 1,000,000 vectors
        (2026-12-24 14:58 UTC), it took 55–60 s in some bursts, with and without analysts, after
        every vector was in the graph: a measure of the store's compaction state, not of the
        ingest."""
        started = time.perf_counter()
        self.writer.start()
        for _ in range(0, n, CHUNK):
            self._batch(CHUNK)
        fed = time.perf_counter()
        while self.writer.pending > 0:
            time.sleep(0.005)
        in_graph = time.perf_counter()
        self.writer.stop()
        return fed - started, in_graph - started, time.perf_counter() - in_graph


def _role(name: str) -> str:
    if name.startswith("graph-writer"):
        return "graph writer"
    if name == "MainThread":
        return "feeder (main)"
    if name == "mtrr-http":
        return "HTTP event loop"
    if name.startswith("mtrr-sparql"):
        return "query workers"
    return "other (RocksDB, engine)"


class ThreadCpu:
    """CPU seconds (user + system) of this process's threads during a ``with`` block, by role: the
    graph writer, the feeder (the main thread: synthesizing vectors and committing them to the
    history), the HTTP event loops, the endpoint's query workers, and the rest (the engine's and
    RocksDB's own threads). Sampled every 0.2 s, so threads that end inside the block (the writer's)
    are counted up to their last sample."""

    def __init__(self) -> None:
        self.first: dict[int, float] = {}
        self.last: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cpu-sampler", daemon=True)

    def _sample(self) -> None:
        names = {t.native_id: t.name for t in threading.enumerate()}
        for t in psutil.Process().threads():
            cpu = t.user_time + t.system_time
            self.first.setdefault(t.id, 0.0 if self._started else cpu)
            name = names.get(t.id) or self.last.get(t.id, ("", 0.0))[0]
            self.last[t.id] = (name, cpu)

    def _run(self) -> None:
        while not self._stop.wait(0.2):
            self._sample()

    def __enter__(self) -> ThreadCpu:
        self._started = False
        self._sample()
        self._started = True
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self._sample()

    def by_role(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for tid, (name, cpu) in self.last.items():
            if name == "cpu-sampler":
                continue
            role = _role(name)
            out[role] = out.get(role, 0.0) + cpu - self.first.get(tid, 0.0)
        return out


@dataclass
class Run:
    """One flat-out burst: its rate (vectors/s until the graph had them all), its seconds, the
    history's rate (vectors/s until the history had them all), the writer's stop after it (s), the
    CPU of each thread role (s), the analysts' process CPU (s), and the phase its analysts'
    answers are tagged with."""

    rate: float
    seconds: float
    cpu: dict[str, float]
    analysts_cpu: float = 0.0
    phase: int = 0
    history_rate: float = 0.0
    stop_seconds: float = 0.0


@dataclass
class Bench:
    """The store, the history, the station-like holder of the writer, and where the ingest is."""

    history: History
    graph: Any
    station: Any
    first: int

    def burst(self, n: int, group: Analysts | None = None, phase: int = 0) -> Run:
        """``n`` vectors flat out, while ``group`` (if any) queries in a loop, answers tagged ``phase``."""
        ingest = Ingest(self.history, self.graph, self.first, self.station)
        c0 = 0.0
        if group is not None:
            group.activate(phase)
            c0 = group.cpu()
        with ThreadCpu() as cpu:
            fed, seconds, stop = ingest.burst(n)
        run = Run(n / seconds, seconds, cpu.by_role(), phase=phase, history_rate=n / fed, stop_seconds=stop)
        if group is not None:
            run.analysts_cpu = group.cpu() - c0
            group.pause()
        self.first = ingest.next
        return run

    def paced(self, seconds: float, group: Analysts, phase: int) -> None:
        """``seconds`` of the writer paced at RATE (the intake idle) while ``group`` queries."""
        ingest = Ingest(self.history, self.graph, self.first, self.station)
        feeder = ingest.paced(RATE)
        group.activate(phase)
        time.sleep(seconds)
        group.pause()
        ingest.stop.set()
        feeder.join()
        ingest.writer.stop()
        self.first = ingest.next


KINDS = ("alone", "without", "with")
IDLE_PHASE = 1


def ingest_rounds(bench: Bench, urls: dict[str, str], span_s: int, args: Any) -> dict[str, Any]:
    """The ingest rate alone and with analysts (on the server without, and with, admission
    control), in rounds alternating the three (each round in another order); the analysts of both
    servers are started once and query only during their runs. Then ``args.idle`` seconds of each
    group with the writer paced at RATE."""
    groups = {name: Analysts(urls[name], span_s, args.analysts, args.analyst_nice) for name in KINDS[1:]}
    for group in groups.values():  # warm up: connections made, every analyst answered
        group.activate(0)
    time.sleep(5)
    for group in groups.values():
        group.pause()
    runs: dict[str, list[Run]] = {kind: [] for kind in KINDS}
    during: dict[str, float] = dict.fromkeys(BURST_COUNTS, 0.0)  # the gate's counts during the bursts

    def counts() -> dict[str, float]:
        stats = httpx.get(urls["with"] + "/sparql/stats", timeout=10).json()
        return {key: float(stats[key]) for key in BURST_COUNTS}

    for k in range(args.rounds):
        for kind in KINDS[k % 3 :] + KINDS[: k % 3]:
            before = counts() if kind == "with" else {}
            run = bench.burst(args.burst, groups.get(kind), 10 * (k + 1) + KINDS.index(kind))
            if kind == "with":
                after = counts()
                for key in BURST_COUNTS:
                    during[key] += after[key] - before[key]
            runs[kind].append(run)
            print(f"(round {k + 1}: {kind} {run.rate:,.0f} vectors/s)", flush=True)
    for group in groups.values():
        bench.paced(args.idle, group, IDLE_PHASE)
    gate = httpx.get(urls["with"] + "/sparql/stats", timeout=10).json()
    records = {name: g.finish() for name, g in groups.items()}
    return {"runs": runs, "records": records, "gate": gate, "during": during}


#: The admission control's counts read before and after each burst with it (``GET /sparql/stats``).
BURST_COUNTS = (
    "admitted",
    "admitted_while_busy",
    "held_back",
    "cpu_seconds_while_busy",
    "cpu_seconds_while_idle",
)


def _answers_row(name: str, records: list[tuple[int, int, float]], phases: set[int], seconds: float) -> str:
    mine = [r for r in records if r[0] in phases]
    ok = [r[2] for r in mine if r[1] == 200]
    refused = sum(1 for r in mine if r[1] == 503)
    if not ok:
        return f"| {name} | 0 | – | – | – | {refused} |"
    return (
        f"| {name} | {len(ok):,} | {len(ok) / seconds:.1f} | {percentile(ok, 50):.0f} | "
        f"{percentile(ok, 95):.0f} | {refused} |"
    )


def ingest_report(result: dict[str, Any], args: Any) -> list[str]:
    runs: dict[str, list[Run]] = result["runs"]
    lines = [
        f"## Ingest rate, {args.burst:,} vectors flat out (history commits of {CHUNK}, writer thread), "
        f"{args.rounds} rounds alternating",
        "",
        "Vectors per second from the burst's start until the graph had every vector (history and "
        "graph); the history's own rate, and the writer's stop after it (its checkpoint flushes "
        "RocksDB, which may wait for the store's compaction), beside it.",
        "",
        "| run | vectors/s by round | median | vs alone | history's rate, median | writer's stop, max |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    median_alone = statistics.median(r.rate for r in runs["alone"])
    history_alone = statistics.median(r.history_rate for r in runs["alone"])
    for kind in KINDS:
        median = statistics.median(r.rate for r in runs[kind])
        history = statistics.median(r.history_rate for r in runs[kind])
        label = "alone" if kind == "alone" else f"{args.analysts} analysts, {kind} admission control"
        versus = "" if kind == "alone" else f"{100.0 * (median / median_alone - 1):+.1f} %"
        history_versus = "" if kind == "alone" else f" ({100.0 * (history / history_alone - 1):+.1f} %)"
        by_round = " / ".join(f"{r.rate:,.0f}" for r in runs[kind])
        stop = max(r.stop_seconds for r in runs[kind])
        cells = [label, by_round, f"{median:,.0f}", versus, f"{history:,.0f}{history_versus}"]
        cells.append(f"{stop:.1f} s")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Target: ingest slowed by ≤ 10 %.", ""]
    lines += ["### CPU per 1,000 vectors ingested, by thread (ms, median of the rounds)", ""]
    roles = sorted({role for kind in KINDS for r in runs[kind] for role in r.cpu})
    lines.append("| thread | " + " | ".join(KINDS) + " |")
    lines.append("|---|" + "---:|" * len(KINDS))
    for role in [*roles, "analysts' process"]:
        cells = []
        for kind in KINDS:
            values = [
                r.analysts_cpu if role == "analysts' process" else r.cpu.get(role, 0.0) for r in runs[kind]
            ]
            cells.append(f"{statistics.median(values) * 1e6 / args.burst:.0f}")
        lines.append(f"| {role} | " + " | ".join(cells) + " |")
    shares = []
    for kind in KINDS:
        share = [
            (r.cpu.get("query workers", 0.0) + r.cpu.get("HTTP event loop", 0.0) + r.analysts_cpu)
            / (sum(r.cpu.values()) + r.analysts_cpu)
            for r in runs[kind]
        ]
        shares.append(f"{100.0 * statistics.median(share):.1f} %")
    lines.append(
        "| **analysts' share** (workers + event loop + client, of all) | " + " | ".join(shares) + " |"
    )
    lines += [
        "",
        f'### The analysts\' answers (phase "idle": {args.idle:g} s with the writer at {RATE:,}/s)',
        "",
        "| endpoint, phase | answers | per s | p50 ms | p95 ms | 503 |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name in KINDS[1:]:
        records = result["records"][name]
        busy_s = sum(r.seconds for r in runs[name])
        lines.append(_answers_row(f"{name} admission, burst", records, {r.phase for r in runs[name]}, busy_s))
        lines.append(_answers_row(f"{name} admission, idle", records, {IDLE_PHASE}, args.idle))
    during = result["during"]
    lines += [
        "",
        f"During the {args.rounds} bursts with admission control: {during['admitted']:.0f} queries "
        f"admitted, {during['admitted_while_busy']:.0f} of them while the intake counted as busy, "
        f"{during['held_back']:.0f} held back; their evaluations' CPU: "
        f"{during['cpu_seconds_while_busy']:.2f} s admitted while busy, "
        f"{during['cpu_seconds_while_idle']:.2f} s admitted while idle (counted when they end).",
    ]
    gate = result["gate"]
    lines += ["", "Admission control's counts at the end (`GET /sparql/stats`): "]
    lines[-1] += ", ".join(f"{k} {v}" for k, v in gate.items()) + "."
    return lines


def round_trip_report(
    trips: dict[str, list[float]], achieved: float, gate: dict[str, Any], runs: int
) -> list[str]:
    where, track = trips["where"], trips["track"]
    w50, w99 = percentile(where, 50), percentile(where, 99)
    t50, t99 = percentile(track, 50), percentile(track, 99)
    track_name = f"analyst/vehicle-track-10min ({trips['track_rows'][0]:.0f} rows)"
    return [
        f"## Round trips over HTTP while the writer ingests {RATE:,} vectors/s (admission control on)",
        "",
        f"{runs} requests each, one at a time, keep-alive; {achieved:,.0f} vectors/s ingested meanwhile; "
        f"{gate['admitted_while_busy']} of {gate['admitted']} admitted while the intake counted as busy.",
        "",
        "| query | p50 ms | p99 ms | target |",
        "|---|---:|---:|---|",
        f"| analyst/where-is-everyone | {w50:.1f} | {w99:.1f} | ≤ 10 ms |",
        f"| {track_name} | {t50:.1f} | {t99:.1f} | ≤ 50 ms |",
        "",
    ]


def _servers(station: Any, gated: dict[str, Any]) -> dict[str, WebServer]:
    """The endpoint alone (the console needs a whole station, this benchmark a store), twice over the
    same store: with the admission control as configured, and without it."""
    servers: dict[str, WebServer] = {}
    for name, options in (("with", gated), ("without", {"sparql_admission": False})):
        settings = WebSettings()
        settings.options.update(options)
        ctx = WebContext(station, settings)
        servers[name] = WebServer(create_app(ctx, modules=("mtrr_kg.web.sparql",)), "127.0.0.1", 0)
        servers[name].start()
        for _ in range(100):
            try:
                httpx.get(servers[name].url + "/queries", timeout=1)
                break
            except httpx.TransportError:
                time.sleep(0.05)
    return servers


def _store_format() -> str:
    """A short digest of the code that decides the store's content (the synthetic vectors and their
    RDF mapping): a cached store built by other code is not reused."""
    import hashlib

    from benchmarks import bench_store

    digest = hashlib.sha256()
    for module in (bench_store, rdfmap):
        digest.update(Path(str(module.__file__)).read_bytes())
    return digest.hexdigest()[:12]


def prepared_store(target: Path, n: int, args: Any) -> str:
    """Build the store of ``n`` vectors at ``target`` (compacted unless ``args.no_compact``: see
    :func:`benchmarks.bench_store.build_large_store`), or copy it from ``args.store_cache`` where an
    earlier run left it; returns how it was made, for the report."""
    how = "bulk-loaded" if args.no_compact else "bulk-loaded, then compacted"
    if args.store_cache is None:
        t0 = time.perf_counter()
        build_large_store(target, n, compact=not args.no_compact)
        return f"{how} in {time.perf_counter() - t0:.0f} s"
    cached = args.store_cache / f"{n}-{'bulk' if args.no_compact else 'compacted'}-{_store_format()}"
    made = ""
    if not (cached / "CURRENT").exists():
        partial = cached.with_name(cached.name + ".partial")
        shutil.rmtree(partial, ignore_errors=True)
        t0 = time.perf_counter()
        build_large_store(partial, n, compact=not args.no_compact)
        partial.rename(cached)  # only a whole store is ever found in the cache
        made = f", built into the cache in {time.perf_counter() - t0:.0f} s"
    shutil.copytree(cached, target)
    return f"{how}, copied from {cached}{made}"


def _arguments(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="small sizes (a minute or so)")
    parser.add_argument("--vectors", type=int, help="vectors in the store (1,000,000)")
    parser.add_argument("--runs", type=int, help="round trips per query (300)")
    parser.add_argument("--burst", type=int, help="vectors per ingest-rate run (30,000)")
    parser.add_argument(
        "--rounds", type=int, default=3, help="rounds of alone / without / with admission (3)"
    )
    parser.add_argument(
        "--idle", type=float, default=10.0, help="seconds of analysts at 1,000 vectors/s (10)"
    )
    parser.add_argument("--analysts", type=int, default=10, help="analysts querying in a loop (10)")
    parser.add_argument("--busy-queries", type=int, help="the endpoint's --sparql-busy-queries")
    parser.add_argument("--busy-cpu", type=float, help="the endpoint's --sparql-busy-cpu")
    parser.add_argument("--busy-rate", type=float, help="the endpoint's --sparql-busy-rate")
    parser.add_argument("--busy-duty", type=float, help="the endpoint's --sparql-busy-duty")
    parser.add_argument(
        "--analyst-nice",
        type=int,
        default=0,
        help="CPU priority of the analysts' process (0; 19 leaves the cores to the server, as when the "
        "analysts are on machines of their own)",
    )
    parser.add_argument(
        "--no-compact",
        action="store_true",
        help="leave the store as the bulk load made it (RocksDB then compacts it during the run)",
    )
    parser.add_argument(
        "--store-cache",
        type=Path,
        help="folder keeping the built store between runs (copied for each run; built when absent)",
    )
    parser.add_argument("--out", type=Path, default=RESULTS, help="where to write the Markdown results")
    args = parser.parse_args(argv)
    args.vectors = args.vectors or (50_000 if args.quick else 1_000_000)
    args.runs = args.runs or (50 if args.quick else 300)
    args.burst = args.burst or (5_000 if args.quick else 30_000)
    return args


def main(argv: list[str] | None = None) -> None:
    args = _arguments(argv)
    n = args.vectors
    root = Path(tempfile.mkdtemp(prefix="mtrr-bench-endpoint-"))
    load_before = os.getloadavg()[0]
    started_at = datetime.now(UTC)
    gated: dict[str, Any] = {}
    if args.busy_queries is not None:
        gated["sparql_busy_queries"] = args.busy_queries
    if args.busy_cpu is not None:
        gated["sparql_busy_cpu"] = args.busy_cpu
    if args.busy_rate is not None:
        gated["sparql_busy_rate"] = args.busy_rate
    if args.busy_duty is not None:
        gated["sparql_busy_duty"] = args.busy_duty
    try:
        built = prepared_store(root / "graph", n, args)
        print(f"(store of {n:,} vectors {built})", flush=True)
        graph = open_graph_store(f"oxigraph:{root / 'graph'}")
        history = History(f"sqlite:///{root / 'history.sqlite'}")
        station = SimpleNamespace(graph=graph, writer=None, history=history)
        servers = _servers(station, gated)
        base = servers["with"].url
        span_s = n // len(VEHICLES)
        try:
            # 1. round trips while the writer ingests RATE vectors/s (admission control on)
            ingest = Ingest(history, graph, n, station)
            feeder = ingest.paced(RATE)
            t_rt = time.perf_counter()
            trips = round_trips(base, span_s, args.runs)
            t_rt = time.perf_counter() - t_rt
            ingest.stop.set()
            feeder.join()
            ingest.writer.stop()
            achieved = ingest.sent / t_rt
            gate_rt = httpx.get(base + "/sparql/stats", timeout=10).json()
            print(f"(round trips done in {t_rt:.0f} s)", flush=True)
            # 2. ingest rates
            bench = Bench(history, graph, station, ingest.next)
            result = ingest_rounds(bench, {name: s.url for name, s in servers.items()}, span_s, args)
        finally:
            for server in servers.values():
                server.stop()
            history.close()
            graph.close()
        kind = "quick" if args.quick else "full"
        lines = [
            f"# Endpoint benchmark ({kind} run, {started_at:%Y-%m-%d %H:%M}–{datetime.now(UTC):%H:%M} UTC)",
            "",
            f"Embedded store with {n:,} state vectors of {len(VEHICLES)} vehicles ({built}); endpoint "
            "on uvicorn in the same process as the history + graph writer. "
            f"Admission control: {gated or 'defaults'}; analysts' process at nice {args.analyst_nice}.",
            "",
            *round_trip_report(trips, achieved, gate_rt, args.runs),
            *ingest_report(result, args),
            "",
            f"Machine load average: {load_before:.1f} at the start, {os.getloadavg()[0]:.1f} at the end "
            f"({os.cpu_count()} CPUs).",
        ]
        print("\n".join(lines), flush=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
