"""A long run through the real path (issue 20, item 6c): many vehicles at 1 Hz for minutes.

A real ``mtrr serve`` (its defaults, HTTP on, the event rules on) runs on a private Mosquitto; a
separate process plays ``--vehicles`` vehicles, each publishing one state vector a second, spread
evenly over the second (as a fleet's clocks are). For ``--seconds`` it measures:

- **backlog**: vectors sent but not yet in the history (the sender's count minus the history's
  ``max(id)``), every ``--sample`` seconds; "no backlog growth" means the backlog of the last samples
  is not rising;
- **report latency**: for one vector in every ``--probe-every``, the time from its publication to the
  moment the history holds it. The history's ``max(id)`` is polled every 10 ms (an index look-up: the
  poll does not slow the writer), so a latency is known to within 10 ms; both processes read the same
  system-wide monotonic clock. The k-th vector sent is the k-th row (one sender, one connection, in
  order; a loss would show as a backlog that never drains);
- **RSS** of the ``mtrr serve`` process (with its children) every ``--sample`` seconds, and whether it
  stays within ±10 % of its mean over the run's last 80 %.

The vehicles publish at QoS 1 by default (the durable path). One sending connection at QoS 1 waits
for the broker's acknowledgements: in the 180 s run of 2026-12-24 it offered 2,463 vectors/s of the
10,000 (``--qos 0`` offers the full rate from one connection).

Targets (issue 20): 10,000 vehicles at 1 Hz, no backlog growth, p99 ≤ 100 ms, RSS flat (±10 %) over
the last 8 minutes of 10. ``make bench`` runs it at its budget (fewer vehicles, shorter);
``python -m benchmarks.bench_soak`` at the full size. Results: ``benchmarks/results/soak.md``,
``soak.json`` and ``soak.png`` (backlog, latency and RSS over time).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import queue
import sqlite3
import statistics
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "benchmarks" / "results"
POLL_S = 0.010


def _vector(codename: str, tick: int, k: int) -> dict[str, Any]:
    return {
        "vehicle": codename,
        "time": datetime.now(UTC).isoformat().replace("+00:00", "Z"),
        "lat": 63.40 + (k // 100) * 0.001 + tick * 1e-6,
        "lon": 10.30 + (k % 100) * 0.001 + tick * 1e-6,
        "depth": 5.0,
        "altitude": 20.0,
        "speed": 1.5,
        "heading": float(tick % 360),
        "battery": 80.0,
        "msg_id": f"{codename}-{tick}",
    }


def _publish(bus: Any, topic: str, payload: dict[str, Any]) -> None:
    """Publish, waiting while the client's queue is full (50,000 messages awaiting the broker's
    PUBACK, see _fleet): a real vehicle would wait too, so the offered rate is then what the broker
    takes."""
    from mtrr_kg.errors import TransportError

    while True:
        try:
            bus.publish(topic, payload)
            return
        except TransportError as exc:
            if "queue full" not in str(exc):
                raise
            time.sleep(0.005)


def _fleet(url: str, n: int, seconds: float, probe_every: int, qos: int, sent: Any, probes: Any) -> None:
    """Sender process: ``n`` vehicles at 1 Hz for ``seconds``, in 20 slices a second, at ``qos``;
    every ``probe_every``-th vector's ordinal and send time go to ``probes``."""
    from mtrr_kg import protocol
    from mtrr_kg.config import BrokerSettings
    from mtrr_kg.transport.mqtt import MqttTransport

    bus = MqttTransport(
        BrokerSettings(url=url), client_id="bench-soak-fleet", clean_start=True, state_qos=qos
    )
    # At most 50,000 messages wait for the broker's PUBACK (then a publish is refused and retried,
    # see _publish): paho numbers them with 16 bits, and with all 65,535 ids waiting a new message
    # only goes out when its next id happens to be free, which stalls the sender.
    bus._client.max_queued_messages_set(50_000)
    bus.connect(10)
    names = [f"S{k:05d}" for k in range(n)]
    topics = [protocol.state_topic(c) for c in names]
    slices = 20
    per_slice = max(1, -(-n // slices))
    count = 0
    start = time.monotonic()
    try:
        tick = 0
        while time.monotonic() - start < seconds:
            for s in range(slices):
                for k in range(s * per_slice, min(n, (s + 1) * per_slice)):
                    _publish(bus, topics[k], _vector(names[k], tick, k))
                    count += 1
                    if count % probe_every == 0:
                        probes.put((count, time.monotonic()))
                sent.value = count
                delay = start + tick + (s + 1) / slices - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            tick += 1
    finally:
        time.sleep(1.0)  # let the last messages leave
        bus.close()
        sent.value = count


def _rss(pid: int) -> float:
    """MiB resident of process ``pid`` and its children."""
    import psutil

    proc = psutil.Process(pid)
    total = proc.memory_info().rss
    for child in proc.children(recursive=True):
        try:
            total += child.memory_info().rss
        except psutil.NoSuchProcess:
            continue
    return total / 2**20


def _watch(
    db: Path, pid: int, sender: Any, sent: Any, sample: float, probes: Any, got: list[Any]
) -> tuple[list[tuple[float, int]], list[dict[str, float]]]:
    """Poll the history's max(id) every 10 ms while the sender runs, and then until it drains (or
    30 s); a sample of backlog and RSS every ``sample`` seconds."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    polls: list[tuple[float, int]] = []
    samples: list[dict[str, float]] = []
    started = time.monotonic()
    next_sample = started
    drained_by = None
    try:
        while True:
            now = time.monotonic()
            stored = int(conn.execute("SELECT coalesce(max(id), 0) FROM state_vectors").fetchone()[0])
            polls.append((now, stored))
            if now >= next_sample:
                samples.append(
                    {
                        "t": now - started,
                        "backlog": sent.value - stored,
                        "rss_mib": _rss(pid),
                        "stored": stored,
                    }
                )
                next_sample += sample
            # Take the probes as they come: a process cannot exit while what it put in a queue
            # waits in the pipe, so left for after the run they held the sender (and this loop) up.
            while True:
                try:
                    got.append(probes.get_nowait())
                except queue.Empty:
                    break
            if not sender.is_alive():
                drained_by = drained_by or now + 30
                if stored >= sent.value or now > drained_by:
                    break
            time.sleep(POLL_S)
    finally:
        conn.close()
    return polls, samples


def latencies(polls: list[tuple[float, int]], probes: list[tuple[int, float]]) -> list[float]:
    """Milliseconds from each probe's send to the first poll that saw the history hold it; probes
    never seen are left out (and counted as a backlog by the caller)."""
    out = []
    i = 0
    for ordinal, sent_at in sorted(probes):
        while i < len(polls) and (polls[i][1] < ordinal or polls[i][0] < sent_at):
            i += 1
        if i == len(polls):
            break
        out.append((polls[i][0] - sent_at) * 1000)
    return out


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else float("nan")


def verdicts(samples: list[dict[str, float]], lat: list[float], n: int) -> dict[str, Any]:
    """The issue's three targets, measured on the samples after the first 20 % of the run."""
    tail = samples[len(samples) // 5 :] or samples
    rss = [s["rss_mib"] for s in tail]
    mean_rss = statistics.fmean(rss)
    backlog = [s["backlog"] for s in tail]
    half = len(backlog) // 2
    early = statistics.fmean(backlog[:half]) if half else backlog[0]
    late = statistics.fmean(backlog[half:])
    return {
        "vehicles": n,
        "p50_ms": _percentile(lat, 0.5),
        "p99_ms": _percentile(lat, 0.99),
        "probes": len(lat),
        "backlog_early": early,
        "backlog_late": late,
        # Growth: the late half's mean backlog above the early half's by more than a second of input.
        "backlog_grows": late - early > n,
        "rss_mean_mib": mean_rss,
        "rss_spread": (max(rss) - min(rss)) / 2 / mean_rss,
        "rss_flat": max(rss) <= 1.1 * mean_rss and min(rss) >= 0.9 * mean_rss,
    }


def _plot(
    samples: list[dict[str, float]], polls_lat: list[tuple[float, float]], out: Path, title: str
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    t = [s["t"] for s in samples]
    axes[0].plot(t, [s["backlog"] for s in samples], marker=".")
    axes[0].set_ylabel("backlog (vectors)")
    axes[1].plot([x for x, _ in polls_lat], [y for _, y in polls_lat], ".", markersize=2)
    axes[1].set_ylabel("report latency (ms)")
    axes[1].axhline(100, color="red", linewidth=0.8, label="p99 target 100 ms")
    axes[1].legend(loc="upper right")
    axes[2].plot(t, [s["rss_mib"] for s in samples], marker=".")
    axes[2].set_ylabel("RSS of mtrr serve (MiB)")
    axes[2].set_xlabel("seconds")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def run(n: int, seconds: float, sample: float, probe_every: int, qos: int = 1) -> dict[str, Any]:
    """One soak: a private broker, a real ``mtrr serve``, the sender process."""
    from mtrr_kg.testing.browser import ServeProcess
    from mtrr_kg.testing.mosquitto import running_mosquitto
    from mtrr_kg.testing.network import free_port

    with tempfile.TemporaryDirectory(prefix="mtrr-soak-") as tmp, running_mosquitto(Path(tmp)) as broker:
        # Synthetic codenames, in no fleet: accepted as announced (the first report of each).
        serve = ServeProcess(broker, Path(tmp) / "data", f"127.0.0.1:{free_port()}", "--accept-unregistered")
        try:
            ctx = multiprocessing.get_context("spawn")
            sent, probes = ctx.Value("q", 0), ctx.Queue()
            sender = ctx.Process(target=_fleet, args=(broker.url, n, seconds, probe_every, qos, sent, probes))
            sender.start()
            got: list[Any] = []
            polls, samples = _watch(
                serve.data / "history.sqlite", serve.proc.pid, sender, sent, sample, probes, got
            )
            sender.join()
            if sender.exitcode != 0:  # figures of a run whose sender died would look like a result
                raise SystemExit(f"bench_soak: the sender process failed (exit code {sender.exitcode})")
            while not probes.empty():
                got.append(probes.get())
        finally:
            serve.stop()
    lat = latencies(polls, got)
    started = polls[0][0] if polls else 0.0
    timeline = [(sent_at - started, ms) for (_, sent_at), ms in zip(sorted(got), lat, strict=False)]
    out = verdicts(samples, lat, n)
    out |= {"seconds": seconds, "sent": sent.value, "stored": polls[-1][1] if polls else 0}
    return {"summary": out, "samples": samples, "timeline": timeline}


def _report(result: dict[str, Any], args: argparse.Namespace) -> str:
    s = result["summary"]
    yes = {True: "yes", False: "no"}
    return "\n".join(
        [
            f"# Soak: {s['vehicles']:,} vehicles at 1 Hz for {s['seconds']:.0f} s through Mosquitto "
            f"({datetime.now(UTC):%Y-%m-%d %H:%M} UTC)",
            "",
            "`python -m benchmarks.bench_soak "
            f"--vehicles {args.vehicles} --seconds {args.seconds:g} --sample {args.sample:g} "
            f"--qos {args.qos}`: a real `mtrr serve` (defaults, HTTP on, rules on) on a private Mosquitto, "
            "the vehicles in another process, all on this machine's 2 cores. Latency: publication → in "
            "the history, to within 10 ms; backlog and RSS every sample; the verdicts over the run's "
            "last 80 %.",
            "",
            "| figure | target | measured | holds |",
            "|---|---|---:|---|",
            f"| vectors sent / stored | all stored | {s['sent']:,} / {s['stored']:,} | "
            f"{yes[s['stored'] >= s['sent']]} |",
            f"| report latency p50 | — | {s['p50_ms']:.1f} ms | — |",
            f"| report latency p99 | ≤ 100 ms | {s['p99_ms']:.1f} ms | {yes[s['p99_ms'] <= 100]} |",
            f"| backlog, early → late half (mean) | no growth | {s['backlog_early']:,.0f} → "
            f"{s['backlog_late']:,.0f} | {yes[not s['backlog_grows']]} |",
            f"| RSS mean, spread | flat ±10 % | {s['rss_mean_mib']:.0f} MiB, "
            f"±{s['rss_spread'] * 100:.1f} % | {yes[s['rss_flat']]} |",
            "",
            "![backlog, latency and RSS over time](soak.png)",
            "",
        ]
    )


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_soak", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--vehicles", type=int, default=10_000)
    parser.add_argument("--seconds", type=float, default=600.0)
    parser.add_argument("--sample", type=float, default=10.0, help="seconds between backlog/RSS samples")
    parser.add_argument("--probe-every", type=int, default=500, help="one latency probe per N vectors")
    parser.add_argument(
        "--qos", type=int, choices=(0, 1), default=1, help="the vehicles' QoS (1: durable end to end)"
    )
    parser.add_argument("--quick", action="store_true", help="smoke run: 100 vehicles for 15 s")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.quick:
        args.vehicles, args.seconds, args.sample, args.probe_every = 100, 15.0, 1.0, 20
    out = args.out or (Path(tempfile.gettempdir()) / "mtrr-bench-quick" if args.quick else RESULTS)
    out.mkdir(parents=True, exist_ok=True)
    result = run(args.vehicles, args.seconds, args.sample, args.probe_every, args.qos)
    (out / "soak.json").write_text(json.dumps(result, indent=1))
    title = f"{args.vehicles:,} vehicles at 1 Hz (QoS {args.qos}) through Mosquitto, mtrr serve defaults"
    _plot(result["samples"], result["timeline"], out / "soak.png", title)
    text = _report(result, args)
    (out / "soak.md").write_text(text)
    print(text)
    return result


if __name__ == "__main__":
    main()
