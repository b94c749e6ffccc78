"""MAVLink bridge figures: upload time per task, and state-vector latency through the bridge.

Run with ``python -m benchmarks bridge`` (or ``python -m benchmarks.bench_bridge [--quick]``) from the
repository root. A private Mosquitto is started on a free 127.0.0.1 port; ``mtrr bridge mavlink``
runs as its own process, as in production; everything else runs in this process.

1. **Upload time per task**: the simulated MAVLink vehicle
   (:class:`~mtrr_kg.sim.mavlink_vehicle.MavlinkVehicleRunner`, motion sped up 2,000×, UDP on
   127.0.0.1) takes tasks one after the other through the bridge. For
   each task: the upload as the bridge measures it (MISSION_COUNT to MISSION_ACK, read from its
   ``MISSION_UPLOADED`` event), and *task to RUNNING*: from the task's publication on the broker to
   the arrival of its RUNNING report (MQTT both ways, upload, MAV_CMD_MISSION_START and its ACK).
   Three shapes: a GOTO_WAYPOINT with a speed (2 items), a FOLLOW_ROW of 20 points (21 items), and the
   2-item task with the first MISSION_ITEM_INT of item 1 lost (recovered by the vehicle's re-request
   after its 0.5 s timeout).
2. **State-vector latency**: a plain pymavlink sender sends GLOBAL_POSITION_INT at 50 Hz (and a
   HEARTBEAT every 0.5 s) to a bridge whose state rate is not limiting (100,000 Hz); a subscriber on the
   broker receives the state vectors. Latency = arrival of the state vector − sending of the MAVLink
   message (one clock: both ends are in this process). The position encodes the sample number.

Figures in milliseconds (p50, p90, p99, max), printed as JSON and written to
``benchmarks/results/bridge.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from mtrr_kg import protocol
from mtrr_kg.bridge.runner import open_link
from mtrr_kg.config import BrokerSettings
from mtrr_kg.model import Task
from mtrr_kg.sim.mavlink_vehicle import MavlinkFaults, MavlinkVehicle, MavlinkVehicleRunner
from mtrr_kg.testing.mosquitto import running_mosquitto
from mtrr_kg.transport.mqtt import MqttTransport

REPO = Path(__file__).resolve().parent.parent
RESULTS = Path(__file__).resolve().parent / "results"
HOME = (63.4417, 10.3524)
_UPLOADED = re.compile(r"in ([0-9.]+) ms")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _stats(values: list[float]) -> dict[str, float]:
    ordered = sorted(values)

    def q(p: float) -> float:
        return round(ordered[min(len(ordered) - 1, int(p * len(ordered)))], 2)

    return {"n": len(ordered), "p50": q(0.5), "p90": q(0.9), "p99": q(0.99), "max": round(ordered[-1], 2)}


class _Bridge:
    """``mtrr bridge mavlink`` as a subprocess."""

    def __init__(self, folder: Path, broker: str, codename: str, port: int, *extra: str) -> None:
        env = {k: v for k, v in os.environ.items() if not k.startswith("MTRR_")}
        env["PYTHONPATH"] = str(REPO)
        self.log = folder / f"bridge-{codename}.log"
        args = [
            sys.executable, "-m", "mtrr_kg", "bridge", "mavlink", "--codename", codename,
            "--connect", f"udpin:127.0.0.1:{port}", "--broker", broker,
            "--state-file", str(folder / f"{codename}.json"), *extra,
        ]  # fmt: skip
        self.proc = subprocess.Popen(
            args,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=self.log.open("wb"),
        )
        deadline = time.monotonic() + 30
        while b"bridging" not in self.log.read_bytes():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the bridge did not start: {self.log.read_text()}")
            time.sleep(0.05)

    def stop(self) -> str:
        self.proc.terminate()
        self.proc.wait(20)
        return self.log.read_text().strip().splitlines()[-1]


def uploads(broker: str, folder: Path, n: int) -> dict[str, Any]:
    """Upload time and task-to-RUNNING per task, for three task shapes."""
    port = _free_udp_port()
    bridge = _Bridge(folder, broker, "BOAT", port, "--system-id", "1", "--kind", "USV")
    vehicle = MavlinkVehicle(1, "USV", HOME, codename="BOAT")
    sim = MavlinkVehicleRunner(
        vehicle, open_link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1), speedup=2000.0
    )
    threading.Thread(target=sim.run, daemon=True).start()
    client = MqttTransport(BrokerSettings(url=broker), client_id="bench-bridge-uploads", clean_start=True)
    client.connect(5)
    cond = threading.Condition()
    running: dict[str, float] = {}
    completed: set[str] = set()
    uploaded: dict[str, float] = {}

    def on_status(topic: str, payload: bytes) -> None:
        r = protocol.parse_task_status(topic, payload)
        with cond:
            if r.status.value == "RUNNING" and r.task not in running:
                running[r.task] = time.perf_counter()
            if r.status.value == "COMPLETED":
                completed.add(r.task)
            cond.notify_all()

    def on_event(topic: str, payload: bytes) -> None:
        e = protocol.parse_event(topic, payload)
        match = _UPLOADED.search(e.description)
        if e.type == "MISSION_UPLOADED" and match:
            with cond:
                uploaded[e.description.split()[1].rstrip(":")] = float(match.group(1))
                cond.notify_all()

    client.subscribe(protocol.status_topic("BOAT"), on_status)
    client.subscribe(protocol.events_topic("BOAT"), on_event)
    time.sleep(1.5)  # the vehicle's heartbeat reaches the bridge
    row = ", ".join(f"{10.3524 + 0.0001 * i:.4f} {63.4417 + 0.00005 * (i % 2):.5f}" for i in range(20))
    shapes = {
        "goto_2_items": ({"target": "POINT(10.3530 63.4420)", "speed": 2.0}, MavlinkFaults()),
        "row_21_items": ({"target": f"LINESTRING({row})", "speed": 2.0}, MavlinkFaults()),
        "goto_2_items_item_1_lost": (
            {"target": "POINT(10.3530 63.4420)", "speed": 2.0},
            MavlinkFaults(lose_items=frozenset({1})),
        ),
    }
    out: dict[str, Any] = {}
    try:
        for name, (params, faults) in shapes.items():
            vehicle.faults = faults
            to_running: list[float] = []
            for i in range(n):
                iri = f"https://example.org/bench/{name}/{i}"
                kind = "FOLLOW_ROW" if "row" in name else "GOTO_WAYPOINT"
                task = Task("bench", iri, kind, "low", i + 1, params)
                sent = time.perf_counter()
                client.publish(protocol.tasks_topic("BOAT"), protocol.task_message(task), qos=1)
                with cond:
                    if not cond.wait_for(lambda iri=iri: iri in completed and iri in uploaded, 30):
                        raise RuntimeError(f"task {iri} did not complete: {bridge.log.read_text()[-2000:]}")
                to_running.append((running[iri] - sent) * 1000)
            prefix = f"https://example.org/bench/{name}/"
            out[name] = {
                "upload_ms": _stats([v for k, v in uploaded.items() if k.startswith(prefix)]),
                "task_to_running_ms": _stats(to_running),
            }
    finally:
        sim.stop()
        client.close()
        out["bridge"] = bridge.stop()
    return out


def latency(broker: str, folder: Path, n: int, rate_hz: float = 50.0) -> dict[str, Any]:
    """GLOBAL_POSITION_INT sent → state vector received, through the bridge and the broker."""
    port = _free_udp_port()
    bridge = _Bridge(folder, broker, "LAT", port, "--system-id", "42", "--kind", "USV", "--rate", "100000")
    sender = open_link(f"udpout:127.0.0.1:{port}", source_system=42, source_component=1)
    vehicle = MavlinkVehicle(42, "USV", HOME)  # for its HEARTBEAT
    client = MqttTransport(BrokerSettings(url=broker), client_id="bench-bridge-latency", clean_start=True)
    client.connect(5)
    sent_at: dict[int, float] = {}
    latencies: list[float] = []
    lock = threading.Lock()

    def on_state(topic: str, payload: bytes) -> None:
        now = time.perf_counter()
        sv = protocol.parse_state_vector(topic, payload)
        i = round((sv.lat - 63.0) * 1e7) // 10
        with lock:
            if i in sent_at:
                latencies.append((now - sent_at.pop(i)) * 1000)

    client.subscribe(protocol.state_topic("LAT"), on_state, qos=0)
    try:
        for _ in range(15):  # the bridge links on the first HEARTBEAT
            sender.mav.send(vehicle.heartbeat())
            time.sleep(0.1)
        next_beat = 0.0
        period = 1.0 / rate_hz
        start = time.perf_counter()
        for i in range(n):
            while time.perf_counter() < start + i * period:
                time.sleep(0.0005)
            now = time.perf_counter()
            if now >= next_beat:
                sender.mav.send(vehicle.heartbeat())
                next_beat = now + 0.5
            msg = vehicle.mav.global_position_int_encode(i, 630000000 + 10 * i, 103524000, 0, 0, 0, 0, 0, 0)
            with lock:
                sent_at[i] = time.perf_counter()
            sender.mav.send(msg)
        time.sleep(1.0)
    finally:
        client.close()
        sender.close()
        summary = bridge.stop()
    return {
        "rate_hz": rate_hz,
        "sent": n,
        "received": len(latencies),
        "latency_ms": _stats(latencies) if latencies else None,
        "bridge": summary,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_bridge", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--quick", action="store_true", help="smoke run: a few tasks, 200 positions")
    parser.add_argument("--tasks", type=int, default=None, help="tasks per shape (default 30, quick 3)")
    parser.add_argument(
        "--positions", type=int, default=None, help="positions sent (default 1500, quick 200)"
    )
    args = parser.parse_args(argv)
    tasks = args.tasks or (3 if args.quick else 30)
    positions = args.positions or (200 if args.quick else 1500)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp, running_mosquitto(Path(tmp)) as broker:
        results: dict[str, Any] = {
            "uploads": uploads(broker.url, Path(tmp), tasks),
            "state_vector_latency": latency(broker.url, Path(tmp), positions),
        }
    # The machine is shared: its load says how much of a figure is waiting for a core.
    results["load_average_1min"] = {"before": load_before, "after": os.getloadavg()[0]}
    text = json.dumps(results, indent=2)
    print(text)
    if not args.quick:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "bridge.json").write_text(text + "\n")


if __name__ == "__main__":
    main()
