"""`mtrr fleet …` and the availability check end to end over a real Mosquitto: a `mtrr serve`
subprocess with `--check-availability`, a `mtrr sim` subprocess whose MAROB is silent, and the
operator commands run in-process (click's CliRunner) against them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from mtrr_kg.cli import main
from tests.conftest import EXAMPLES, REPO
from tests.mosquitto import Broker, mosquitto  # noqa: F401  (fixture)

pytestmark = pytest.mark.real

MTRR = [sys.executable, "-m", "mtrr_kg"]
FLEET = EXAMPLES / "fleet.ttl"


def _env(data: Path) -> dict[str, str]:
    # Every MTRR_* setting of the caller is dropped but the test HTTP address (tests/conftest.py):
    # port 8080 may be taken on a shared machine.
    env = {k: v for k, v in os.environ.items() if not k.startswith("MTRR_") or k == "MTRR_HTTP"}
    env["MTRR_DATA"] = str(data)
    env["PYTHONPATH"] = str(REPO)
    return env


class Process:
    """A `mtrr …` subprocess whose stderr goes to ``log``; ready once ``ready`` appears there."""

    def __init__(self, args: list[str], data: Path, log: Path, ready: bytes) -> None:
        self.log = log
        self.proc = subprocess.Popen(
            [*MTRR, *args], env=_env(data), stdout=subprocess.DEVNULL, stderr=log.open("wb")
        )
        deadline = time.monotonic() + 30
        # A subprocess announces readiness only on its log: poll the file (as tests/test_serve.py).
        while ready not in log.read_bytes():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"{args[0]} did not start:\n{log.read_text()}")
            time.sleep(0.1)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=30)


@pytest.fixture
def data(tmp_path: Path) -> Path:
    folder = tmp_path / "data"
    folder.mkdir()
    return folder


def serve(broker: Broker, data: Path, n: int) -> Process:
    return Process(
        [
            "serve",
            "--broker",
            broker.url,
            "--client-id",
            f"mtrr-fleet-test-{os.getpid()}",
            "--check-availability",
            "--refresh-timeout",
            "2",
        ],
        data,
        data / f"serve{n}.log",
        b"ready on",
    )


@pytest.fixture
def processes() -> Iterator[list[Process]]:
    started: list[Process] = []
    yield started
    for p in started:
        if p.proc.poll() is None:
            p.proc.kill()
            p.proc.wait()


def mtrr(broker: Broker, *args: str) -> Result:
    return CliRunner().invoke(main, [*args, "--broker", broker.url, "--timeout", "15"])


def test_fleet_registry_and_a_silent_vehicle_refusing_the_start(
    mosquitto: Broker,  # noqa: F811
    data: Path,
    tmp_path: Path,
    processes: list[Process],
) -> None:
    processes.append(serve(mosquitto, data, 1))
    empty = mtrr(mosquitto, "fleet", "list")
    assert empty.exit_code == 0 and "no vehicle in the fleet registry" in empty.output

    loaded = mtrr(mosquitto, "fleet", "load", str(FLEET))
    assert loaded.exit_code == 0, loaded.output
    assert "loaded: MAROB, NTNU, PORTO1, PORTO2" in loaded.output
    bad = tmp_path / "bad.ttl"
    bad.write_text("@prefix mtrr: <https://w3id.org/mtrr#> . <urn:x:v> a mtrr:AUV ; mtrr:maxDepth -5 .\n")
    refused = mtrr(mosquitto, "fleet", "load", str(bad))
    assert refused.exit_code == 1 and "does not conform" in refused.output
    unreadable = mtrr(mosquitto, "fleet", "load", str(REPO / "README.md"))
    assert unreadable.exit_code == 2

    # Vehicles that send nothing unasked (rate 0); MAROB has lost contact from the start.
    processes.append(
        Process(
            [
                "sim",
                "--fleet",
                str(FLEET),
                "--broker",
                mosquitto.url,
                "--rate",
                "0",
                "--silence",
                "MAROB:0",
                "--quiet",
                "--client-id",
                f"mtrr-fleet-sim-{os.getpid()}",
            ],
            data,
            data / "sim.log",
            b"simulating",
        )
    )
    listed = mtrr(mosquitto, "fleet", "list")
    assert listed.exit_code == 0
    ntnu = next(line for line in listed.output.splitlines() if line.startswith("NTNU"))
    assert ntnu.split()[:4] == ["NTNU", "AUV", "high", "stale"] and "never" in ntnu

    status = mtrr(mosquitto, "fleet", "status", "--refresh", "--format", "json")
    assert status.exit_code == 0, status.output
    rows = json.loads(status.output)["result"]["vehicles"]
    assert {r["codename"]: r["availability"] for r in rows} == {
        "MAROB": "unreachable",
        "NTNU": "available",
        "PORTO1": "available",
        "PORTO2": "available",
    }

    # No --fleet: the registry knows the relay's vehicles. MAROB stays silent: refused, named.
    started = mtrr(mosquitto, "mission", "start", str(EXAMPLES / "plan-relay.ttl"))
    assert started.exit_code == 1, started.output
    assert "mission 'relay' refused" in started.output
    assert "vehicle MAROB is unreachable" in started.output
    assert "NTNU is" not in started.output

    shown = mtrr(mosquitto, "fleet", "show", "NTNU")
    assert shown.exit_code == 0 and "Fridtjof" in shown.output
    assert "availability: available" in " ".join(shown.output.split())
    removed = mtrr(mosquitto, "fleet", "remove", "PORTO1")
    assert removed.exit_code == 0 and "removed: PORTO1" in removed.output
    missing = mtrr(mosquitto, "fleet", "show", "PORTO1")
    assert missing.exit_code == 2 and "no vehicle 'PORTO1'" in missing.output

    # The registry survives a restart of the manager (the embedded graph on disk).
    assert processes[0].stop() == 0
    processes.append(serve(mosquitto, data, 2))
    again = mtrr(mosquitto, "fleet", "list", "--format", "json")
    assert again.exit_code == 0, again.output
    names = [r["codename"] for r in json.loads(again.output)["result"]["vehicles"]]
    assert names == ["MAROB", "NTNU", "PORTO2"]
