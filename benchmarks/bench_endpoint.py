"""Endpoint benchmark: analysts on the live graph while the writer ingests (issue 16, item 6).

Run: ``python -m benchmarks.bench_endpoint [--quick] [--vectors N]`` (never part of ``make test``).
Writes ``benchmarks/results/endpoint.md``. In one process, as in ``mtrr serve``: an embedded store on
disk holding N state vectors (default 1,000,000, bulk-loaded), the history + graph writer thread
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
import multiprocessing
import os
import random
import shutil
import statistics
import tempfile
import threading
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import httpx

from benchmarks.bench_store import CHUNK, MISSION, T0, VEHICLES, build_large_store, synth, vehicle_iri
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

    def __init__(self, history: History, graph: Any, first: int) -> None:
        self.history = history
        self.writer = GraphWriter(history, graph, vehicle_iris=vehicle_iri, replay=False)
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

    def burst(self, n: int) -> float:
        """Seconds to ingest ``n`` vectors flat out, writer thread included (to its final flush)."""
        started = time.perf_counter()
        self.writer.start()
        for _ in range(0, n, CHUNK):
            self._batch(CHUNK)
        self.writer.stop()
        return time.perf_counter() - started


def analyst_requests(base: str, span_s: int, rng: random.Random) -> list[tuple[str, dict[str, str]]]:
    """The two analyst requests: where-is-everyone, and NTNU's track in a random 10-minute window."""
    start = T0 + timedelta(seconds=rng.randrange(0, max(1, span_s - 600)))
    end = start + timedelta(minutes=10)
    buckets = rdfmap.track_buckets("NTNU", start, end)
    track = {
        "firstBucket": str(buckets[0]),
        "lastBucket": str(buckets[-1]),
        "start": start.isoformat(),
        "end": end.isoformat(),
    }
    return [
        (f"{base}/queries/analyst/where-is-everyone", {}),
        (f"{base}/queries/analyst/vehicle-track-10min", track),
    ]


def round_trips(base: str, span_s: int, runs: int) -> dict[str, list[float]]:
    rng = random.Random(7)
    out: dict[str, list[float]] = {"where": [], "track": []}
    rows: list[int] = []
    with httpx.Client(timeout=30) as client:
        for i in range(runs + 5):
            where, track = analyst_requests(base, span_s, rng)
            for key, (url, params) in (("where", where), ("track", track)):
                started = time.perf_counter()
                response = client.get(
                    url, params=params, headers={"Accept": "application/sparql-results+json"}
                )
                elapsed = (time.perf_counter() - started) * 1000.0
                response.raise_for_status()
                if key == "track":
                    rows.append(len(response.json()["results"]["bindings"]))
                if i >= 5:  # warm-up left out
                    out[key].append(elapsed)
    out["track_rows"] = [float(statistics.median(rows))]
    return out


def _analyst_loop(base: str, span_s: int, n: int, stop: Any, answers: Any, nice: int = 0) -> None:
    """In its own process (analysts are other programs): ``n`` threads querying in a loop, at CPU
    priority ``nice`` (analysts run on their own machines; on this one their client's own CPU would
    otherwise be counted as the server's cost)."""
    if nice:
        os.nice(nice)

    def loop(k: int) -> None:
        rng = random.Random(k)
        with httpx.Client(timeout=60) as client:
            while not stop.is_set():
                for url, params in analyst_requests(base, span_s, rng):
                    response = client.get(url, params=params)
                    if response.status_code != 200:  # say why, not only that it failed
                        raise RuntimeError(f"{url}: {response.status_code} {response.text[:500]}")
                    with answers.get_lock():
                        answers.value += 1

    threads = [threading.Thread(target=loop, args=(k,), daemon=True) for k in range(n)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()


def analysts(base: str, span_s: int, n: int, nice: int = 0) -> tuple[Any, Any, Any]:
    """Start ``n`` analysts in another process (at CPU priority ``nice``); returns (process, stop
    event, answer counter)."""
    context = multiprocessing.get_context("spawn")
    stop = context.Event()
    answers = context.Value("q", 0)
    process = context.Process(target=_analyst_loop, args=(base, span_s, n, stop, answers, nice), daemon=True)
    process.start()
    return process, stop, answers


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="small sizes (a minute or so)")
    parser.add_argument("--vectors", type=int, help="vectors in the store (1,000,000)")
    parser.add_argument("--runs", type=int, help="round trips per query (300)")
    parser.add_argument("--burst", type=int, help="vectors per ingest-rate run (30,000)")
    parser.add_argument("--analysts", type=int, default=10, help="analysts querying in a loop (10)")
    parser.add_argument(
        "--analyst-nice",
        type=int,
        default=0,
        help="CPU priority of the analysts' process (0; 19 leaves the cores to the server, as when the "
        "analysts are on machines of their own)",
    )
    parser.add_argument("--out", type=Path, default=RESULTS, help="where to write the Markdown results")
    args = parser.parse_args(argv)
    n = args.vectors or (50_000 if args.quick else 1_000_000)
    runs = args.runs or (50 if args.quick else 300)
    burst = args.burst or (5_000 if args.quick else 30_000)
    root = Path(tempfile.mkdtemp(prefix="mtrr-bench-endpoint-"))
    lines: list[str] = []

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    try:
        t0 = time.perf_counter()
        build_large_store(root / "graph", n)
        t_build = time.perf_counter() - t0
        print(f"(store of {n:,} vectors built in {t_build:.0f} s)", flush=True)
        graph = open_graph_store(f"oxigraph:{root / 'graph'}")
        history = History(f"sqlite:///{root / 'history.sqlite'}")
        ctx = WebContext(SimpleNamespace(graph=graph), WebSettings())  # type: ignore[arg-type]
        # The endpoint alone: the console needs a whole station, this benchmark a store.
        server = WebServer(create_app(ctx, modules=("mtrr_kg.web.sparql",)), "127.0.0.1", 0)
        server.start()
        base = server.url
        span_s = n // len(VEHICLES)
        try:
            for _ in range(100):
                try:
                    httpx.get(base + "/queries", timeout=1)
                    break
                except httpx.TransportError:
                    time.sleep(0.05)
            # 1. round trips while the writer ingests RATE vectors/s
            ingest = Ingest(history, graph, n)
            feeder = ingest.paced(RATE)
            t_rt = time.perf_counter()
            trips = round_trips(base, span_s, runs)
            t_rt = time.perf_counter() - t_rt
            ingest.stop.set()
            feeder.join()
            ingest.writer.stop()
            achieved = ingest.sent / t_rt
            print(f"(round trips done in {t_rt:.0f} s)", flush=True)
            # 2. ingest rate alone, then with analysts
            alone = Ingest(history, graph, ingest.next)
            t_alone = alone.burst(burst)
            print(f"(ingest alone: {burst / t_alone:,.0f} vectors/s)", flush=True)
            process, stop, answers = analysts(base, span_s, args.analysts, args.analyst_nice)
            deadline = time.monotonic() + 120
            while answers.value < args.analysts:  # every analyst is querying
                if not process.is_alive() or time.monotonic() > deadline:
                    raise RuntimeError("the analysts' process stopped before querying")
                time.sleep(0.1)
            loaded = Ingest(history, graph, alone.next)
            q0 = answers.value
            t_loaded = loaded.burst(burst)
            answered = answers.value - q0
            stop.set()
            process.join(timeout=60)
        finally:
            server.stop()
            history.close()
            graph.close()
        where, track = trips["where"], trips["track"]
        rate_alone, rate_loaded = burst / t_alone, burst / t_loaded
        slowdown = 100.0 * (1 - rate_loaded / rate_alone)
        kind = "quick" if args.quick else "full"
        say(f"# Endpoint benchmark ({kind} run, {datetime.now(UTC):%Y-%m-%d %H:%M} UTC)")
        say()
        say(
            f"Embedded store with {n:,} state vectors of {len(VEHICLES)} vehicles (bulk-loaded in "
            f"{t_build:.0f} s); endpoint on uvicorn in the same process as the history + graph writer."
        )
        say()
        say(f"## Round trips over HTTP while the writer ingests {RATE:,} vectors/s")
        say()
        say(f"{runs} requests each, one at a time, keep-alive; {achieved:,.0f} vectors/s ingested meanwhile.")
        say()
        say("| query | p50 ms | p99 ms | target |")
        say("|---|---:|---:|---|")
        w50, w99 = percentile(where, 50), percentile(where, 99)
        say(f"| analyst/where-is-everyone | {w50:.1f} | {w99:.1f} | ≤ 10 ms |")
        t50, t99 = percentile(track, 50), percentile(track, 99)
        track_name = f"analyst/vehicle-track-10min ({trips['track_rows'][0]:.0f} rows)"
        say(f"| {track_name} | {t50:.1f} | {t99:.1f} | ≤ 50 ms |")
        say()
        say(f"## Ingest rate, {burst:,} vectors flat out (history commits of {CHUNK}, writer thread)")
        say()
        say("| run | vectors/s |")
        say("|---|---:|")
        say(f"| alone | {rate_alone:,.0f} |")
        who = f"with {args.analysts} analysts querying in a loop ({answered:,} answers meanwhile)"
        say(f"| {who} | {rate_loaded:,.0f} |")
        say()
        say(f"Ingest slowed by {slowdown:.1f} % (target ≤ 10 %).")
        say()
        say(f"Machine load average during the run: {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs).")
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
