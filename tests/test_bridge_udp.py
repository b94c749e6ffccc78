"""The bridge's I/O loop over real UDP on 127.0.0.1 against the simulated MAVLink vehicle (the
broker side on the in-process bus): a task completes while garbage and truncated packets hit the
bridge's port, and none of it stops the loop."""

from __future__ import annotations

import json
import random
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from mtrr_kg import protocol
from mtrr_kg.bridge.config import BridgeConfig
from mtrr_kg.bridge.mavlink import MavlinkBridge
from mtrr_kg.bridge.runner import BridgeRunner, open_link
from mtrr_kg.model import StateVector, Task
from mtrr_kg.sim.mavlink_vehicle import MavlinkFaults, MavlinkVehicle, MavlinkVehicleRunner
from mtrr_kg.transport.inprocess import InProcessBus

# Each takes seconds (whole-program runs, child processes, large inputs): not in `make check`.
pytestmark = pytest.mark.long

HOME = (63.4417, 10.3524)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def wait(predicate: object, bus: InProcessBus, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        bus.pump()
        if predicate():  # type: ignore[operator]
            return
        time.sleep(0.02)
    raise AssertionError("timed out")


def statuses(bus: InProcessBus) -> list[str]:
    out = []
    for topic, data in bus.messages(protocol.status_topic("BOAT")):
        out.append(protocol.parse_task_status(topic, data).status.value)
    return out


def states(bus: InProcessBus) -> list[StateVector]:
    return [protocol.parse_state_vector(t, d) for t, d in bus.messages(protocol.state_topic("BOAT"))]


def test_a_task_completes_over_udp_while_garbage_hits_the_bridge_port(tmp_path: Path) -> None:
    port = free_udp_port()
    bus = InProcessBus()
    # What is under test is the garbage, not CPU starvation: on a loaded machine (a CI run beside
    # benchmarks) parsing the flood could delay HEARTBEATs past the default 3 s and drop the link,
    # with base and head alike (1 run in 7 each under three busy loops): a longer timeout keeps the test
    # about what it says.
    config = BridgeConfig(
        "BOAT",
        f"udpin:127.0.0.1:{port}",
        system_id=1,
        state_rate_hz=10.0,
        state_file=tmp_path / "b.json",
        heartbeat_timeout=10.0,
    )
    link = open_link(config.connect)
    runner = BridgeRunner(MavlinkBridge(config), link, bus)
    vehicle = MavlinkVehicle(1, "USV", HOME, faults=MavlinkFaults(lose_items=frozenset({1})))
    vlink = open_link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    sim = MavlinkVehicleRunner(vehicle, vlink, speedup=40.0, rate_hz=10.0)
    threads = [threading.Thread(target=r.run, daemon=True) for r in (sim, runner)]
    for t in threads:
        t.start()
    rng = random.Random(3)
    good = vehicle.heartbeat().pack(vehicle.mav)
    stop = threading.Event()

    def garbage() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not stop.is_set():
                s.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))), ("127.0.0.1", port))
                s.sendto(good[: rng.randrange(1, len(good))], ("127.0.0.1", port))
                s.sendto(b"\xfd\xff" + bytes(20), ("127.0.0.1", port))
                time.sleep(0.002)

    noise = threading.Thread(target=garbage, daemon=True)
    noise.start()
    try:
        wait(lambda: runner.bridge.link_up, bus)
        task = Task(
            "m1", "https://example.org/m/a", "GOTO_WAYPOINT", "low", 1, {"target": "POINT(10.3560 63.4420)"}
        )
        bus.publish(protocol.tasks_topic("BOAT"), json.dumps(protocol.task_message(task)).encode())
        wait(lambda: "COMPLETED" in statuses(bus), bus, timeout=30)
        wait(lambda: any(abs(s.lon - 10.356) < 1e-6 for s in states(bus)), bus)  # telemetry at the target
    finally:
        stop.set()
        noise.join(5)
        sim.stop()
        runner.stop()
        for t in threads:
            t.join(5)
        runner.close()
        link.close()
    assert statuses(bus)[0] == "RUNNING" and statuses(bus)[-1] == "COMPLETED"
    assert runner.bridge.counters["bad_data"] > 50
    assert runner.errors == 0 and vehicle.uploads == 1
    assert all(s.vehicle == "BOAT" and s.depth == 0.0 for s in states(bus))


def test_a_task_completes_over_a_serial_link(tmp_path: Path) -> None:
    """A pseudo-terminal stands for the serial device (a telemetry radio, an autopilot on USB)."""
    import os
    import select

    from pymavlink.dialects.v20 import common as m

    master, slave = os.openpty()
    device = os.ttyname(slave)
    bus = InProcessBus()
    config = BridgeConfig("BOAT", device, system_id=1, state_rate_hz=10.0, state_file=tmp_path / "b.json")
    link = open_link(config.connect)
    runner = BridgeRunner(MavlinkBridge(config), link, bus)
    vehicle = MavlinkVehicle(1, "USV", HOME)
    parser = m.MAVLink(None, srcSystem=1, srcComponent=1)
    stop = threading.Event()

    def vehicle_side() -> None:  # the autopilot's end of the cable
        last = next_beat = time.monotonic()
        while not stop.is_set():
            out: list[Any] = []
            if select.select([master], [], [], 0.005)[0]:
                for msg in parser.parse_buffer(os.read(master, 4096)) or []:
                    out += vehicle.handle(msg, time.monotonic())
            now = time.monotonic()
            out += vehicle.tick(now) + vehicle.advance((now - last) * 40.0)
            last = now
            if now >= next_beat:
                out += [vehicle.heartbeat(), *vehicle.telemetry(now)]
                next_beat = now + 0.2
            for msg in out:
                os.write(master, msg.pack(vehicle.mav))

    threads = [threading.Thread(target=f, daemon=True) for f in (vehicle_side, runner.run)]
    for t in threads:
        t.start()
    try:
        wait(lambda: runner.bridge.link_up, bus)
        task = Task(
            "m1", "https://example.org/m/a", "GOTO_WAYPOINT", "low", 1, {"target": "POINT(10.3560 63.4420)"}
        )
        bus.publish(protocol.tasks_topic("BOAT"), json.dumps(protocol.task_message(task)).encode())
        wait(lambda: "COMPLETED" in statuses(bus), bus, timeout=30)
    finally:
        stop.set()
        runner.stop()
        for t in threads:
            t.join(5)
        runner.close()
        link.close()
        os.close(master)
        os.close(slave)
    assert statuses(bus) == ["RUNNING", "COMPLETED"] and vehicle.uploads == 1 and runner.errors == 0
    assert states(bus)
