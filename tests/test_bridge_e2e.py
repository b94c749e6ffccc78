"""A mixed fleet end to end over a private Mosquitto and UDP on 127.0.0.1: `mtrr serve`, two
MQTT-native simulated vehicles and one simulated MAVLink boat behind `mtrr bridge mavlink` complete
examples/plan-mixed.ttl — with the bridge killed (SIGKILL) and restarted in the middle of the boat's
mission, and garbage on the bridge's UDP port. The real processes, as by hand (docs/bridges.md)."""

from __future__ import annotations

import json
import random
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

from mtrr_kg.store.history import History
from tests.conftest import EXAMPLES
from tests.mosquitto import Broker, mosquitto  # noqa: F401  (fixture)
from tests.test_serve import MTRR, Serve, _env

pytestmark = pytest.mark.real

FLEET = EXAMPLES / "fleet-mixed.ttl"
PLAN = EXAMPLES / "plan-mixed.ttl"
BOAT_TASKS = [f"https://example.org/trondheim/mission/mixed/boat-l{i}" for i in (1, 2, 3)]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def wait_for(path: Path, text: bytes, proc: subprocess.Popen[bytes], timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while text not in path.read_bytes():
        assert proc.poll() is None and time.monotonic() < deadline, path.read_text()
        time.sleep(0.1)


class Bridge:
    def __init__(self, broker: Broker, folder: Path, port: int) -> None:
        self.args = [
            *MTRR, "bridge", "mavlink", "--codename", "BOAT", "--connect", f"udpin:127.0.0.1:{port}",
            "--fleet", str(FLEET), "--broker", broker.url, "--state-file", str(folder / "bridge.json"),
            "--rate", "2",
        ]  # fmt: skip
        self.folder = folder
        self.runs = 0
        self.proc = self.start()

    def start(self) -> subprocess.Popen[bytes]:
        self.runs += 1
        log = self.folder / f"bridge-{self.runs}.log"
        proc = subprocess.Popen(
            self.args, env=_env(self.folder), stdout=subprocess.DEVNULL, stderr=log.open("wb")
        )
        wait_for(log, b"bridging BOAT", proc)
        return proc


def boat_phase(state_file: Path) -> dict[str, str]:
    try:
        data = json.loads(state_file.read_text())
    except (OSError, ValueError):
        return {}
    return {t["task"]: t["phase"] for t in data["tasks"]}


def test_mixed_fleet_completes_a_mission_with_a_bridge_restart_mid_mission(
    mosquitto: Broker,  # noqa: F811
    tmp_path: Path,
) -> None:
    serve = Serve(mosquitto, tmp_path / "data", "--check-availability", "--http", "127.0.0.1:0")
    port = free_udp_port()
    bridge = Bridge(mosquitto, tmp_path, port)
    sim_log = tmp_path / "sim.log"
    sim_args = [
        *MTRR, "sim", "--fleet", str(FLEET), "--broker", mosquitto.url, "--speedup", "8", "--rate", "0.5",
        "--quiet", "--mavlink", f"BOAT=udpout:127.0.0.1:{port}", "--mavlink-lose-item", "1",
    ]  # fmt: skip
    sim = subprocess.Popen(
        sim_args,
        env=_env(tmp_path / "sim"),
        stdout=subprocess.DEVNULL,
        stderr=sim_log.open("wb"),
    )
    rng = random.Random(1)
    try:
        wait_for(sim_log, b"simulating", sim)
        wait_for(tmp_path / "bridge-1.log", b"bridging", bridge.proc)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # garbage on the bridge's port
            for _ in range(300):
                s.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200))), ("127.0.0.1", port))
        time.sleep(1.5)  # heartbeats reach the bridge; a first state vector from everyone
        started = serve.mtrr("mission", "start", str(PLAN), "--fleet", str(FLEET))
        assert started.returncode == 0, started.stdout + started.stderr
        # the boat's first task is running on the vehicle: kill the bridge, start it again
        deadline = time.monotonic() + 60
        while boat_phase(tmp_path / "bridge.json").get(BOAT_TASKS[0]) != "running":
            assert time.monotonic() < deadline, (tmp_path / "bridge-1.log").read_text()
            time.sleep(0.05)
        bridge.proc.send_signal(signal.SIGKILL)
        bridge.proc.wait(10)
        time.sleep(0.5)
        bridge.proc = bridge.start()
        deadline = time.monotonic() + 120
        state = ""
        while time.monotonic() < deadline:
            out = serve.mtrr("mission", "status", "mixed", "--json")
            state = json.loads(out.stdout)["result"]["missions"][0]["state"]
            if state != "ACTIVE":
                break
            time.sleep(0.5)
        assert state == "COMPLETED", (tmp_path / f"bridge-{bridge.runs}.log").read_text()[-3000:]
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=15)
        except subprocess.TimeoutExpired:
            sim.kill()
        bridge.proc.send_signal(signal.SIGINT)
        try:
            bridge.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            bridge.proc.kill()
    assert serve.stop() == 0
    summary = sim_log.read_text()
    assert "BOAT (MAVLink system 1): 3 mission uploads" in summary, summary  # one per task, restart or not
    last = (tmp_path / "bridge-2.log").read_text()
    assert "stopped: BOAT:" in last and " 0 errors" in last
    history = History(f"sqlite:///{serve.data / 'history.sqlite'}")
    try:
        assert len(history.dispatches("mixed")) == 2 + 2 + 3
        boat = [
            r.report for r in history.status_reports("mixed") if r.report.vehicle == "BOAT" and r.accepted
        ]
        completed = [r.task for r in boat if r.status.value == "COMPLETED"]
        assert completed == BOAT_TASKS  # each once, in order
        assert all(r.status.value in ("RUNNING", "COMPLETED") for r in boat)
        uploads = [e.report for e in history.events("mixed") if e.report.type == "MISSION_UPLOADED"]
        assert len(uploads) == 3
        assert history.count("state_vectors") > 0
    finally:
        history.close()


def test_one_bridge_process_serves_several_vehicles_from_a_config_file(
    mosquitto: Broker,  # noqa: F811
    tmp_path: Path,
) -> None:
    from mtrr_kg import protocol
    from mtrr_kg.config import BrokerSettings
    from mtrr_kg.transport.mqtt import MqttTransport

    boat, marob = free_udp_port(), free_udp_port()
    (tmp_path / "fleet.ttl").write_text(FLEET.read_text())
    config = tmp_path / "bridges.toml"
    config.write_text(
        f'broker = "{mosquitto.url}"\nfleet = "fleet.ttl"\nstate_dir = "state"\n'
        f'[[vehicle]]\ncodename = "BOAT"\nconnect = "udpin:127.0.0.1:{boat}"\nstate_rate_hz = 5\n'
        f'[[vehicle]]\ncodename = "MAROB"\nconnect = "udpin:127.0.0.1:{marob}"\nstate_rate_hz = 5\n'
    )
    seen: dict[str, float] = {}
    client = MqttTransport(BrokerSettings(url=mosquitto.url), client_id="test-bridges", clean_start=True)
    client.connect(5)

    def on_state(topic: str, payload: bytes) -> None:
        seen.setdefault(protocol.parse_state_vector(topic, payload).vehicle, 0.0)

    client.subscribe(protocol.ALL_STATE, on_state)
    log = tmp_path / "bridges.log"
    bridges = subprocess.Popen(
        [*MTRR, "bridge", "mavlink", "--config", str(config)],
        env=_env(tmp_path),
        stdout=subprocess.DEVNULL,
        stderr=log.open("wb"),
    )
    sim_args = [
        *MTRR, "sim", "--fleet", str(FLEET), "--broker", mosquitto.url, "--quiet", "--rate", "0",
        "--mavlink", f"BOAT=udpout:127.0.0.1:{boat}", "--mavlink", f"MAROB=udpout:127.0.0.1:{marob}",
    ]  # fmt: skip
    sim = subprocess.Popen(sim_args, env=_env(tmp_path), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while set(seen) != {"BOAT", "MAROB"}:
            assert bridges.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)
    finally:
        client.close()
        sim.send_signal(signal.SIGINT)
        bridges.send_signal(signal.SIGINT)
        sim.wait(15)
        bridges.wait(15)
    text = log.read_text()
    assert (
        "bridging BOAT (MAVLink system 1)" in text
        and "bridging MAROB (the first MAVLink system heard)" in text
    )
    assert "stopped: BOAT:" in text and "stopped: MAROB:" in text
    assert (tmp_path / "state" / "BOAT.json").exists() and (tmp_path / "state" / "MAROB.json").exists()


def test_the_bridge_benchmark_runs_and_measures(capsys: pytest.CaptureFixture[str]) -> None:
    from benchmarks import bench_bridge

    bench_bridge.main(["--quick", "--tasks", "1", "--positions", "20"])
    results = json.loads(capsys.readouterr().out)
    for shape in ("goto_2_items", "row_21_items", "goto_2_items_item_1_lost"):
        assert results["uploads"][shape]["upload_ms"]["n"] == 1
    assert results["uploads"]["goto_2_items_item_1_lost"]["upload_ms"]["p50"] >= 500  # the re-request
    assert results["state_vector_latency"]["received"] >= 15


def test_the_operator_aborts_the_mavlink_boat_which_returns_to_launch(
    mosquitto: Broker,  # noqa: F811
    tmp_path: Path,
) -> None:
    serve = Serve(mosquitto, tmp_path / "data", "--no-check-availability", "--http", "127.0.0.1:0")
    port = free_udp_port()
    bridge = Bridge(mosquitto, tmp_path, port)
    sim_args = [
        *MTRR, "sim", "--fleet", str(FLEET), "--broker", mosquitto.url, "--speedup", "2", "--rate", "0.5",
        "--quiet", "--mavlink", f"BOAT=udpout:127.0.0.1:{port}",
    ]  # fmt: skip
    sim_log = tmp_path / "sim.log"
    sim = subprocess.Popen(
        sim_args, env=_env(tmp_path / "sim"), stdout=subprocess.DEVNULL, stderr=sim_log.open("wb")
    )
    history = History(f"sqlite:///{serve.data / 'history.sqlite'}")
    try:
        wait_for(sim_log, b"simulating", sim)
        time.sleep(1.5)
        started = serve.mtrr("mission", "start", str(PLAN), "--fleet", str(FLEET))
        assert started.returncode == 0, started.stdout + started.stderr
        deadline = time.monotonic() + 60
        while boat_phase(tmp_path / "bridge.json").get(BOAT_TASKS[0]) != "running":
            assert time.monotonic() < deadline, (tmp_path / "bridge-1.log").read_text()
            time.sleep(0.05)
        aborted = serve.mtrr("mission", "abort", "mixed", "--vehicle", "BOAT")
        assert aborted.returncode == 0, aborted.stdout + aborted.stderr
        deadline = time.monotonic() + 30
        while boat_phase(tmp_path / "bridge.json").get(BOAT_TASKS[0]) != "aborted":
            assert time.monotonic() < deadline, (tmp_path / "bridge-1.log").read_text()
            time.sleep(0.1)
        deadline = time.monotonic() + 30
        reports: list[str] = []
        while "ABORTED" not in reports:
            assert time.monotonic() < deadline, reports
            reports = [
                r.report.status.value for r in history.status_reports("mixed") if r.report.vehicle == "BOAT"
            ]
            time.sleep(0.2)
    finally:
        history.close()
        for proc in (sim, bridge.proc):
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
    assert serve.stop() == 0
    assert "BOAT (MAVLink system 1): 1 mission uploads" in sim_log.read_text()  # nothing after the abort
    assert reports[0] == "RUNNING" and reports[-1] == "ABORTED"
