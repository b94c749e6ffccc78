"""The operator console's speed: update-to-screen latency, and its cost to the manager's intake.

Run with ``python -m benchmarks.bench_console`` from the repository root (``--quick`` for a smoke run).
A real ``mtrr serve`` (HTTP on, default options) runs on a private Mosquitto; a separate process plays
the vehicles with :class:`~mtrr_kg.transport.mqtt.MqttTransport`.

1. **Update-to-screen latency**: N vehicles publish a state vector each second (their ``time`` is the
   moment of publishing); headless Chromium shows the console, and the page records, for every
   vehicle event, the time from the vector's ``time`` to the animation frame that drew the marker at
   its new place (``window.mtrrConsole.latencies``: same machine, same clock). p50 / p95 / max at 4 and
   at 100 vehicles. The path measured: MQTT → manager intake (group commit, flushed every 50 ms) →
   observer hook → console state → SSE → browser → map.
2. **Intake with and without clients**: the vehicles flood ``--flood`` state vectors as fast as they
   can; the intake rate is the number stored in the history over the time it took (from the first
   publish to the last one committed). Measured alternately with no console client and with 5 open
   push-stream clients (another process), in the
   same ``mtrr serve``, ``--rounds`` times each; the medians are compared. The clients read every
   byte of every event at the lowest CPU priority (on a station the browsers run elsewhere: the cost
   measured is the server's, of feeding them).

3. **The console's CPU per vector**, in process (no broker, no browser; immune to a busy machine's
   scheduling): the console state taking committed vectors in batches of 200 (the hook's work), and
   the push stream's work per client (the batch's events picked and joined into one write).

Results go to ``benchmarks/results/console.md`` (and ``console.json``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sqlite3
import statistics
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "benchmarks" / "results"


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else float("nan")


def _vector(codename: str, i: int, lat: float, lon: float) -> dict[str, Any]:
    return {
        "vehicle": codename,
        "time": datetime.now(UTC).isoformat().replace("+00:00", "Z"),
        "lat": lat,
        "lon": lon,
        "depth": 5.0,
        "altitude": 20.0,
        "speed": 1.5,
        "heading": float(i % 360),
        "battery": 80.0,
        "msg_id": f"{codename}-{i}-{time.time_ns()}",
    }


def _vehicles(url: str, n: int, seconds: float, rate: float, flood: int, client: str) -> None:
    """Vehicle process: ``n`` vehicles at ``rate`` Hz for ``seconds`` (flood: ``flood`` vectors at once)."""
    from mtrr_kg import protocol
    from mtrr_kg.config import BrokerSettings
    from mtrr_kg.transport.mqtt import MqttTransport

    bus = MqttTransport(BrokerSettings(url=url), client_id=client, clean_start=True)
    bus.connect(10)
    names = [f"V{k:03d}" for k in range(n)]
    try:
        if flood:
            for i in range(flood):
                c = names[i % n]
                bus.publish(protocol.state_topic(c), _vector(c, i, 63.44 + (i % 97) * 1e-5, 10.35), qos=0)
            return
        start = time.monotonic()
        tick = 0
        while time.monotonic() - start < seconds:
            for k, c in enumerate(names):
                lat = 63.40 + (k // 10) * 0.01 + tick * 1e-5
                lon = 10.30 + (k % 10) * 0.01 + tick * 1e-5
                bus.publish(protocol.state_topic(c), _vector(c, tick, lat, lon), qos=0)
            tick += 1
            time.sleep(max(0.0, start + tick / rate - time.monotonic()))
    finally:
        time.sleep(0.5)  # let the last messages leave
        bus.close()


def _stream_clients(url: str, n: int, stop_file: str, counts: Any) -> None:
    """Client process: ``n`` push-stream readers (threads) that read every event, until ``stop_file``.

    They run at the lowest priority and only count what they read: on a station the browsers are on
    other machines, and what is measured is the server's cost of feeding them, not the clients' own."""
    import os

    import httpx

    os.nice(19)

    def read(k: int) -> None:
        with httpx.stream("GET", url + "/console/api/events", timeout=None) as response:
            for chunk in response.iter_raw():
                counts[k] += chunk.count(b"\ndata: ")
                if Path(stop_file).exists():
                    return

    threads = [threading.Thread(target=read, args=(k,), daemon=True) for k in range(n)]
    for t in threads:
        t.start()
    while not Path(stop_file).exists():
        time.sleep(0.1)


def _stored(db: Path) -> int:
    with sqlite3.connect(db, timeout=30) as conn:
        # max(id), not count(*): an index look-up, so polling does not slow the writer it measures
        return int(conn.execute("SELECT coalesce(max(id), 0) FROM state_vectors").fetchone()[0])


def latency(broker: Any, serve: Any, n: int, seconds: float) -> dict[str, float]:
    from mtrr_kg.testing.browser import chrome, marker_positions
    from mtrr_kg.testing.waiting import wait_for

    ctx = multiprocessing.get_context("spawn")
    stream: list[float] = []  # the same path up to the push stream, read here (no browser)
    intake: list[float] = []  # up to the console taking the committed vector (its "seen" stamp)
    stop = threading.Event()

    def listen() -> None:
        import httpx

        with httpx.stream("GET", serve.url + "/console/api/events", timeout=None) as response:
            kind = ""
            for line in response.iter_lines():
                if line.startswith("event:"):
                    kind = line[6:].strip()
                elif line.startswith("data:") and kind == "vehicle":
                    data = json.loads(line[5:])
                    stream.append(1000 * (time.time() - data["t"]))
                    intake.append(1000 * (data["seen"] - data["t"]))
                if stop.is_set():
                    return

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    with chrome() as web:
        web.get(serve.url + "/console/")
        wait_for(lambda: web.execute_script("return window.mtrrConsole.stats.snapshots"), 30, "the page")
        web.execute_script("window.mtrrConsole.latencies.length = 0")
        stream.clear()
        intake.clear()
        proc = ctx.Process(target=_vehicles, args=(broker.url, n, seconds, 1.0, 0, f"bench-lat-{n}"))
        proc.start()
        proc.join(seconds + 60)
        time.sleep(1.0)
        samples = [float(x) for x in web.execute_script("return window.mtrrConsole.latencies")]
        shown = len([c for c in marker_positions(web) if c.startswith("V")])
    stop.set()
    return {
        "intake_p50_ms": _percentile(intake, 0.50),
        "intake_p95_ms": _percentile(intake, 0.95),
        "stream_p50_ms": _percentile(stream, 0.50),
        "stream_p95_ms": _percentile(stream, 0.95),
        "vehicles": n,
        "seconds": seconds,
        "samples": len(samples),
        "on_map": shown,
        "p50_ms": _percentile(samples, 0.50),
        "p95_ms": _percentile(samples, 0.95),
        "max_ms": max(samples) if samples else float("nan"),
    }


def intake(broker: Any, serve: Any, flood: int, clients: int, tag: str) -> float:
    """Vectors per second stored while ``flood`` vectors arrive at once, with ``clients`` streams open."""
    ctx = multiprocessing.get_context("spawn")
    db = serve.data / "history.sqlite"
    stop = Path(tempfile.mkdtemp()) / "stop"
    readers = None
    counts = ctx.Array("l", max(1, clients))
    if clients:
        readers = ctx.Process(target=_stream_clients, args=(serve.url, clients, str(stop), counts))
        readers.start()
        time.sleep(2.0)  # connected and past their snapshots
    before = _stored(db)
    start = time.perf_counter()
    proc = ctx.Process(target=_vehicles, args=(broker.url, 100, 0, 0, flood, f"bench-flood-{tag}"))
    proc.start()
    last, last_change, done_at = before, time.perf_counter(), None
    while time.perf_counter() - last_change < 5.0:
        now = _stored(db)
        if now != last:
            last, last_change = now, time.perf_counter()
        if now - before >= flood:
            done_at = time.perf_counter()
            break
        time.sleep(0.05)
    proc.join(30)
    end = done_at or last_change
    stop.touch()
    if readers is not None:
        readers.join(10)
        if readers.is_alive():
            readers.kill()
        if min(counts[:clients]) == 0:
            raise RuntimeError("a push-stream client received nothing")
    stored = last - before if done_at is None else flood
    return stored / (end - start)


def feed_cost(n: int = 20000, batch: int = 200) -> dict[str, float]:
    """CPU microseconds per state vector: the console state's hook, and each client's stream."""
    from mtrr_kg.model import StateVector
    from mtrr_kg.web.console.state import ConsoleState

    t0 = datetime.now(UTC)
    vectors = [
        StateVector(f"V{i % 100:03d}", t0, 63.4, 10.3, 5.0, 20.0,
                    1.5, 90.0, f"m{i}", battery=80.0)
        for i in range(n)
    ]  # fmt: skip
    state = ConsoleState()
    hook = stream = 0.0
    for start in range(0, n, batch):
        seq = state.seq
        c0 = time.process_time()
        state.add_vectors(vectors[start : start + batch])
        c1 = time.process_time()
        b"".join(e.wire for e in state.events_after(seq) or [])
        c2 = time.process_time()
        hook, stream = hook + c1 - c0, stream + c2 - c1
    return {"hook_us": 1e6 * hook / n, "stream_us_per_client": 1e6 * stream / n}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_console", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="smoke run: short phases")
    parser.add_argument("--seconds", type=float, default=30.0, help="seconds of each latency phase")
    parser.add_argument("--flood", type=int, default=10000, help="state vectors of each intake phase")
    parser.add_argument("--rounds", type=int, default=3, help="intake phases with and without clients")
    args = parser.parse_args(argv)
    if args.quick:
        args.seconds, args.flood, args.rounds = 5.0, 2000, 1
    sys.path.insert(0, str(REPO))
    from mtrr_kg.testing.browser import ServeProcess
    from mtrr_kg.testing.mosquitto import running_mosquitto
    from mtrr_kg.testing.network import free_port

    out: dict[str, Any] = {"latency": [], "intake": {}, "cpu": feed_cost(2000 if args.quick else 20000)}
    print(
        f"console CPU per vector: {out['cpu']['hook_us']:.1f} µs in the hook, "
        f"{out['cpu']['stream_us_per_client']:.2f} µs per stream client",
        flush=True,
    )
    with tempfile.TemporaryDirectory() as tmp, running_mosquitto(Path(tmp)) as broker:
        # The benchmark's vehicles are synthetic codenames, in no fleet: accepted as announced.
        serve = ServeProcess(broker, Path(tmp) / "data", f"127.0.0.1:{free_port()}", "--accept-unregistered")
        try:
            for n in (4, 100):
                row = latency(broker, serve, n, args.seconds)
                print(
                    f"latency, {n} vehicles x 1 Hz: p50 {row['p50_ms']:.0f} ms, p95 {row['p95_ms']:.0f} ms, "
                    f"max {row['max_ms']:.0f} ms ({row['samples']} samples, {row['on_map']} on the map); "
                    f"push stream p50 {row['stream_p50_ms']:.0f} ms, p95 {row['stream_p95_ms']:.0f} ms; "
                    f"console hook p50 {row['intake_p50_ms']:.0f} ms, p95 {row['intake_p95_ms']:.0f} ms",
                    flush=True,
                )
                out["latency"].append(row)
            rates: dict[str, list[float]] = {"0 clients": [], "5 clients": []}
            for r in range(args.rounds):
                for clients in (0, 5):
                    rate = intake(broker, serve, args.flood, clients, f"{r}-{clients}")
                    rates[f"{clients} clients"].append(rate)
                    print(f"intake round {r + 1}, {clients} clients: {rate:,.0f} vectors/s", flush=True)
            base, loaded = (statistics.median(rates[k]) for k in ("0 clients", "5 clients"))
            out["intake"] = {
                "runs": rates,
                "median_0": base,
                "median_5": loaded,
                "slowdown": 1 - loaded / base,
            }
            print(f"intake median: {base:,.0f} vectors/s alone, {loaded:,.0f} with 5 clients "
                  f"({100 * (1 - loaded / base):+.1f} % slower)", flush=True)  # fmt: skip
        finally:
            serve.stop()
    if not args.quick:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "console.json").write_text(json.dumps(out, indent=2))
        (RESULTS / "console.md").write_text(_report(out, args))
    return out


def _runs(rates: list[float]) -> str:
    return ", ".join(f"{x:,.0f}" for x in rates)


def _report(out: dict[str, Any], args: argparse.Namespace) -> str:
    lines = [
        "# Operator console: update-to-screen latency and cost to the intake",
        "",
        f"`python -m benchmarks.bench_console` on {datetime.now(UTC):%Y-%m-%d} (shared 2-core machine; "
        "mtrr serve, Mosquitto, the vehicles and headless Chromium on the same cores).",
        "",
        "Latency from a vehicle publishing a state vector to the browser's map drawing it, and, to tell",
        "the shares apart, to a Python client of the push stream receiving it and to the console's hook",
        "taking it once committed by the manager's intake (the event's `seen` stamp):",
        "",
        "| vehicles × 1 Hz | samples | on map | p50 ms | p95 ms | max ms | stream p50/p95 | hook p50/p95 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in out["latency"]:
        lines.append(
            f"| {row['vehicles']} | {row['samples']} | {row['on_map']} | {row['p50_ms']:.0f} | "
            f"{row['p95_ms']:.0f} | {row['max_ms']:.0f} | "
            f"{row['stream_p50_ms']:.0f} / {row['stream_p95_ms']:.0f} | "
            f"{row['intake_p50_ms']:.0f} / {row['intake_p95_ms']:.0f} |"
        )
    i = out["intake"]
    lines += [
        "",
        f"Intake of {args.flood:,} state vectors flooded by 100 vehicles, {args.rounds} rounds each, "
        "alternating in the same `mtrr serve`:",
        "",
        "| console clients | runs (vectors/s) | median |",
        "|---|---|---|",
        f"| 0 | {_runs(i['runs']['0 clients'])} | {i['median_0']:,.0f} |",
        f"| 5 push streams | {_runs(i['runs']['5 clients'])} | {i['median_5']:,.0f} |",
        "",
        f"Slowdown with 5 clients: {100 * i['slowdown']:+.1f} % (target ≤ 10 %).",
        "",
        "CPU per state vector, in process (the console's own work, without scheduling noise): "
        f"{out['cpu']['hook_us']:.1f} µs in the hook (console state), "
        f"{out['cpu']['stream_us_per_client']:.2f} µs per push-stream client.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
