"""Scale: many vehicles reporting state at 1 Hz, and mission start on large plans.

Run: ``python -m benchmarks scale [--quick] [--span SECONDS]``. Writes ``benchmarks/results/scale.md``
and ``scale_*.png``.

Intake: 10, 100 and 1,000 simulated vehicles each send a state vector once a second, paced on the wall
clock (vehicle ``i`` at phase ``i/N`` of each second) for ``--span`` seconds, through the in-process bus
into a manager set up as ``mtrr serve`` runs it: embedded graph on disk, SQLite history (WAL,
synchronous=FULL), state vectors group-committed every 50 ms (``intake_batch`` high, ``flush_intake``
on a 50 ms tick), the graph writer in its own thread (batch 500, max delay 0.2 s, its defaults).
Vehicles and manager share one process (and the GIL), as in ``mtrr demo``.

- **latency** of a report: from its creation (the instant the simulated vehicle sends it, its
  scheduled time) to the return of the history commit that holds it (the report is durable and would
  be acknowledged). It includes the bus, parsing, and the wait for the 50 ms group commit.
- **sustained intake**: vectors committed per second of the span.
- **backlog**: journal entries the writer has not yet put in the graph (``writer.backlog``), sampled
  every second; "no growth" means its last samples are not above its early ones.
- **memory**: resident set size (psutil) every second.

Start: plans of 100 and 1,000 actions (``--plans 100,1000,10000`` adds the 10,000-action plan, which
takes minutes) over the four example vehicles (shape of :mod:`benchmarks.plans`), each started on a
fresh manager after a warm-up start, validation included.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path

import psutil

from benchmarks.plans import build_plan
from mtrr_kg import protocol
from mtrr_kg.manager import MissionManager
from mtrr_kg.plan import read_rdf
from mtrr_kg.resources import examples_dir
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.transport.inprocess import InProcessBus

RESULTS = Path(__file__).resolve().parent / "results"
TICK = 0.05  # the serve loop's intake flush interval (s)
T0 = datetime(2026, 3, 1, 8, 0, tzinfo=UTC)


@dataclass
class IntakeRun:
    vehicles: int
    span_s: float
    committed: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    samples: list[tuple[float, int, float]] = field(default_factory=list)  # (t, backlog, rss MiB)
    drain_s: float = 0.0  # after the span, until the writer had everything
    first_contact_s: float = 0.0  # one vector from each vehicle, before the span (see intake())

    def pct(self, q: float) -> float:
        xs = sorted(self.latencies_ms)
        return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")

    @property
    def rate(self) -> float:
        return self.committed / self.span_s


def intake(n_vehicles: int, span_s: float, folder: Path) -> IntakeRun:
    """Run ``n_vehicles`` at 1 Hz for ``span_s`` wall-clock seconds; see the module docstring."""
    graph = open_graph_store(f"oxigraph:{folder / 'graph'}")
    history = History(f"sqlite:///{folder / 'history.sqlite'}")
    bus = InProcessBus()
    bus.keep_log = False
    # Invented codenames, no fleet: accepted as announced vehicles (mtrr_kg/gate.py refuses them by default).
    manager = MissionManager(graph, history, bus, accept_unregistered=True)
    manager.intake_batch = 1_000_000  # group commit on the tick only
    manager.attach()
    writer = manager.writer
    writer.start()
    proc = psutil.Process()
    run = IntakeRun(n_vehicles, span_s)
    codes = [f"V{i:04d}" for i in range(n_vehicles)]
    topics = [protocol.state_topic(c) for c in codes]
    created: dict[str, float] = {}
    # First contact, outside the span: each new vehicle's first message makes it "available", which is
    # notified (one history commit each). Timed apart: a burst at start-up, not the steady state.
    t_first = time.perf_counter()
    for i, code in enumerate(codes):
        bus.publish(topics[i], _vector(code, -1.0, i, f"{code}-first"), qos=0)
    bus.pump()
    manager.flush_intake()
    run.first_contact_s = time.perf_counter() - t_first
    started = time.perf_counter()
    next_sample = 0.0
    sent = 0  # vectors emitted so far, in due order (second k, vehicle i → due k + i/N)
    total = int(span_s * n_vehicles)
    try:
        while True:
            now = time.perf_counter() - started
            batch: list[str] = []  # what this tick's commit will hold (every message is pumped)
            while sent < total:
                k, i = divmod(sent, n_vehicles)
                due = k + i / n_vehicles
                if due > now:
                    break
                msg_id = f"{codes[i]}-{k}"
                created[msg_id] = started + due
                batch.append(msg_id)
                bus.publish(topics[i], _vector(codes[i], due, i, msg_id), qos=0)
                sent += 1
            bus.pump()
            stored = manager.flush_intake()
            done = time.perf_counter()
            run.committed += stored
            run.latencies_ms.extend((done - created.pop(m)) * 1000.0 for m in batch)
            if now >= next_sample:
                run.samples.append((now, writer.backlog, proc.memory_info().rss / 2**20))
                next_sample += 1.0
            if sent >= total and now >= span_s:
                break
            left = TICK - (time.perf_counter() - started - now)
            if left > 0:
                time.sleep(left)
        t_drain = time.perf_counter()
        writer.stop()
        run.drain_s = time.perf_counter() - t_drain
    finally:
        manager.detach()
        manager.close()
        history.close()
        graph.close()
    return run


def capacity(n: int, folder: Path, top: int = 16) -> tuple[float, float, str]:
    """CPU ms per vector of the intake path (bus, parse, 50-vector group commits) and of the writer
    draining the same journal, each alone and flat out; plus a cProfile of the intake path."""
    import cProfile
    import io
    import pstats

    graph = open_graph_store(f"oxigraph:{folder / 'graph'}")
    history = History(f"sqlite:///{folder / 'history.sqlite'}")
    bus = InProcessBus()
    bus.keep_log = False
    manager = MissionManager(graph, history, bus, accept_unregistered=True)  # invented codenames
    manager.intake_batch = 1_000_000
    manager.attach()
    prof = cProfile.Profile()
    try:
        for i in range(1000):  # first contacts out of the way (see intake())
            code = f"V{i:04d}"
            bus.publish(protocol.state_topic(code), _vector(code, -1.0, i, f"{code}-first"), qos=0)
        bus.pump()
        manager.flush_intake()
        manager.writer.flush()
        c0 = time.process_time()
        prof.enable()
        for k in range(n):
            code = f"V{k % 1000:04d}"
            bus.publish(
                protocol.state_topic(code),
                {
                    "vehicle": code,
                    "time": protocol.format_time(T0 + timedelta(seconds=k // 1000, microseconds=k % 1000)),
                    "lat": 63.44,
                    "lon": 10.35,
                    "depth": 8.0,
                    "altitude": 20.0,
                    "speed": 1.5,
                    "heading": 90.0,
                    "msg_id": f"cap-{k}",
                },
                qos=0,
            )
            if k % 50 == 49:
                bus.pump()
                manager.flush_intake()
        bus.pump()
        manager.flush_intake()
        prof.disable()
        intake_ms = (time.process_time() - c0) * 1000.0 / n
        c1 = time.process_time()
        manager.writer.flush()
        writer_ms = (time.process_time() - c1) * 1000.0 / n
    finally:
        manager.detach()
        manager.close()
        history.close()
        graph.close()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(top)
    lines = [ln for ln in buf.getvalue().splitlines() if ln.strip()]
    return intake_ms, writer_ms, "\n".join(lines[-(top + 1) :])


def _vector(code: str, t: float, i: int, msg_id: str) -> dict[str, object]:
    return {
        "vehicle": code,
        "time": protocol.format_time(T0 + timedelta(seconds=t + 1.0)),
        "lat": 63.44 + 0.00001 * t,
        "lon": 10.35 + 0.0001 * (i % 500),
        "depth": 8.0,
        "altitude": 20.0,
        "speed": 1.5,
        "heading": 90.0,
        "msg_id": msg_id,
    }


@dataclass
class StartRun:
    actions: int
    ms: float
    laps: dict[str, float]


def start_large(n_actions: int, folder: Path) -> StartRun:
    """Start one plan of ``n_actions`` actions on a fresh manager (validation included)."""
    graph = open_graph_store(f"oxigraph:{folder / 'graph'}")
    history = History(f"sqlite:///{folder / 'history.sqlite'}")
    bus = InProcessBus()
    manager = MissionManager(graph, history, bus)
    manager.load_fleet(read_rdf(examples_dir() / "fleet.ttl"))
    high = max(12, n_actions // 4)
    plan, _ = build_plan(f"large-{n_actions}", high, n_actions - high, ["NTNU", "PORTO1", "PORTO2", "MAROB"])
    try:
        t0 = time.perf_counter()
        result = manager.start_mission(plan)
        ms = (time.perf_counter() - t0) * 1000.0
        if not result.accepted:
            raise SystemExit(f"large plan refused: {result.explain()[:2000]}")
        return StartRun(n_actions, ms, dict(result.timings))
    finally:
        manager.close()
        history.close()
        graph.close()


def plots(out: Path, runs: list[IntakeRun], starts: list[StartRun]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(15, 4.2))
    for r in runs:
        ts = [t for t, _, _ in r.samples]
        a1.plot(ts, [b for _, b, _ in r.samples], label=f"{r.vehicles} vehicles")
        a2.plot(ts, [m for _, _, m in r.samples], label=f"{r.vehicles} vehicles")
    a1.set_title("writer backlog (journal entries)")
    a2.set_title("resident memory (MiB)")
    for a in (a1, a2):
        a.set_xlabel("s")
        a.legend()
    xs = range(len(runs))
    a3.bar([x - 0.2 for x in xs], [r.pct(0.5) for r in runs], width=0.4, label="p50")
    a3.bar([x + 0.2 for x in xs], [r.pct(0.99) for r in runs], width=0.4, label="p99")
    a3.axhline(100, color="red", linestyle="--", label="target p99")
    a3.set_xticks(list(xs), [f"{r.vehicles}" for r in runs])
    a3.set_xlabel("vehicles at 1 Hz")
    a3.set_ylabel("creation → committed (ms)")
    a3.set_title("report latency")
    a3.legend()
    fig.tight_layout()
    fig.savefig(out / "scale_intake.png", dpi=110)
    plt.close(fig)
    if starts:
        fig, ax = plt.subplots(figsize=(6, 4.2))
        ax.plot([s.actions for s in starts], [s.ms / 1000 for s in starts], marker="o")
        ax.axhline(5, color="red", linestyle="--", label="target 5 s at 10,000")
        ax.set_xscale("log")
        ax.set_xlabel("actions in the plan")
        ax.set_ylabel("mission start (s)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "scale_start.png", dpi=110)
        plt.close(fig)


def _flat(samples: list[float]) -> tuple[float, float]:
    third = max(1, len(samples) // 3)
    return statistics.fmean(samples[:third]), statistics.fmean(samples[-third:])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="short spans, 10 and 100 vehicles, small plans")
    parser.add_argument("--span", type=float, help="seconds per fleet size (default 30; quick 3)")
    parser.add_argument("--sizes", type=str, help="comma-separated fleet sizes (default 10,100,1000)")
    parser.add_argument(
        "--plans", type=str, help="comma-separated plan sizes (default 100,1000; 10000 takes minutes)"
    )
    parser.add_argument("--out", type=Path, help="folder for the results (quick: a temp folder)")
    args = parser.parse_args(argv)
    args.out = args.out or (Path(tempfile.gettempdir()) / "mtrr-bench-quick" if args.quick else RESULTS)
    span = args.span or (3.0 if args.quick else 30.0)
    sizes = [int(x) for x in (args.sizes or ("10,100" if args.quick else "10,100,1000")).split(",")]
    plan_sizes = [int(x) for x in (args.plans or ("100" if args.quick else "100,1000")).split(",")]
    args.out.mkdir(parents=True, exist_ok=True)
    root = Path(tempfile.mkdtemp(prefix="mtrr-bench-scale-"))
    lines: list[str] = []

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    runs: list[IntakeRun] = []
    starts: list[StartRun] = []
    try:
        say(
            f"# Scale benchmark ({'quick' if args.quick else 'full'} run, "
            f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC)"
        )
        say()
        say(f"State vectors at 1 Hz per vehicle for {span:.0f} s of wall clock per fleet size; see the")
        say("module docstring of `benchmarks/scale.py` for the set-up and the definitions.")
        say()
        say("| vehicles | offered /s | committed /s | p50 ms | p99 ms | max ms | backlog first → last | "
            "RSS MiB first → last third | drain after span s | first contact s |")  # fmt: skip
        say("|---:|---:|---:|---:|---:|---:|---|---|---:|---:|")
        for n in sizes:
            sub = root / f"intake-{n}"
            sub.mkdir()
            r = intake(n, span, sub)
            runs.append(r)
            backlog = [float(b) for _, b, _ in r.samples]
            rss = [m for _, _, m in r.samples]
            b0, b1 = _flat(backlog)
            m0, m1 = _flat(rss)
            say(
                f"| {n:,} | {n:,} | {r.rate:,.0f} | {r.pct(0.5):.1f} | {r.pct(0.99):.1f} | "
                f"{max(r.latencies_ms):.1f} | {b0:,.0f} → {b1:,.0f} | {m0:,.0f} → {m1:,.0f} | "
                f"{r.drain_s:.2f} | {r.first_contact_s:.2f} |"
            )
        say()
        say("Backlog and memory: mean of the first and the last third of the per-second samples. First")
        say("contact: one vector from every vehicle before the span; each vehicle's first message is an")
        say("availability transition the manager notifies with one history commit of its own.")
        say()
        cap_dir = root / "capacity"
        cap_dir.mkdir()
        n_cap = 2_000 if args.quick else 10_000
        intake_ms, writer_ms, prof = capacity(n_cap, cap_dir)
        say(f"### Where the time goes: CPU per state vector, {n_cap:,} vectors flat out, no pacing")
        say()
        say("| path | CPU ms per vector | vectors/s one core could take |")
        say("|---|---:|---:|")
        say(f"| intake: bus, parse, 50-vector commits | {intake_ms:.3f} | {1000 / intake_ms:,.0f} |")
        say(f"| graph writer draining that journal | {writer_ms:.3f} | {1000 / writer_ms:,.0f} |")
        say()
        say("The intake path under cProfile, by own time (profiling inflates, the order is what counts):")
        say()
        say("```")
        say(prof)
        say("```")
        say()
        say(
            "## Mission start on large plans (validation included, fresh manager each, after a warm-up start)"
        )
        say()
        subs = ["validate", "store_plan", "store_vehicles", "parse_vehicles", "publish_first"]
        say("| actions | start ms | " + " | ".join(subs) + " |")
        say("|---:|---:|" + "---:|" * len(subs))
        warm = root / "start-warm"
        warm.mkdir()
        start_large(20, warm)  # load shapes and ontology once, as a running manager has
        for n in plan_sizes:
            sub = root / f"start-{n}"
            sub.mkdir()
            s = start_large(n, sub)
            starts.append(s)
            say(f"| {n:,} | {s.ms:,.0f} | " + " | ".join(f"{s.laps.get(k, 0):,.0f}" for k in subs) + " |")
        say()
        plots(args.out, runs, starts)
        say("Plots: `scale_intake.png` (backlog, memory, latency), `scale_start.png`.")
        (args.out / "scale.md").write_text("\n".join(lines) + "\n")
        (args.out / "scale.json").write_text(
            json.dumps(
                {
                    "intake": [
                        {
                            "vehicles": r.vehicles,
                            "rate": r.rate,
                            "p50_ms": r.pct(0.5),
                            "p99_ms": r.pct(0.99),
                            "samples": r.samples,
                            "drain_s": r.drain_s,
                        }
                        for r in runs
                    ],
                    "start": [{"actions": s.actions, "ms": s.ms, "laps": s.laps} for s in starts],
                },
                indent=1,
            )
        )
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
