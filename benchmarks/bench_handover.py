"""COMPLETED → next task through Mosquitto (issue 20, item 4: p99 ≤ 3 ms).

Run: ``python -m benchmarks.bench_handover [--quick] [--base REV]``. Writes
``benchmarks/results/handover.md``.

``mtrr serve`` runs as a child process with its defaults (QoS 1 acknowledged after the commit,
embedded graph and SQLite history on disk) on a private Mosquitto (127.0.0.1). A vehicle client in
this process starts a 62-action, 4-vehicle mission through the operator channel, then, one vehicle at
a time, publishes COMPLETED (QoS 1) for the task it was sent and times until that vehicle's next task
message arrives (perf_counter in the client: the figure is the vehicle's). A repeated task message
(the same task again) is not a next task. With ``--base REV`` the same is run, in alternating rounds,
with ``mtrr serve`` from REV (``git archive``d into a temporary folder), so both sides see the same
machine load.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from benchmarks.plans import build_plan
from mtrr_kg import protocol
from mtrr_kg.config import BrokerSettings
from mtrr_kg.operator import OperatorClient
from mtrr_kg.resources import examples_dir
from mtrr_kg.transport.mqtt import MqttTransport

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "benchmarks" / "results" / "handover.md"
VEHICLES = ["NTNU", "PORTO1", "PORTO2", "MAROB"]
#: Issue 20 item 4's target through the broker.
TARGET_P99_MS = 3.0


@dataclass
class Serve:
    """``mtrr serve`` from ``source`` (a source tree) on ``broker``, its data in ``folder``."""

    source: Path
    broker: str
    folder: Path
    process: subprocess.Popen[bytes] | None = None
    log: Path = field(init=False)

    def __post_init__(self) -> None:
        self.log = self.folder / "serve.log"

    def start(self, timeout: float = 60.0) -> None:
        env = {**os.environ, "PYTHONPATH": str(self.source)}
        cmd = [
            sys.executable, "-m", "mtrr_kg", "serve", "--broker", self.broker,
            "--data", str(self.folder / "data"), "--client-id", f"bench-manager-{os.getpid()}",
            "--no-check-availability",
        ]  # fmt: skip
        with self.log.open("wb") as out:
            self.process = subprocess.Popen(cmd, env=env, stdout=out, stderr=out, cwd=self.source)
        deadline = time.monotonic() + timeout
        while b"mtrr serve: ready" not in self.log.read_bytes():
            if self.process.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise SystemExit(f"mtrr serve did not start:\n{self.log.read_text()[-2000:]}")
            time.sleep(0.05)

    def cpu_seconds(self) -> float:
        """The child's CPU time so far (user + system, from /proc)."""
        assert self.process is not None
        fields = Path(f"/proc/{self.process.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.process.kill()


class Vehicles:
    """The four vehicles as one MQTT client: every task message, stamped on arrival, per codename."""

    def __init__(self, broker: str) -> None:
        self.transport = MqttTransport(
            BrokerSettings(url=broker), client_id=f"bench-vehicles-{os.getpid()}", clean_start=True
        )
        self.transport.connect(timeout=10)
        self.inbox: dict[str, queue.SimpleQueue[tuple[float, dict[str, object]]]] = {
            v: queue.SimpleQueue() for v in VEHICLES
        }
        self.transport.subscribe("mtrr/vehicles/+/tasks", self._on_task, qos=1)
        self.n = 0

    def _on_task(self, topic: str, payload: bytes) -> None:
        stamp = time.perf_counter()
        self.inbox[protocol.vehicle_of(topic)[0]].put((stamp, json.loads(payload)))

    def next_task(self, code: str, after: str | None, timeout: float) -> tuple[float, str] | None:
        """The arrival time and id of ``code``'s next task other than ``after``; None on timeout."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                stamp, msg = self.inbox[code].get(timeout=left)
            except queue.Empty:
                return None
            task = str(msg.get("task"))
            if task != after:
                return stamp, task

    def complete(self, mission: str, code: str, task: str) -> float:
        """Publish COMPLETED of ``task``; returns the perf_counter just before."""
        self.n += 1
        payload = {
            "vehicle": code,
            "mission": mission,
            "task": task,
            "status": "COMPLETED",
            "time": protocol.format_time(datetime.now(UTC)),
            "msg_id": f"{code}-bench-{os.getpid()}-{self.n}",
        }
        t0 = time.perf_counter()
        self.transport.publish(protocol.status_topic(code), payload, qos=1)
        return t0

    def close(self) -> None:
        self.transport.close()


def one_mission(
    broker: str, vehicles: Vehicles, mission: str, cpu: Callable[[], float], gap: float = 0.02
) -> tuple[list[float], float]:
    """Start a 62-action mission and complete every task, one vehicle at a time: the hand-overs in
    ms, and the CPU seconds ``cpu`` (the server's) counted over them (the start is not)."""
    plan, _ = build_plan(mission, 12, 50, VEHICLES)
    op = MqttTransport(BrokerSettings(url=broker), client_id=f"bench-op-{os.getpid()}", clean_start=True)
    op.connect(timeout=10)
    try:
        client = OperatorClient(op, timeout=60)
        fleet = (examples_dir() / "fleet.ttl").read_text()
        reply = client.request("start", plan=plan.serialize(format="turtle"), fleet=fleet)
        if not (reply.ok and reply.result.get("accepted")):
            raise SystemExit(f"start refused: {str(reply)[:2000]}")
        status = client.request("status", mission=mission)
        summary = status.result["missions"][0] if "missions" in status.result else status.result
        counts = {code: int(v["tasks"]) for code, v in summary["vehicles"].items()}
    finally:
        op.close()
    current: dict[str, str] = {}
    for code in VEHICLES:
        got = vehicles.next_task(code, None, 10.0)
        if got is None:
            raise SystemExit(f"{code} got no first task")
        current[code] = got[1]
    out: list[float] = []
    cpu0 = cpu()
    done = {code: 1 for code in VEHICLES}
    while any(done[c] < counts[c] for c in VEHICLES):
        for code in VEHICLES:
            if done[code] >= counts[code]:
                continue
            time.sleep(gap)  # apart: the figure is one hand-over's latency, not a burst's
            t0 = vehicles.complete(mission, code, current[code])
            got = vehicles.next_task(code, current[code], 10.0)
            if got is None:
                raise SystemExit(f"{code}: no next task after {current[code]}")
            out.append((got[0] - t0) * 1000.0)
            current[code] = got[1]
            done[code] += 1
    spent = cpu() - cpu0
    for code in VEHICLES:  # the last COMPLETED of each plan ends the mission
        vehicles.complete(mission, code, current[code])
    time.sleep(0.2)
    return out, spent


def echo_round_trips(broker: str, n: int, gap: float) -> list[float]:
    """The floor under the machine's load now: a QoS 1 message through the broker to a second client
    that publishes it back at once (both in this process), in ms, ``gap`` apart."""
    settings = BrokerSettings(url=broker)
    a = MqttTransport(settings, client_id=f"bench-echo-a-{os.getpid()}", clean_start=True)
    b = MqttTransport(settings, client_id=f"bench-echo-b-{os.getpid()}", clean_start=True)
    back: queue.SimpleQueue[float] = queue.SimpleQueue()
    try:
        a.connect(timeout=10)
        b.connect(timeout=10)
        b.subscribe("bench/echo/in", lambda t, p: b.publish("bench/echo/out", p, qos=1), qos=1)
        a.subscribe("bench/echo/out", lambda t, p: back.put(time.perf_counter()), qos=1)
        out = []
        for _ in range(n):
            time.sleep(gap)
            t0 = time.perf_counter()
            a.publish("bench/echo/in", b"{}", qos=1)
            out.append((back.get(timeout=10) - t0) * 1000.0)
        return out
    finally:
        a.close()
        b.close()


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def run(source: Path, label: str, missions: int, broker: str, tmp: Path, gap: float) -> dict[str, object]:
    folder = Path(tempfile.mkdtemp(prefix="serve-", dir=tmp))
    tag = folder.name[-6:].replace("_", "x")
    serve = Serve(source, broker, folder)
    serve.start()
    vehicles = Vehicles(broker)
    try:
        one_mission(broker, vehicles, f"warm-{tag}", serve.cpu_seconds)  # warm-up
        ms: list[float] = []
        cpu = 0.0
        for n in range(missions):
            got, spent = one_mission(broker, vehicles, f"bench-{tag}-{n}", serve.cpu_seconds, gap)
            ms.extend(got)
            cpu += spent
    finally:
        vehicles.close()
        serve.stop()
    return {"label": label, "ms": ms, "serve_cpu_ms_per_handover": cpu * 1000.0 / max(1, len(ms))}


def archive(rev: str, into: Path) -> Path:
    """The tree of ``rev`` in ``into`` (git archive), for its ``mtrr serve``."""
    into.mkdir(parents=True, exist_ok=True)
    data = subprocess.run(["git", "-C", str(REPO), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=data, check=True)
    return into


def main(argv: list[str] | None = None) -> None:
    from mtrr_kg.testing.mosquitto import running_mosquitto

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="one mission per side, one round")
    parser.add_argument("--base", help="also run mtrr serve of this revision, in alternating rounds")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--missions", type=int, default=2, help="missions per round and side")
    parser.add_argument("--gap-ms", type=float, default=20.0, help="pause before each COMPLETED")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds, args.missions = 1, 1
    out = args.out or (
        Path(tempfile.gettempdir()) / "mtrr-bench-quick" / "handover.md" if args.quick else RESULTS
    )
    results: dict[str, list[dict[str, object]]] = {}
    with tempfile.TemporaryDirectory() as t, running_mosquitto(Path(t)) as broker:
        tmp = Path(t)
        sides: list[tuple[str, Path]] = [("head", REPO)]
        if args.base:
            sides.insert(0, (args.base, archive(args.base, tmp / "base")))
        for _ in range(args.rounds):
            ms = echo_round_trips(broker.url, 200, args.gap_ms / 1000.0)
            results.setdefault("broker round trip (echo client, no manager)", []).append(
                {"label": "echo", "ms": ms, "serve_cpu_ms_per_handover": 0.0}
            )
            for label, source in sides:
                results.setdefault(label, []).append(
                    run(source, label, args.missions, broker.url, tmp, args.gap_ms / 1000.0)
                )
    write(out, results, args, os.getloadavg())


def write(
    out: Path, results: dict[str, list[dict[str, object]]], args: argparse.Namespace, load: tuple[float, ...]
) -> None:
    lines: list[str] = []
    say: Callable[[str], None] = lines.append
    say(f"# Hand-over through Mosquitto (issue 20 item 4; {datetime.now(UTC):%Y-%m-%d %H:%M} UTC)")
    say("")
    say("`mtrr serve` (defaults: QoS 1 acknowledged after the commit; embedded graph and SQLite history on")
    say("disk, WAL + synchronous=FULL) on a private Mosquitto; a vehicle client publishes COMPLETED at QoS 1")
    say("and times its next task's arrival. 62-action missions over 4 vehicles, one hand-over at a time")
    say(f"({args.gap_ms:g} ms apart). Serve CPU: the server process's CPU time over the hand-overs")
    say("(its serve loop, graph writer and MQTT threads included) divided by their number.")
    say(f"Load average at the end: {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}.")
    say("")
    say("| serve | target | p50 | p99 | min / max | n | serve CPU per hand-over | holds |")
    say("|---|---|---:|---:|---:|---:|---:|---|")
    for label, runs in results.items():
        ms = [x for r in runs for x in r["ms"]]  # type: ignore[attr-defined]
        cpu = statistics.median(float(r["serve_cpu_ms_per_handover"]) for r in runs)  # type: ignore[arg-type]
        p99 = pct(ms, 0.99)
        say(
            f"| {label} | p99 ≤ {TARGET_P99_MS:g} ms | {statistics.median(ms):.3f} ms | {p99:.3f} ms | "
            f"{min(ms):.3f} / {max(ms):.3f} | {len(ms)} | {cpu:.2f} ms | "
            f"{'yes' if p99 <= TARGET_P99_MS else 'no'} |"
        )
    say("")
    text = "\n".join(lines) + "\n"
    print(text)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    out.with_suffix(".json").write_text(json.dumps(results))


if __name__ == "__main__":
    main()
