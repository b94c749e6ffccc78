"""State-vector intake through the real broker (issue 20, item 6a and 6b), side by side in one run.

    python -m benchmarks.bench_broker [--quick] [--vectors N] [--seed-vectors N] [--fleets 100,1000]

On a private Mosquitto (mtrr_kg/testing/mosquitto.py: 127.0.0.1, a free port, ``max_inflight_messages 100``):

- **ours**: ``mtrr serve`` in its own process with its defaults (embedded graph on disk, SQLite
  history, HTTP on, the event rules every second), ``--accept-unregistered`` so that the simulated
  vehicles' vectors are stored; the rate is the growth of the ``state_vectors`` table of its history,
  read from the file every 50 ms, from the first row to the last.
- **bare**: a bare paho subscriber (its own process, MQTT v5, automatic acknowledgements) counting the
  same messages: what the broker and the transport deliver at most (the transport's limit).
- **seed**: the seed's architecture (:mod:`benchmarks.seed_arch`: per vector one committed SQLite
  INSERT and one SPARQL UPDATE to a private ``oxigraph serve``) behind a paho subscriber.

Each run gets a fresh broker session and a fresh data folder. The vehicles are
:class:`~mtrr_kg.sim.SimFleet` (100 or 1,000 of them), in a separate process: their vectors are made
by the simulator just before the run (wall-clock stamps), then published as fast as the broker takes
them by one MQTT connection (client in-flight window 1,000: one connection standing for many vehicles).
QoS 0 and QoS 1 (the QoS of both the publication and ``--state-qos``). CPU seconds of each process
(psutil) say where the time goes. Results: ``benchmarks/results/broker.json`` and ``broker.md``
(quick runs: ``$TMPDIR/mtrr-bench-quick/``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import psutil

from mtrr_kg.model import Vehicle

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
STATE = "mtrr/vehicles/+/state"


# --- the vehicles -----------------------------------------------------------------------------------
def make_vectors(vehicles: int, total: int, prefix: str) -> list[tuple[str, bytes]]:
    """``total`` state vectors (topic, payload) of ``vehicles`` simulated vehicles, round robin."""
    from mtrr_kg.sim import SimFleet
    from mtrr_kg.transport import InProcessBus

    bus = InProcessBus()
    records = [Vehicle(f"f:{prefix}{i}", f"{prefix}{i}", "AUV", max_depth=50.0) for i in range(vehicles)]
    fleet = SimFleet(bus, records, seed=1, log_state_vectors=True)  # live: wall-clock stamps
    while len(bus.messages(STATE)) < total:
        fleet.step(1.0)
    return bus.messages(STATE)[:total]


def _publisher(
    url: str, vehicles: int, total: int, qos: int, prefix: str, ready: Any, go: Any, out: Any
) -> None:
    """Process: make the vectors, wait for ``go``, publish them all, wait for the broker's PUBACKs."""
    import paho.mqtt.client as paho
    from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion

    messages = make_vectors(vehicles, total, prefix)
    client = paho.Client(
        CallbackAPIVersion.VERSION2, client_id=f"bench-fleet-{prefix}", protocol=MQTTProtocolVersion.MQTTv5
    )
    client.max_inflight_messages_set(1000)
    client.max_queued_messages_set(0)
    host, port = url.removeprefix("mqtt://").split(":")
    client.connect(host, int(port))
    client.loop_start()
    ready.set()
    go.wait(120)
    cpu0 = sum(os.times()[:2])  # publishing only, not making the vectors
    start = time.perf_counter()
    infos = [client.publish(topic, payload, qos=qos) for topic, payload in messages]
    for info in infos:
        info.wait_for_publish(120)
    elapsed = time.perf_counter() - start
    client.disconnect()
    client.loop_stop()
    out.put({"sent": len(messages), "send_s": elapsed, "cpu_s": sum(os.times()[:2]) - cpu0})


def _bare(url: str, qos: int, total: int, ready: Any, out: Any) -> None:
    """Process: a bare paho subscriber counting state vectors until ``total`` or 5 s of silence."""
    import paho.mqtt.client as paho
    from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion

    seen = {"n": 0, "first": 0.0, "last": 0.0}

    def on_message(client: Any, userdata: Any, message: Any) -> None:
        now = time.perf_counter()
        if seen["n"] == 0:
            seen["first"] = now
        seen["n"] += 1
        seen["last"] = now

    import threading

    subscribed = threading.Event()
    client = paho.Client(
        CallbackAPIVersion.VERSION2, client_id=f"bench-bare-q{qos}", protocol=MQTTProtocolVersion.MQTTv5
    )
    client.on_message = on_message
    client.on_subscribe = lambda *args: subscribed.set()
    host, port = url.removeprefix("mqtt://").split(":")
    client.connect(host, int(port))
    client.subscribe(STATE, qos=qos)
    client.loop_start()
    # The SUBACK, not a fixed sleep: on a loaded machine 0.5 s was sometimes too short, and a
    # publisher that starts before the subscription is in place is counted as 0 received.
    if not subscribed.wait(30):
        raise RuntimeError("the bare subscriber's subscription was not acknowledged within 30 s")
    cpu0 = sum(os.times()[:2])  # from here: not the imports and the connection
    ready.set()
    _wait_count(lambda: int(seen["n"]), total)
    client.disconnect()
    client.loop_stop()
    out.put(
        {"received": seen["n"], "span_s": seen["last"] - seen["first"], "cpu_s": sum(os.times()[:2]) - cpu0}
    )


def _seed(url: str, qos: int, total: int, server_http: str, folder: str, ready: Any, out: Any) -> None:
    """Process: the seed's architecture behind a paho subscriber (acknowledged after each store)."""
    import paho.mqtt.client as paho
    from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion

    from benchmarks.seed_arch import SeedArchitecture
    from mtrr_kg import protocol

    seed = SeedArchitecture(server_http, Path(folder))
    seen = {"n": 0, "first": 0.0, "last": 0.0}

    def on_message(client: Any, userdata: Any, message: Any) -> None:
        if seen["n"] == 0:
            seen["first"] = time.perf_counter()
        seed.state_vector(protocol.parse_state_vector(message.topic, message.payload), "bench")
        seen["n"] += 1
        seen["last"] = time.perf_counter()

    client = paho.Client(
        CallbackAPIVersion.VERSION2, client_id="bench-seed", protocol=MQTTProtocolVersion.MQTTv5
    )
    client.on_message = on_message
    host, port = url.removeprefix("mqtt://").split(":")
    client.connect(host, int(port))
    client.subscribe(STATE, qos=qos)
    # The network loop on this thread: sqlite3 objects stay on the thread that made them.
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        client.loop(0.05)
    cpu0 = sum(os.times()[:2])  # from here: not the imports and the connection
    ready.set()
    _wait_count(lambda: int(seen["n"]), total, pump=lambda: client.loop(0.05))
    client.disconnect()
    t = seed.times
    seed.close()
    out.put(
        {
            "received": seen["n"],
            "span_s": seen["last"] - seen["first"],
            "cpu_s": sum(os.times()[:2]) - cpu0,
            "db_ms_per_vector": t.sv_db_ms / max(t.vectors, 1),
            "graph_ms_per_vector": (t.sv_graph_ms + t.salinity_ms) / max(t.vectors, 1),
        }
    )


def _wait_count(
    count: Any, total: int, idle: float = 5.0, limit: float = 600.0, pump: Any = None, first: float = 120.0
) -> None:
    """Until ``count()`` reaches ``total`` or stops growing for ``idle`` seconds once it has started
    (``first`` seconds for the first message: the publisher makes its vectors after this subscriber
    is ready, which took over 5 s on a loaded machine and was then counted as 0 received; ``pump()``
    in place of a 50 ms sleep: a network loop run on the caller's thread)."""
    last, since, start = 0, time.monotonic(), time.monotonic()
    while time.monotonic() - start < limit:
        n = count()
        if n >= total:
            return
        if n != last:
            last, since = n, time.monotonic()
        elif time.monotonic() - since > (idle if n else first):
            return
        if pump is None:
            time.sleep(0.05)
        else:
            pump()


# --- one run ------------------------------------------------------------------------------------------
def _cpu(proc: psutil.Process) -> float:
    try:
        t = proc.cpu_times()
        return float(t.user + t.system)
    except psutil.Error:
        return 0.0


@contextmanager
def _serve(url: str, data: Path, qos: int, tag: str) -> Iterator[subprocess.Popen[bytes]]:
    from mtrr_kg.testing.network import free_port

    data.mkdir(parents=True)
    log = data / "serve.log"
    env = {**os.environ, "PYTHONPATH": str(REPO), "MTRR_DATA": str(data)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "mtrr_kg", "serve", "--broker", url, "--data", str(data),
         "--client-id", f"bench-serve-{tag}", "--http", f"127.0.0.1:{free_port()}",
         "--accept-unregistered", "--state-qos", str(qos)],
        env=env, stdout=subprocess.DEVNULL, stderr=log.open("wb"),
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while b"ready on" not in log.read_bytes():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"mtrr serve did not start:\n{log.read_text()[-2000:]}")
        time.sleep(0.05)
    spy = _profiler(proc.pid, data / f"profile-{tag}.txt")
    try:
        yield proc
    finally:
        if spy is not None:
            _thread_cpu(proc.pid, data / f"threads-{tag}.txt")
            spy.send_signal(signal.SIGINT)  # py-spy writes its samples on SIGINT
            spy.wait(60)
        proc.terminate()
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _profiler(pid: int, path: Path) -> subprocess.Popen[bytes] | None:
    """With ``MTRR_BENCH_PROFILE=<folder>``: py-spy (installed by hand, not a dependency) sampling
    ``mtrr serve`` for the run, its collapsed stacks written there; None otherwise. With
    ``MTRR_BENCH_PROFILE_GIL=1`` too, only the thread holding the GIL is sampled (py-spy ``--gil``):
    the samples, against the rate and the run's span, say how much of the time the GIL was held."""
    folder = os.environ.get("MTRR_BENCH_PROFILE")
    if not folder:
        return None
    target = Path(folder) / path.name
    target.parent.mkdir(parents=True, exist_ok=True)
    spy = Path(sys.executable).with_name("py-spy")
    cmd = [str(spy), "record", "--pid", str(pid), "--rate", "250", "--format", "raw", "--nonblocking",
           "--threads", "-o", str(target)]  # fmt: skip
    if os.environ.get("MTRR_BENCH_PROFILE_GIL") == "1":
        cmd.append("--gil")
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _thread_cpu(pid: int, path: Path) -> None:
    """CPU seconds of each thread of ``pid`` (native ones too: RocksDB's), beside the profile."""
    lines = []
    for t in psutil.Process(pid).threads():
        try:
            comm = Path(f"/proc/{pid}/task/{t.id}/comm").read_text().strip()
        except OSError:
            comm = "?"
        lines.append(f"{t.user_time + t.system_time:8.2f} {t.id} {comm}")
    target = Path(os.environ["MTRR_BENCH_PROFILE"]) / path.name
    target.write_text("\n".join(sorted(lines, reverse=True)) + "\n")


def _rows(db: Path) -> int:
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as c:
            return int(c.execute("SELECT count(*) FROM state_vectors").fetchone()[0])
    except sqlite3.Error:
        return 0


def _watch_rows(db: Path, total: int) -> dict[str, float]:
    """Poll the history until ``total`` rows or 5 s without growth: (rows, first → last span).

    The span starts at the last poll that saw no row (the first rows came after it), so it is never
    shorter than one poll, and the rate it gives is a lower bound: a small run committed in one group
    between two polls used to measure a span of 0 (and a rate of 0)."""
    first = last = 0.0
    n = prev = 0
    since = start = time.monotonic()
    before = time.perf_counter()
    while time.monotonic() - start < 600:
        n = _rows(db)
        now = time.perf_counter()
        if n and not first:
            first = before
        before = now
        if n != prev:
            prev, last, since = n, now, time.monotonic()
        if n >= total or time.monotonic() - since > 5:
            break
        time.sleep(0.05)
    return {"received": n, "span_s": last - first}


_COUNT = "SELECT (COUNT(?s) AS ?n) WHERE { GRAPH ?g { ?s a <https://w3id.org/mtrr#StateVector> } }"


def _graph_lag(http: str, rows: int, limit: float = 120.0) -> float:
    """Seconds from the last history row to the graph holding as many state vectors (the SPARQL
    endpoint of ``mtrr serve``, polled every 50 ms); ``limit`` if it never does."""
    import httpx

    start = time.perf_counter()
    with httpx.Client(timeout=30) as client:
        while time.perf_counter() - start < limit:
            answer = client.get(f"{http}/sparql", params={"query": _COUNT, "format": "json"})
            if answer.status_code == 200:
                n = int(answer.json()["results"]["bindings"][0]["n"]["value"])
                if n >= rows:
                    return time.perf_counter() - start
            time.sleep(0.05)
    return limit


def run(
    broker: Any, kind: str, vehicles: int, qos: int, total: int, folder: Path, extra: Any = None
) -> dict[str, Any]:
    """One publisher → one consumer (``ours``, ``bare`` or ``seed``) run; vectors/s and CPU s."""
    ctx = multiprocessing.get_context("spawn")
    ready, go, out = ctx.Event(), ctx.Event(), ctx.Queue()
    tag = f"{kind}-{vehicles}-q{qos}"
    prefix = f"{kind[0].upper()}{vehicles}Q{qos}V"
    publisher = ctx.Process(
        target=_publisher, args=(broker.url, vehicles, total, qos, prefix, ready, go, out)
    )
    broker_proc = psutil.Process(broker.process.pid)
    result: dict[str, Any] = {"kind": kind, "vehicles": vehicles, "qos": qos, "offered": total}
    if kind == "ours":
        with _serve(broker.url, folder / tag, qos, tag) as serve:
            publisher.start()
            ready.wait(120)
            serve_ps, cpu0, bcpu0 = psutil.Process(serve.pid), 0.0, _cpu(broker_proc)
            cpu0 = _cpu(serve_ps)
            go.set()
            got = _watch_rows(folder / tag / "history.sqlite", total)
            result["consumer_cpu_s"] = _cpu(serve_ps) - cpu0
            result["graph_lag_s"] = _graph_lag(
                (folder / tag / "http.url").read_text().strip(), int(got["received"])
            )
            result["broker_cpu_s"] = _cpu(broker_proc) - bcpu0
            result.update(got)
            result["publisher"] = out.get(timeout=120)
    else:
        sub_ready, sub_out = ctx.Event(), ctx.Queue()
        args: tuple[Any, ...] = (broker.url, qos, total, sub_ready, sub_out)
        if kind == "seed":
            (folder / tag).mkdir(parents=True)
            args = (broker.url, qos, total, extra.http, str(folder / tag), sub_ready, sub_out)
        consumer = ctx.Process(target=_bare if kind == "bare" else _seed, args=args)
        consumer.start()
        sub_ready.wait(60)
        publisher.start()
        ready.wait(120)
        graph = psutil.Process(extra.process.pid) if kind == "seed" else None
        bcpu0, gcpu0 = _cpu(broker_proc), _cpu(graph) if graph else 0.0
        go.set()
        got = sub_out.get(timeout=900)
        result["broker_cpu_s"] = _cpu(broker_proc) - bcpu0
        if graph is not None:  # the seed's graph is a server of its own: its CPU is the seed's too
            result["graph_server_cpu_s"] = _cpu(graph) - gcpu0
        result["consumer_cpu_s"] = got.pop("cpu_s")
        result.update(got)
        result["publisher"] = out.get(timeout=120)
        consumer.join(30)
    publisher.join(30)
    result["per_s"] = result["received"] / result["span_s"] if result["span_s"] > 0 else 0.0
    own = result["consumer_cpu_s"] + result.get("graph_server_cpu_s", 0.0)
    result["consumer_cpu_us_per_vector"] = own / max(result["received"], 1) * 1e6
    print(
        f"{kind:>4} {vehicles:>5} vehicles QoS {qos}: {result['received']:>6} of {total} in "
        f"{result['span_s']:.2f} s = {result['per_s']:,.0f} /s (consumer CPU "
        f"{result['consumer_cpu_us_per_vector']:.0f} µs/vector)",
        flush=True,
    )
    return result


# --- the report -----------------------------------------------------------------------------------------
def _table(results: list[dict[str, Any]]) -> list[str]:
    by = {(r["kind"], r["vehicles"], r["qos"]): r for r in results}
    lines = [
        "| vehicles | QoS | bare paho /s | ours /s | ours / bare | seed /s | ours / seed"
        " | CPU µs/vector: ours / seed | graph lag s | stored / offered |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for vehicles, qos in sorted({(r["vehicles"], r["qos"]) for r in results}):
        bare, ours, seed = (by.get((k, vehicles, qos)) for k in ("bare", "ours", "seed"))
        cells = [f"{vehicles:,}", str(qos)]
        cells.append(f"{bare['per_s']:,.0f}" if bare else "")
        cells.append(f"{ours['per_s']:,.0f}" if ours else "")
        cells.append(f"{ours['per_s'] / bare['per_s']:.2f}" if ours and bare and bare["per_s"] else "")
        cells.append(f"{seed['per_s']:,.0f}" if seed else "")
        cells.append(f"{ours['per_s'] / seed['per_s']:.1f}×" if ours and seed and seed["per_s"] else "")
        cpu = f"{ours['consumer_cpu_us_per_vector']:.0f}" if ours else ""
        cells.append(cpu + (f" / {seed['consumer_cpu_us_per_vector']:.0f}" if seed else ""))
        cells.append(f"{ours['graph_lag_s']:.2f}" if ours and "graph_lag_s" in ours else "")
        cells.append(f"{ours['received']:,} / {ours['offered']:,}" if ours else "")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def report(out: dict[str, Any]) -> str:
    lines = [
        "# State-vector intake through Mosquitto (issue 20, item 6a/6b)",
        "",
        f"Run {out['when']} on {out['machine']}; load average before the run {out['load_before']}, "
        f"after {out['load_after']}. `python -m benchmarks.bench_broker {' '.join(out['argv'])}`.",
        "",
        *_table(out["results"]),
        "",
        "ours = `mtrr serve` with its defaults (`--state-qos` as in the row; QoS 1 is acknowledged after the"
        " group commit), rows counted in its history; bare = a paho subscriber counting the same messages;"
        " seed = one committed SQLite INSERT + one SPARQL UPDATE (Oxigraph server) per vector. Publisher,"
        " broker and consumer share the machine's 2 cores.",
        "",
        "| run | consumer CPU s (seed: + its graph server) | broker CPU s | publisher send s"
        " | publisher CPU s |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in out["results"]:
        p = r["publisher"]
        lines.append(
            f"| {r['kind']} {r['vehicles']} QoS {r['qos']} "
            f"| {r['consumer_cpu_s'] + r.get('graph_server_cpu_s', 0.0):.2f} "
            f"| {r['broker_cpu_s']:.2f} | {p['send_s']:.2f} | {p['cpu_s']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def plot(out: dict[str, Any], path: Path) -> None:
    """Bars of vectors/s per fleet size and QoS: bare, ours, seed side by side (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = {(r["kind"], r["vehicles"], r["qos"]): r["per_s"] for r in out["results"]}
    groups = sorted({(r["vehicles"], r["qos"]) for r in out["results"]})
    fig, ax = plt.subplots(figsize=(7, 3.6))
    width = 0.27
    for i, kind in enumerate(("bare", "ours", "seed")):
        xs = [g + (i - 1) * width for g in range(len(groups))]
        ys = [by.get((kind, v, q), 0.0) for v, q in groups]
        ax.bar(
            xs,
            ys,
            width,
            label={"bare": "bare paho", "ours": "mtrr serve", "seed": "seed architecture"}[kind],
        )
    ax.axhline(10_000, color="grey", linestyle="--", linewidth=0.8, label="target 10,000 /s")
    ax.set_xticks(range(len(groups)), [f"{v:,} vehicles\nQoS {q}" for v, q in groups])
    ax.set_yscale("log")
    ax.set_ylabel("state vectors / s")
    ax.set_title(f"Intake through Mosquitto ({out['when']}, load {out['load_before'].split(' / ')[0]})")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_broker", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--quick", action="store_true", help="smoke run: 1,000 vectors, 100 vehicles")
    parser.add_argument("--vectors", type=int, default=30_000, help="vectors per run (ours and bare)")
    parser.add_argument("--seed-vectors", type=int, default=2_000, help="vectors per seed run (it is slow)")
    parser.add_argument("--fleets", default="100,1000", help="fleet sizes")
    parser.add_argument("--qos", default="0,1", help="QoS levels")
    parser.add_argument("--no-seed", action="store_true", help="skip the seed's architecture")
    parser.add_argument("--out", type=Path, default=None, help="results folder")
    args = parser.parse_args(argv or [])
    from mtrr_kg.testing.mosquitto import running_mosquitto

    if args.quick:
        args.vectors, args.seed_vectors, args.fleets = 1_000, 300, "100"
    out_dir = args.out or (
        Path(tempfile.gettempdir()) / "mtrr-bench-quick" if args.quick else HERE / "results"
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    fleets = [int(x) for x in args.fleets.split(",")]
    levels = [int(x) for x in args.qos.split(",")]
    results: list[dict[str, Any]] = []
    out: dict[str, Any] = {
        "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{os.cpu_count()} CPUs, {platform.platform()}, Python {platform.python_version()}",
        "load_before": " / ".join(f"{x:.2f}" for x in os.getloadavg()),
        "argv": argv or [],
        "results": results,
    }
    with tempfile.TemporaryDirectory() as tmp, running_mosquitto(Path(tmp)) as broker:
        for vehicles in fleets:
            for qos in levels:
                for kind in ("bare", "ours"):
                    results.append(run(broker, kind, vehicles, qos, args.vectors, Path(tmp)))
        if not args.no_seed:
            from benchmarks.bench_store import oxigraph_server

            for qos in levels:
                with oxigraph_server(Path(tmp) / f"oxigraph-q{qos}") as server:
                    results.append(run(broker, "seed", fleets[0], qos, args.seed_vectors, Path(tmp), server))
    out["load_after"] = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    (out_dir / "broker.json").write_text(json.dumps(out, indent=2) + "\n")
    (out_dir / "broker.md").write_text(report(out) + "\n![vectors/s](broker.png)\n")
    plot(out, out_dir / "broker.png")
    print(report(out))
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
