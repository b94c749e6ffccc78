"""MQTT transport figures over a private Mosquitto (started on a free 127.0.0.1 port, then stopped).

Run with ``python -m benchmarks.bench_transport`` from the repository root. It measures:

1. **Round trip** through the broker with :class:`~mtrr_kg.transport.mqtt.MqttTransport` (paho 2,
   MQTT v5): a publisher sends a small JSON message, an echo client sends it back, the publisher waits
   for the echo before the next one. p50 / p99 / mean in milliseconds, QoS 0 and QoS 1.
2. **State-vector intake**: 100 simulated vehicles (:class:`~mtrr_kg.sim.SimFleet` in a separate
   process, one connection) publish state vectors as fast as they can (flood), then paced at
   2,000 vectors/s; one subscriber parses each with :func:`mtrr_kg.protocol.parse_state_vector`.
   Vectors per second sent and received, and losses (QoS 0: the broker drops under overload).
3. :func:`completed_to_next_task`: the time from a vehicle's COMPLETED to the arrival of its next
   task, which needs a manager: the lead calls it with a function that starts one.
"""

from __future__ import annotations

import json
import multiprocessing
import statistics
import tempfile
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from mtrr_kg import protocol
from mtrr_kg.config import BrokerSettings
from mtrr_kg.model import TaskStatus, TaskStatusReport, Vehicle
from mtrr_kg.sim import SimFleet
from mtrr_kg.testing.mosquitto import running_mosquitto
from mtrr_kg.transport.mqtt import MqttTransport


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def round_trip(url: str, qos: int, n: int = 2000, warmup: int = 100) -> dict[str, float]:
    """Sequential ping/echo round trips; milliseconds."""
    settings = BrokerSettings(url=url)
    ping = MqttTransport(settings, client_id=f"bench-ping-{qos}", clean_start=True)
    echo = MqttTransport(settings, client_id=f"bench-echo-{qos}", clean_start=True)
    ping.connect(5)
    echo.connect(5)
    echo.subscribe("bench/ping", lambda t, p: echo.publish("bench/pong", p, qos=qos), qos=qos)
    got = threading.Event()
    ping.subscribe("bench/pong", lambda t, p: got.set(), qos=qos)
    payload = json.dumps({"vehicle": "NTNU", "seq": 0, "pad": "x" * 200}).encode()
    times: list[float] = []
    try:
        for i in range(n + warmup):
            got.clear()
            start = time.perf_counter()
            ping.publish("bench/ping", payload, qos=qos)
            if not got.wait(5):
                raise RuntimeError(f"echo {i} lost at QoS {qos}")
            if i >= warmup:
                times.append((time.perf_counter() - start) * 1000)
    finally:
        ping.close()
        echo.close()
    return {
        "n": n,
        "p50_ms": _percentile(times, 0.5),
        "p99_ms": _percentile(times, 0.99),
        "mean_ms": statistics.fmean(times),
    }


def _fleet_worker(url: str, vehicles: int, seconds: float, rate: float | None, out: Any) -> None:
    """Publisher process: ``vehicles`` simulated vehicles, one state vector each per step."""
    transport = MqttTransport(BrokerSettings(url=url), client_id="bench-fleet", clean_start=True)
    transport.connect(5)
    records = [Vehicle(f"f:V{i}", f"V{i}", "AUV", max_depth=50.0) for i in range(vehicles)]
    fleet = SimFleet(transport, records, seed=1, log_state_vectors=False)  # live: wall-clock stamps
    period = None if rate is None else vehicles / rate
    start = time.perf_counter()
    steps = 0
    while time.perf_counter() - start < seconds:
        fleet.step(1.0)  # 1 Hz of simulated time: one vector per vehicle per step
        steps += 1
        if period is not None:
            delay = start + steps * period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
    elapsed = time.perf_counter() - start
    time.sleep(0.5)  # let paho's thread write out what is queued
    fleet.close()
    transport.close()
    out.put((transport.published, elapsed))


def state_intake(
    url: str, vehicles: int = 100, seconds: float = 5.0, rate: float | None = None
) -> dict[str, float]:
    """State vectors from ``vehicles`` simulated vehicles (another process) into one subscriber that
    parses each one; ``rate`` paces the senders (vectors/s in total), None floods."""
    received = 0
    lock = threading.Lock()
    last = [0.0]

    def on_state(topic: str, payload: bytes) -> None:
        nonlocal received
        protocol.parse_state_vector(topic, payload)
        with lock:
            received += 1
            last[0] = time.perf_counter()

    sink = MqttTransport(BrokerSettings(url=url), client_id="bench-sink", clean_start=True)
    sink.connect(5)
    sink.subscribe(protocol.ALL_STATE, on_state)
    ctx = multiprocessing.get_context("spawn")
    out = ctx.Queue()
    worker = ctx.Process(target=_fleet_worker, args=(url, vehicles, seconds, rate, out))
    worker.start()
    while received == 0 and worker.is_alive():
        time.sleep(0.001)
    first = time.perf_counter()
    sent, send_elapsed = out.get(timeout=seconds + 60)
    worker.join()
    time.sleep(1.0)  # drain what is still in flight
    sink.close()
    return {
        "vehicles": vehicles,
        "target_rate": rate or 0.0,
        "sent": sent,
        "received": received,
        "sent_per_s": sent / send_elapsed,
        "received_per_s": received / max(last[0] - first, 1e-9),
        "lost_fraction": 1 - received / sent if sent else 0.0,
    }


def parse_cost(n: int = 20000) -> dict[str, float]:
    """Microseconds to check and parse one state vector (no transport)."""
    payload = json.dumps(
        {
            "vehicle": "NTNU",
            "time": "2026-05-04T10:30:15.5Z",
            "lat": 63.44,
            "lon": 10.35,
            "depth": 12.0,
            "altitude": 100.0,
            "speed": 1.5,
            "heading": 90.0,
            "battery": 80.0,
            "salinity": 31.5,
            "temperature": 8.0,
            "msg_id": "NTNU-2",
        }
    ).encode()
    topic = protocol.state_topic("NTNU")
    start = time.perf_counter()
    for _ in range(n):
        protocol.parse_state_vector(topic, payload)
    return {"us_per_vector": (time.perf_counter() - start) / n * 1e6}


def completed_to_next_task(
    url: str,
    start_manager: Callable[[MqttTransport], Callable[[], None]],
    start_mission: Callable[[], None],
    vehicle: str,
    n_tasks: int,
    timeout: float = 30.0,
) -> dict[str, float]:
    """Latency from a vehicle's COMPLETED to the arrival of its next task, through the broker.

    ``start_manager(transport)`` attaches a manager to a connected transport of its own and returns a
    function that stops it; ``start_mission()`` then starts a mission giving ``vehicle`` ``n_tasks``
    tasks one at a time. A scripted vehicle answers every task at once with RUNNING then COMPLETED.
    Returns p50 / p99 / mean in milliseconds over the ``n_tasks - 1`` hand-overs.
    """
    settings = BrokerSettings(url=url)
    manager_transport = MqttTransport(settings, client_id="bench-manager", clean_start=True)
    manager_transport.connect(5)
    stop_manager = start_manager(manager_transport)
    robot = MqttTransport(settings, client_id=f"bench-{vehicle}", clean_start=True)
    robot.connect(5)
    latencies: list[float] = []
    completed_at: list[float] = []
    done = threading.Event()
    counter = 0

    def on_task(topic: str, payload: bytes) -> None:
        nonlocal counter
        now = time.perf_counter()
        if completed_at:
            latencies.append((now - completed_at[-1]) * 1000)
        delivery = protocol.parse_tasks(topic, payload)
        for task in delivery.tasks:
            for status in (TaskStatus.RUNNING, TaskStatus.COMPLETED):
                counter += 1
                report = TaskStatusReport(
                    vehicle, task.mission_id, task.task, status, datetime.now(UTC), f"{vehicle}-b-{counter}"
                )
                if status is TaskStatus.COMPLETED:
                    completed_at.append(time.perf_counter())
                robot.publish(protocol.status_topic(vehicle), protocol.status_message(report), qos=1)
        if len(completed_at) >= n_tasks:
            done.set()

    robot.subscribe(protocol.tasks_topic(vehicle), on_task)
    try:
        start_mission()
        if not done.wait(timeout):
            raise RuntimeError(f"only {len(completed_at)} of {n_tasks} tasks arrived within {timeout} s")
    finally:
        robot.close()
        stop_manager()
        manager_transport.close()
    return {
        "handovers": len(latencies),
        "p50_ms": _percentile(latencies, 0.5),
        "p99_ms": _percentile(latencies, 0.99),
        "mean_ms": statistics.fmean(latencies),
    }


def linear_plan(mission_id: str, codename: str, n_tasks: int) -> str:
    """Turtle for a mission giving one vehicle (of examples/fleet.ttl) ``n_tasks`` high-level TRANSITs."""
    lines = [
        "@prefix mtrr: <https://w3id.org/mtrr#> .",
        "@prefix fleet: <https://example.org/trondheim/fleet/> .",
        f"@prefix m: <https://example.org/bench/{mission_id}/> .",
        f'm:mission a mtrr:Mission ; mtrr:missionId "{mission_id}" ; mtrr:hasPlan m:plan ;',
        f"    mtrr:assignedVehicle fleet:{codename} .",
        "m:plan a mtrr:MissionPlan ; mtrr:hasAction "
        + ", ".join(f"m:a{i}" for i in range(1, n_tasks + 1))
        + " .",
    ]
    lines += [
        f"m:a{i} a mtrr:HighLevelAction ; mtrr:taskType mtrr:TRANSIT ; mtrr:assignedTo fleet:{codename} ;"
        f" mtrr:sequence {i} ."
        for i in range(1, n_tasks + 1)
    ]
    return "\n".join(lines) + "\n"


def manager_handover(url: str, n_tasks: int = 300) -> dict[str, float]:
    """COMPLETED → next task through the broker with the real manager (memory graph, SQLite history)."""
    from mtrr_kg.station import Station

    with tempfile.TemporaryDirectory() as tmp:
        holder: list[Station] = []

        def start_manager(transport: MqttTransport) -> Callable[[], None]:
            holder.append(Station.open(transport, data=tmp, graph_url="memory:"))
            return holder[0].close

        fleet = (Path(__file__).resolve().parent.parent / "examples" / "fleet.ttl").read_text()

        def start_mission() -> None:
            result = holder[0].manager.start_mission(linear_plan("handover", "NTNU", n_tasks), fleet)
            if not result.accepted:
                raise RuntimeError(result.explain())

        return completed_to_next_task(url, start_manager, start_mission, "NTNU", n_tasks, timeout=120)


def main() -> None:
    """Run the transport benchmarks on a private broker and print the figures as JSON."""
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp, running_mosquitto(Path(tmp)) as broker:
        results["completed_to_next_task_real_manager"] = manager_handover(broker.url)
        results["parse_state_vector"] = parse_cost()
        for qos in (0, 1):
            results[f"round_trip_qos{qos}"] = round_trip(broker.url, qos)
        results["state_intake_100_vehicles_flood"] = state_intake(broker.url)
        results["state_intake_100_vehicles_2000_per_s"] = state_intake(broker.url, rate=2000.0)
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
