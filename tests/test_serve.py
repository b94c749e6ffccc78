"""`mtrr serve` end to end over a real Mosquitto: the operator CLI drives it, the real
`mosquitto_pub`/`mosquitto_sub` clients play a vehicle, and `mtrr sim` completes a mission."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from mtrr_kg.store.history import History
from tests.conftest import EXAMPLES, REPO, unavailable
from tests.mosquitto import Broker, mosquitto  # noqa: F401  (fixture)

pytestmark = pytest.mark.real

MTRR = [sys.executable, "-m", "mtrr_kg"]


def _env(data: Path) -> dict[str, str]:
    # Every MTRR_* setting of the caller is dropped but the test HTTP address (tests/conftest.py):
    # port 8080 may be taken on a shared machine.
    env = {k: v for k, v in os.environ.items() if not k.startswith("MTRR_") or k == "MTRR_HTTP"}
    env["MTRR_DATA"] = str(data)
    # Never the shared default HTTP port 8080 (conftest sets MTRR_HTTP; the filter above dropped it).
    env["MTRR_HTTP"] = os.environ.get("MTRR_HTTP", "127.0.0.1:0")
    env["PYTHONPATH"] = str(REPO)
    return env


class Serve:
    def __init__(self, broker: Broker, data: Path, *extra: str) -> None:
        self.broker = broker
        self.data = data
        self.log = data / "serve.log"
        data.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen(
            [*MTRR, "serve", "--broker", broker.url, "--client-id", f"mtrr-test-{os.getpid()}", *extra],
            env=_env(data),
            stdout=subprocess.DEVNULL,
            stderr=self.log.open("wb"),
        )
        deadline = time.monotonic() + 30
        while b"ready on" not in self.log.read_bytes():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"mtrr serve did not start:\n{self.log.read_text()}")
            time.sleep(0.1)

    def mtrr(self, *args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [*MTRR, *args, "--broker", self.broker.url],
            env=_env(self.data),
            capture_output=True,
            text=True,
            timeout=timeout,
        )

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=30)


@pytest.fixture
def serve(mosquitto: Broker, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Serve]:  # noqa: F811
    # Scripted vehicles (mosquitto_pub, or none at all) cannot answer a status request: those tests
    # start missions without the availability check; the simulator answers, so its test keeps it.
    checked = request.node.get_closest_marker("availability") is not None
    s = Serve(mosquitto, tmp_path / "data", *([] if checked else ["--no-check-availability"]))
    yield s
    if s.proc.poll() is None:
        s.proc.kill()
        s.proc.wait()


def _clients() -> tuple[str, str]:
    pub, sub = shutil.which("mosquitto_pub"), shutil.which("mosquitto_sub")
    if pub is None or sub is None:
        unavailable("mosquitto_pub/mosquitto_sub (Debian mosquitto-clients) are not installed")
    return pub, sub


def _next_message(sub: str, broker: Broker, topic: str, timeout: int = 20) -> dict[str, object]:
    out = subprocess.run(
        [
            sub,
            "-h",
            broker.host,
            "-p",
            str(broker.port),
            "-t",
            topic,
            "-C",
            "1",
            "-W",
            str(timeout),
            "-q",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=timeout + 5,
    )
    assert out.returncode == 0, f"no message on {topic}: {out.stderr}"
    message: dict[str, object] = json.loads(out.stdout)
    return message


def test_real_mosquitto_clients_play_a_vehicle_and_see_the_next_task(serve: Serve) -> None:
    pub, sub = _clients()
    broker = serve.broker
    # A persistent subscriber on the vehicle's task topic, started before the mission.
    listener = subprocess.Popen(
        [
            sub,
            "-h",
            broker.host,
            "-p",
            str(broker.port),
            "-t",
            "mtrr/vehicles/NTNU/tasks",
            "-C",
            "2",
            "-q",
            "1",
            "-W",
            "60",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    time.sleep(0.5)
    started = serve.mtrr(
        "mission", "start", str(EXAMPLES / "plan-relay.ttl"), "--fleet", str(EXAMPLES / "fleet.ttl")
    )
    assert started.returncode == 0, started.stdout + started.stderr
    assert "relay" in started.stdout
    # The first task arrives; the "vehicle" reports it COMPLETED with mosquitto_pub.
    first_line = listener.stdout.readline()  # type: ignore[union-attr]
    first = json.loads(first_line)
    assert first["mission"] == "relay" and first["level"] == "high" and first["seq"] == 1
    report = {
        "vehicle": "NTNU",
        "mission": "relay",
        "task": first["task"],
        "status": "COMPLETED",
        "time": "2026-12-12T10:00:00Z",
        "msg_id": "cli-1",
    }
    subprocess.run(
        [
            pub,
            "-h",
            broker.host,
            "-p",
            str(broker.port),
            "-t",
            "mtrr/vehicles/NTNU/task_status",
            "-q",
            "1",
            "-m",
            json.dumps(report),
        ],
        check=True,
        timeout=10,
    )
    second = json.loads(listener.stdout.readline())  # type: ignore[union-attr]
    listener.wait(timeout=10)
    assert second["seq"] == 2 and second["type"] == "SURVEY" and second["task"] != first["task"]
    status = serve.mtrr("mission", "status", "relay", "--format", "json")
    assert status.returncode == 0, status.stderr
    vehicles = json.loads(status.stdout)["result"]["missions"][0]["vehicles"]
    assert vehicles["NTNU"]["done"] == 1
    assert serve.stop() == 0  # SIGTERM: flush and exit cleanly
    assert "stopped cleanly" in serve.log.read_text()


def test_operator_cli_refuses_explains_aborts_pauses_and_resumes(serve: Serve) -> None:
    bad = serve.mtrr(
        "mission", "start", str(EXAMPLES / "plan-invalid-legacy.ttl"), "--fleet", str(EXAMPLES / "fleet.ttl")
    )
    assert bad.returncode == 1 and "PORTO1" in bad.stderr + bad.stdout
    unreadable = serve.mtrr("mission", "start", str(REPO / "README.md"))
    assert unreadable.returncode == 2 and "README.md" in unreadable.stderr
    assert (
        serve.mtrr(
            "mission", "start", str(EXAMPLES / "plan-relay.ttl"), "--fleet", str(EXAMPLES / "fleet.ttl")
        ).returncode
        == 0
    )
    assert serve.mtrr("mission", "pause", "relay").returncode == 0
    assert "PAUSED" in serve.mtrr("mission", "status", "relay").stdout
    assert serve.mtrr("mission", "resume", "relay").returncode == 0
    aborted = serve.mtrr("mission", "abort", "relay", "--vehicle", "MAROB")
    assert aborted.returncode == 0 and "ABORTED" in aborted.stdout
    again = serve.mtrr("mission", "abort", "relay", "--vehicle", "MAROB")
    assert again.returncode == 1 and "already" in again.stderr
    assert serve.mtrr("mission", "abort", "nope").returncode == 2  # an unknown name (docs/cli.md)


@pytest.mark.availability
def test_serve_and_sim_complete_a_mission_over_mosquitto(serve: Serve, tmp_path: Path) -> None:
    sim = subprocess.Popen(
        [
            *MTRR,
            "sim",
            "--fleet",
            str(EXAMPLES / "fleet.ttl"),
            "--broker",
            serve.broker.url,
            "--speedup",
            "400",
            "--rate",
            "0.2",
            "--quiet",
        ],
        env=_env(tmp_path / "sim"),
        stdout=subprocess.DEVNULL,
        stderr=(tmp_path / "sim.log").open("wb"),
    )
    try:
        sim_log = tmp_path / "sim.log"
        deadline = time.monotonic() + 60
        while b"simulating" not in sim_log.read_bytes():  # subscribed: it can answer REPORT_STATE
            assert sim.poll() is None and time.monotonic() < deadline, sim_log.read_text()
            time.sleep(0.2)
        time.sleep(0.5)  # a first state vector from each vehicle reaches the manager
        started = serve.mtrr(
            "mission", "start", str(EXAMPLES / "plan-trial.ttl"), "--fleet", str(EXAMPLES / "fleet.ttl")
        )
        assert started.returncode == 0, started.stdout + started.stderr
        deadline = time.monotonic() + 120
        state = ""
        while time.monotonic() < deadline:
            out = serve.mtrr("mission", "status", "trial", "--format", "json")
            state = json.loads(out.stdout)["result"]["missions"][0]["state"]
            if state != "ACTIVE":
                break
            time.sleep(1.0)
        assert state == "COMPLETED", (tmp_path / "sim.log").read_text()[-2000:]
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
    assert serve.stop() == 0
    history = History(f"sqlite:///{serve.data / 'history.sqlite'}")
    try:
        assert len(history.dispatches("trial")) == 3 + 8 + 8 + 3
        assert history.count("state_vectors") > 0
    finally:
        history.close()


def test_operator_cli_edits_a_running_plan_and_reassigns_aborted_work(serve: Serve, tmp_path: Path) -> None:
    fig4 = "https://example.org/trondheim/mission/fig4/"
    assert (
        serve.mtrr(
            "mission", "start", str(EXAMPLES / "plan-fig4.ttl"), "--fleet", str(EXAMPLES / "fleet.ttl")
        ).returncode
        == 0
    )
    # The edit is validated by the plan shapes: 9,000 m is deeper than NTNU goes.
    extra = tmp_path / "transit.ttl"
    template = (
        "@prefix mtrr: <https://w3id.org/mtrr#> . @prefix m: <" + fig4 + "> .\n"
        "@prefix geo: <http://www.opengis.net/ont/geosparql#> .\n"
        "@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .\n"
        "m:ntnu-extra a mtrr:HighLevelAction ; mtrr:taskType mtrr:TRANSIT ; mtrr:sequence 1 ;\n"
        '  mtrr:target [ a geo:Geometry ; geo:asWKT "POINT(10.3550 63.4450)"^^geo:wktLiteral ] ;\n'
        '  mtrr:depth "DEPTH"^^xsd:decimal .\n'
    )
    extra.write_text(template.replace("DEPTH", "9000.0"))
    refused = serve.mtrr(
        "mission", "edit", "fig4", "NTNU", "--insert", str(extra), "--after", fig4 + "ntnu-h1"
    )
    assert refused.returncode == 1 and "maximum depth" in refused.stderr, refused.stderr
    extra.write_text(template.replace("DEPTH", "10.0"))
    inserted = serve.mtrr(
        "mission", "edit", "fig4", "NTNU", "--insert", str(extra), "--after", fig4 + "ntnu-h1"
    )
    assert inserted.returncode == 0 and "inserted " + fig4 + "ntnu-extra" in inserted.stdout, inserted.stderr
    skipped = serve.mtrr("mission", "edit", "fig4", "NTNU", "--skip", fig4 + "ntnu-h3")
    assert skipped.returncode == 0 and "withdrawn" in skipped.stdout
    ntnu = [ln for ln in serve.mtrr("mission", "status", "fig4").stdout.splitlines() if "NTNU" in ln]
    assert ntnu and "0/3 done" in ntnu[0], ntnu  # h1, the inserted transit, h2 (h3 skipped)
    # An aborted vehicle's work is not proposed by itself; the operator moves it with --to.
    assert serve.mtrr("mission", "abort", "fig4", "--vehicle", "PORTO1").returncode == 0
    busy = serve.mtrr("mission", "reassign", "fig4", "PORTO1")
    assert busy.returncode == 1 and "no capable vehicle" in busy.stderr, busy.stderr
    moved = serve.mtrr("mission", "reassign", "fig4", "PORTO1", "--to", "PORTO2")
    assert (
        moved.returncode == 0 and "reassigned to https://example.org/trondheim/fleet/PORTO2" in moved.stdout
    )
    assert serve.stop() == 0
    with History(f"sqlite:///{serve.data / 'history.sqlite'}") as history:
        assert [c.kind for c in history.plan_changes("fig4")] == ["edit", "edit", "reassign"]
