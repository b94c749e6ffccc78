"""The analysts of the endpoint benchmark (``benchmarks/bench_endpoint.py``): their two requests,
the round trips one at a time, and a group querying in a loop from another process (analysts are
other programs)."""

from __future__ import annotations

import json
import multiprocessing
import os
import random
import shutil
import statistics
import tempfile
import threading
import time
from datetime import timedelta
from pathlib import Path
from typing import Any

import httpx
import psutil

from benchmarks.bench_store import T0
from mtrr_kg.store import rdfmap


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


def _analyst_loop(base: str, span_s: int, n: int, shared: dict[str, Any], out: str, nice: int) -> None:
    """In its own process (analysts are other programs): ``n`` threads querying in a loop while
    ``shared["active"]`` is set, at CPU priority ``nice`` (analysts run on their own machines; on this
    one their client's own CPU would otherwise be counted as the server's cost). Each answer's (phase
    when it was asked, status, latency ms) is written to ``out`` as JSON at the end; a 503 (held back
    past the timeout) is counted, not raised."""
    if nice:
        os.nice(nice)
    records: list[tuple[int, int, float]] = []
    lock = threading.Lock()
    stop, active, phase, inflight = shared["stop"], shared["active"], shared["phase"], shared["inflight"]

    def ask(client: httpx.Client, url: str, params: dict[str, str]) -> None:
        with inflight.get_lock():
            inflight.value += 1
        asked = phase.value
        started = time.perf_counter()
        try:
            response = client.get(url, params=params)
        finally:
            with inflight.get_lock():
                inflight.value -= 1
        elapsed = (time.perf_counter() - started) * 1000.0
        if response.status_code not in (200, 503):  # say why, not only that it failed
            raise RuntimeError(f"{url}: {response.status_code} {response.text[:500]}")
        with lock:
            records.append((asked, response.status_code, elapsed))

    def loop(k: int) -> None:
        rng = random.Random(k)
        with httpx.Client(timeout=120) as client:
            while not stop.is_set():
                if not active.value:
                    time.sleep(0.01)
                    continue
                for url, params in analyst_requests(base, span_s, rng):
                    ask(client, url, params)

    threads = [threading.Thread(target=loop, args=(k,), daemon=True) for k in range(n)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    Path(out).write_text(json.dumps(records), encoding="utf-8")


class Analysts:
    """``n`` analysts in another process (at CPU priority ``nice``) querying ``base`` while active;
    each answer is tagged with the phase number set when it was asked."""

    def __init__(self, base: str, span_s: int, n: int, nice: int = 0) -> None:
        context = multiprocessing.get_context("spawn")
        self.shared: dict[str, Any] = {
            "stop": context.Event(),
            "active": context.Value("b", 0),
            "phase": context.Value("i", 0),
            "inflight": context.Value("i", 0),
        }
        self.folder = Path(tempfile.mkdtemp(prefix="mtrr-analysts-"))
        self.process = context.Process(
            target=_analyst_loop,
            args=(base, span_s, n, self.shared, str(self.folder / "answers.json"), nice),
            daemon=True,
        )
        self.process.start()

    def activate(self, phase: int) -> None:
        self.shared["phase"].value = phase
        self.shared["active"].value = 1

    def pause(self) -> None:
        """Stop asking, and wait for the answers still in flight."""
        self.shared["active"].value = 0
        deadline = time.monotonic() + 180
        while self.shared["inflight"].value > 0:
            if not self.process.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the analysts' process stopped, or an answer never came")
            time.sleep(0.01)

    def cpu(self) -> float:
        times = psutil.Process(self.process.pid).cpu_times()
        return float(times.user + times.system)

    def finish(self) -> list[tuple[int, int, float]]:
        self.shared["stop"].set()
        self.process.join(timeout=120)
        text = (self.folder / "answers.json").read_text(encoding="utf-8")
        shutil.rmtree(self.folder, ignore_errors=True)
        return [(int(a), int(b), float(c)) for a, b, c in json.loads(text)]
