"""`mtrr mission start FILE.plan|FILE.nmis --vehicle …` against a running `mtrr serve` over a real
Mosquitto: the file is converted, then validated by the manager with the same explanations as a
Turtle plan; without --fleet the vehicles' IRIs come from the manager's registry."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import DATA, EXAMPLES
from tests.mosquitto import Broker, mosquitto  # noqa: F401  (fixture)
from tests.test_serve import Serve

pytestmark = pytest.mark.real

QGC = DATA / "interchange" / "qgc"
NEPTUS = DATA / "interchange" / "neptus"
FLEET = str(EXAMPLES / "fleet.ttl")


@pytest.fixture
def serve(mosquitto: Broker, tmp_path: Path) -> Iterator[Serve]:  # noqa: F811
    # --no-http: Serve's environment drops MTRR_* (MTRR_HTTP too), so the default port 8080 could be
    # taken by another server on the machine; this test needs no HTTP.
    s = Serve(mosquitto, tmp_path / "data", "--no-check-availability", "--no-http")
    yield s
    if s.proc.poll() is None:
        s.proc.kill()
        s.proc.wait()


def test_mission_start_converts_validates_and_starts_foreign_plans(serve: Serve) -> None:
    refused = serve.mtrr(
        "mission", "start", str(QGC / "loiter-time.plan"), "--vehicle", "NTNU", "--fleet", FLEET
    )
    assert refused.returncode == 1, refused.stderr + refused.stdout
    assert "HOVER needs a vehicle of class USV; NTNU is not one" in refused.stdout + refused.stderr

    started = serve.mtrr(
        "mission", "start", str(QGC / "waypoint-submarine.plan"), "--vehicle", "NTNU", "--fleet", FLEET
    )
    assert started.returncode == 0, started.stderr + started.stdout
    assert "mission 'waypoint-submarine' started; first tasks: NTNU:" in started.stdout

    # No --fleet: PORTO1 joined the registry with the fleet above; its IRI comes from there.
    neptus = serve.mtrr("mission", "start", str(NEPTUS / "rows.nmis"), "--vehicle", "auv-1=PORTO1")
    assert neptus.returncode == 0, neptus.stderr + neptus.stdout
    assert "mission 'rows' started; first tasks: PORTO1:" in neptus.stdout

    # The same Neptus file again, under another id, with RPM speeds converted.
    again = serve.mtrr(
        "mission",
        "start",
        str(NEPTUS / "rpm.nmis"),
        "--vehicle",
        "auv-1=PORTO2",
        "--mission",
        "rpm-2",
        "--rpm-per-mps",
        "800",
    )
    assert again.returncode == 0 and "mission 'rpm-2' started" in again.stdout, again.stderr + again.stdout
    turtle_with_vehicle = serve.mtrr(
        "mission", "start", str(EXAMPLES / "plan-relay.ttl"), "--vehicle", "MAROB"
    )
    assert turtle_with_vehicle.returncode == 2 and "go with a QGroundControl" in turtle_with_vehicle.stderr

    unknown = serve.mtrr("mission", "start", str(NEPTUS / "goto.nmis"), "--vehicle", "auv-1=NOBODY")
    assert unknown.returncode == 2 and "vehicle 'NOBODY' is not in the fleet" in unknown.stderr

    no_vehicle = serve.mtrr("mission", "start", str(QGC / "waypoint-submarine.plan"))
    assert no_vehicle.returncode == 2 and "needs --vehicle" in no_vehicle.stderr
    malformed = serve.mtrr(
        "mission", "start", str(QGC / "no-items.plan"), "--vehicle", "NTNU", "--fleet", FLEET
    )
    assert malformed.returncode == 2 and "no-items.plan: the mission has no items" in malformed.stderr
