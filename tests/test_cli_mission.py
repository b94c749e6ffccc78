"""`mtrr mission …` and `mtrr watch` against a running `mtrr serve` over a real Mosquitto, as an
operator meets them: refusals explained as `mtrr validate` explains them (issue 13.4); a status that
shows what is open, a live watch, and serve's log of each mission's life (issue 13.6)."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from mtrr_kg.store.history import History
from tests.conftest import DATA, EXAMPLES
from tests.mosquitto import Broker, mosquitto  # noqa: F401  (fixture)
from tests.test_serve import MTRR, Serve, _clients, _env, serve  # noqa: F401  (fixture)

pytestmark = pytest.mark.real

FLEET = str(EXAMPLES / "fleet.ttl")
FIG4 = "https://example.org/trondheim/mission/fig4/"


def _validate(serve: Serve, *args: str) -> tuple[int, list[str]]:  # noqa: F811
    """`mtrr validate ARGS`: its exit code and problem lines (text format) without their bullet."""
    out = subprocess.run(
        [*MTRR, "validate", *args], env=_env(serve.data), capture_output=True, text=True, timeout=60
    )
    return out.returncode, [line[2:] for line in out.stdout.splitlines() if line.startswith("- ")]


def test_start_and_edit_refusals_explain_as_validate_does(serve: Serve, tmp_path: Path) -> None:  # noqa: F811
    too_deep = str(DATA / "plans" / "too-deep.ttl")
    code, expected = _validate(serve, too_deep, "--fleet", FLEET)
    assert code == 1 and expected and all("action https://" in p for p in expected), expected
    refused = serve.mtrr("mission", "start", too_deep, "--fleet", FLEET)
    assert refused.returncode == 1
    for problem in expected:  # word for word, action name included
        assert problem in refused.stdout + refused.stderr, (problem, refused.stdout, refused.stderr)

    # An edit is refused with the line `mtrr validate` gives the plan as it would be after it.
    assert serve.mtrr("mission", "start", str(EXAMPLES / "plan-fig4.ttl"), "--fleet", FLEET).returncode == 0
    extra = (
        "@prefix mtrr: <https://w3id.org/mtrr#> . @prefix m: <" + FIG4 + "> .\n"
        "@prefix fleet: <https://example.org/trondheim/fleet/> .\n"
        "@prefix geo: <http://www.opengis.net/ont/geosparql#> .\n"
        "@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .\n"
        "m:ntnu-extra a mtrr:HighLevelAction ; mtrr:taskType mtrr:TRANSIT ; mtrr:sequence 1 ;\n"
        '  mtrr:target [ a geo:Geometry ; geo:asWKT "POINT(10.3550 63.4450)"^^geo:wktLiteral ] ;\n'
        '  mtrr:depth "9000.0"^^xsd:decimal .\n'
    )
    insert = tmp_path / "deep.ttl"
    insert.write_text(extra)
    after = tmp_path / "fig4-after.ttl"  # what the plan would be: fig4 with the action given to NTNU
    after.write_text(
        (EXAMPLES / "plan-fig4.ttl").read_text()
        + "\n"
        + extra.replace("mtrr:sequence 1", "mtrr:sequence 9 ; mtrr:assignedTo fleet:NTNU")
        + f"<{FIG4}plan> mtrr:hasAction <{FIG4}ntnu-extra> .\n"
    )
    expected = [p for p in _validate(serve, str(after), "--fleet", FLEET)[1] if "9000" in p]
    assert len(expected) == 1 and "ntnu-extra" in expected[0], expected
    edited = serve.mtrr("mission", "edit", "fig4", "NTNU", "--insert", str(insert))
    assert edited.returncode == 1
    assert expected[0] in edited.stderr, (expected[0], edited.stderr)


def test_status_shows_what_is_open_watch_follows_and_serve_logs_each_mission(
    serve: Serve,  # noqa: F811
    tmp_path: Path,
) -> None:
    pub, _sub = _clients()
    empty = serve.mtrr("mission", "status")
    assert empty.returncode == 0 and empty.stdout.strip() == "no missions", empty.stdout + empty.stderr
    watch_err = tmp_path / "watch.err"
    watcher = subprocess.Popen(
        [*MTRR, "watch", "--broker", serve.broker.url, "--format", "json"],
        env=_env(serve.data),
        stdout=subprocess.PIPE,
        stderr=watch_err.open("wb"),
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        while b"watching" not in watch_err.read_bytes():
            assert watcher.poll() is None and time.monotonic() < deadline, watch_err.read_text()
            time.sleep(0.1)
        # fig4, with PORTO2's first step waiting for NTNU's first action.
        plan = tmp_path / "fig4-waits.ttl"
        plan.write_text(
            (EXAMPLES / "plan-fig4.ttl").read_text()
            + f"\n<{FIG4}porto2-l1> <https://w3id.org/mtrr#dependsOn> "
            f"<{FIG4}ntnu-h1> .\n"
        )
        assert serve.mtrr("mission", "start", str(plan), "--fleet", FLEET).returncode == 0
        too_deep = str(DATA / "plans" / "too-deep.ttl")
        assert serve.mtrr("mission", "start", too_deep, "--fleet", FLEET).returncode == 1
        failed = {
            "vehicle": "PORTO1",
            "mission": "fig4",
            "task": FIG4 + "porto1-l1",
            "status": "FAILED",
            "time": datetime.now(UTC).isoformat().replace("+00:00", "Z"),
            "msg_id": "porto1-failed-1",
        }
        host, port = serve.broker.host, str(serve.broker.port)
        out = subprocess.run(
            [
                pub,
                "-h",
                host,
                "-p",
                port,
                "-t",
                "mtrr/vehicles/PORTO1/task_status",
                "-q",
                "1",
                "-m",
                json.dumps(failed),
            ],
            capture_output=True,
            timeout=30,
        )
        assert out.returncode == 0, out.stderr
        # The rules run once a second: the failure becomes an open VehicleUnableToFulfill event.
        deadline = time.monotonic() + 20
        while True:
            status = serve.mtrr("mission", "status", "fig4")
            if "open event: VehicleUnableToFulfill" in status.stdout or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        text = status.stdout
        assert "open event: VehicleUnableToFulfill (critical) PORTO1" in text, text
        assert "proposed for reassignment: the work of PORTO1" in text, text
        assert "accept: mtrr mission reassign fig4 PORTO1 --to VEHICLE" in text, text
        assert f"waiting: {FIG4}porto2-l1 (PORTO2) for {FIG4}ntnu-h1" in text, text
        as_json = json.loads(serve.mtrr("mission", "status", "fig4", "--json").stdout)
        [m] = as_json["result"]["missions"]
        assert [p["vehicle"] for p in m["proposals"]] == ["PORTO1"]
        assert m["waiting"] == [
            {"task": FIG4 + "porto2-l1", "vehicle": "PORTO2", "depends_on": [FIG4 + "ntnu-h1"]}
        ]
        assert [e["class"] for e in m["events"]] == ["VehicleUnableToFulfill"]
        assert serve.mtrr("mission", "pause", "fig4").returncode == 0
        assert serve.mtrr("mission", "abort", "fig4").returncode == 0
        time.sleep(1.0)  # let the last notifications reach the watcher
    finally:
        watcher.send_signal(signal.SIGTERM)
        lines, _ = watcher.communicate(timeout=30)
    assert watcher.returncode == 0, watch_err.read_text()
    seen = [json.loads(line) for line in lines.splitlines()]  # one JSON object per line
    kinds = [n["kind"] for n in seen]
    for kind in (
        "mission_started",
        "mission_refused",
        "task_failed",
        "reassignment_proposed",
        "event_inferred",
        "mission_paused",
        "mission_aborted",
    ):
        assert kind in kinds, (kind, kinds)
    assert serve.stop() == 0
    log = serve.log.read_text()
    mission_log = [line for line in log.splitlines() if " INFO mtrr.missions: " in line]
    for kind in (
        "mission_started mission fig4",
        "mission_refused mission too-deep",
        "mission_paused mission fig4",
    ):
        assert any(kind in line for line in mission_log), (kind, mission_log)
    assert any("mission_aborted mission fig4: aborted (operator)" in line for line in mission_log), (
        mission_log
    )


def test_serve_clock_tolerance_flags_and_refuses_a_vector_stamped_ahead(
    mosquitto: Broker,  # noqa: F811
    tmp_path: Path,
) -> None:
    pub, _sub = _clients()
    s = Serve(mosquitto, tmp_path / "data", "--no-check-availability", "--clock-tolerance", "5")
    try:
        assert s.mtrr("fleet", "load", FLEET).returncode == 0  # NTNU is a registered vehicle
        ahead = datetime.now(UTC) + timedelta(seconds=15)  # accepted by the default 30 s, not by 5 s
        vector = {
            "vehicle": "NTNU",
            "time": ahead.isoformat().replace("+00:00", "Z"),
            "lat": 63.44,
            "lon": 10.35,
            "depth": 5.0,
            "altitude": 20.0,
            "speed": 1.0,
            "heading": 90.0,
            "msg_id": "ahead-1",
        }
        host, port = mosquitto.host, str(mosquitto.port)
        topic = "mtrr/vehicles/NTNU/state"
        out = subprocess.run(
            [pub, "-h", host, "-p", port, "-t", topic, "-q", "1", "-m", json.dumps(vector)],
            capture_output=True,
            timeout=30,
        )
        assert out.returncode == 0, out.stderr
        deadline = time.monotonic() + 20
        while "ahead of the manager's clock" not in s.log.read_text() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert "ahead of the manager's clock (tolerance 5 s)" in s.log.read_text()
        assert s.stop() == 0
    finally:
        if s.proc.poll() is None:
            s.proc.kill()
            s.proc.wait()
    with History(f"sqlite:///{s.data / 'history.sqlite'}") as history:
        assert history.count("state_vectors") == 0
        skew = [n for n in history.notifications() if n.kind == "clock_skew"]
    assert len(skew) == 1 and skew[0].vehicle == "NTNU" and skew[0].detail["tolerance_s"] == 5.0
