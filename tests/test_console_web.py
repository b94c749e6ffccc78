"""The console over HTTP (a real uvicorn on loopback, an in-process bus): pages, access, CSRF,
commands answered with the manager's result, the audit, and the push stream's replay."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import httpx
import pytest
from click.testing import CliRunner
from rdflib import Literal, URIRef
from starlette.requests import Request

from mtrr_kg import protocol, vocab
from mtrr_kg.cli import main
from mtrr_kg.plan import read_rdf
from mtrr_kg.queries import run_select
from mtrr_kg.station import Station
from mtrr_kg.testing import ScriptedFleet
from mtrr_kg.transport import InProcessBus
from mtrr_kg.web.access import OperatorTokens
from mtrr_kg.web.console.sessions import Refused, Sessions
from mtrr_kg.web.server import WebContext, WebServer, WebSettings, create_app
from tests.conftest import DATA, EXAMPLES

ALICE = "alice-token-0123456789"
BOB = "bob-token-9876543210ab"
PLAN = (EXAMPLES / "plan-trial.ttl").read_text()
FLEET = (EXAMPLES / "fleet.ttl").read_text()


@dataclass
class Rig:
    station: Station
    bus: InProcessBus
    fleet: ScriptedFleet
    server: WebServer

    @property
    def url(self) -> str:
        return self.server.url

    def command(self, body: dict[str, Any], token: str | None = ALICE, **kw: Any) -> httpx.Response:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        headers.update(kw.pop("headers", {}))
        return httpx.post(self.url + "/console/api/command", json=body, headers=headers, timeout=30, **kw)

    def station_seq(self) -> int:
        """The console's last event number (read from its snapshot)."""
        return int(httpx.get(self.url + "/console/api/state", timeout=5).json()["seq"])

    def start(self) -> None:
        reply = self.command({"command": "start", "plan": PLAN, "fleet": FLEET})
        assert reply.status_code == 200 and reply.json()["ok"], reply.text
        self.bus.pump()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    bus = InProcessBus()
    fleet = ScriptedFleet(bus)
    station = Station.open(bus, data=tmp_path / "data", threaded_writer=False)
    # The trial's vehicles are registered: reports from unregistered codenames are refused (issue 14.11).
    station.manager.load_fleet(read_rdf(FLEET, name="fleet"))
    tokens = OperatorTokens({"alice": ALICE, "bob": BOB})
    server = WebServer(create_app(WebContext(station, WebSettings("127.0.0.1", 0, tokens))), "127.0.0.1", 0)
    server.start()
    for _ in range(100):
        try:
            httpx.get(server.url + "/console/api/session", timeout=1)
            break
        except httpx.TransportError:
            time.sleep(0.05)
    yield Rig(station, bus, fleet, server)
    server.stop()
    station.close()


def test_the_page_and_its_files_come_from_this_server_only(rig: Rig) -> None:
    page = httpx.get(rig.url + "/console/", timeout=5)
    assert page.status_code == 200 and "mtrr console" in page.text
    csp = page.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "connect-src 'self'" in csp and "frame-ancestors 'none'" in csp
    assert "http" not in page.text.replace("http-equiv", "")  # no absolute URL: nothing elsewhere
    for path in ("/console/static/console.js", "/console/static/console.css", "/console/leaflet/leaflet.js"):
        assert httpx.get(rig.url + path, timeout=5).status_code == 200, path
    assert httpx.get(rig.url + "/", timeout=5, follow_redirects=False).headers["location"] == "/console/"


def test_reading_needs_no_login_on_loopback(rig: Rig) -> None:
    state = httpx.get(rig.url + "/console/api/state", timeout=5).json()
    assert {"epoch", "seq", "fleet", "missions", "alerts", "positions"} <= set(state)


def _request(host: str, headers: dict[str, str] | None = None) -> Request:
    raw = [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    return Request({"type": "http", "client": (host, 5000), "headers": raw, "method": "GET", "path": "/"})


def test_reading_from_another_machine_needs_an_operator() -> None:
    sessions = Sessions(OperatorTokens({"alice": ALICE}))
    sessions.check_read(_request("127.0.0.1"))
    sessions.check_read(_request("::1"))
    with pytest.raises(Refused, match="from another machine needs an operator token"):
        sessions.check_read(_request("192.168.1.20"))
    sessions.check_read(_request("192.168.1.20", {"Authorization": f"Bearer {ALICE}"}))


def test_a_command_without_a_valid_token_is_refused_and_changes_nothing(rig: Rig) -> None:
    rig.start()
    for token, status, message in (
        (None, 401, "log in first"),
        ("wrong-token-0000000000", 401, "unknown operator token"),
    ):
        reply = rig.command({"command": "pause", "mission": "trial"}, token=token)
        assert reply.status_code == status and message in reply.json()["error"]
    assert rig.station.manager.missions["trial"].state.value == "ACTIVE"
    reply = rig.command(
        {"command": "pause", "mission": "trial"}, headers={"Authorization": "Basic x"}, token=None
    )
    assert reply.status_code == 401


def test_commands_are_answered_with_the_managers_result(rig: Rig) -> None:
    rig.start()
    paused = rig.command({"command": "pause", "mission": "trial"})
    assert paused.status_code == 200 and paused.json()["ok"]
    assert paused.json()["result"]["state"] == "PAUSED"
    again = rig.command({"command": "pause", "mission": "trial"})
    assert again.status_code == 200 and not again.json()["ok"]
    assert "only an active mission pauses" in again.json()["error"]
    assert rig.command({"command": "resume", "mission": "trial"}).json()["result"]["state"] == "ACTIVE"
    aborted = rig.command({"command": "abort", "mission": "trial", "vehicle": "MAROB"}, token=BOB).json()
    assert aborted["ok"] and aborted["result"]["vehicles"]["MAROB"]["plan"] == "ABORTED"
    bad = rig.command({"command": "selfdestruct", "mission": "trial"})
    assert bad.status_code == 400 and "unknown command 'selfdestruct'" in bad.json()["error"]
    missing = rig.command({"command": "pause"})
    assert missing.status_code == 400 and "'mission' is required" in missing.json()["error"]
    not_json = httpx.post(
        rig.url + "/console/api/command",
        content=b"pause",
        headers={"Authorization": f"Bearer {ALICE}", "Content-Type": "application/json"},
    )
    assert not_json.status_code == 400 and "not JSON" in not_json.json()["error"]


def test_a_refused_start_shows_the_explanations_of_mtrr_validate(rig: Rig) -> None:
    bad = DATA / "plans" / "target-outside-area.ttl"
    reply = rig.command({"command": "start", "plan": bad.read_text(), "fleet": FLEET})
    body = reply.json()
    assert reply.status_code == 200 and not body["ok"]
    cli = CliRunner().invoke(main, ["validate", str(bad), "--fleet", str(EXAMPLES / "fleet.ttl")])
    assert cli.exit_code == 1
    assert body["result"]["validation"].strip() == cli.stdout.strip()
    assert rig.station.manager.missions == {}


def test_an_upload_above_the_plan_limit_is_refused(rig: Rig) -> None:
    limit = rig.station.manager.limits.max_plan_bytes
    reply = rig.command({"command": "start", "plan": "#" * (3 * limit)})
    assert reply.status_code == 413 and "larger than" in reply.json()["error"]


def test_login_cookie_needs_the_csrf_token_and_the_same_origin(rig: Rig) -> None:
    rig.start()
    with httpx.Client(base_url=rig.url, timeout=10) as browser:
        refused = browser.post("/console/api/login", json={"token": "not-a-token-000000"})
        assert refused.status_code == 401
        login = browser.post("/console/api/login", json={"token": BOB})
        assert login.status_code == 200
        cookie = login.headers["set-cookie"].lower()
        assert "httponly" in cookie and "samesite=strict" in cookie
        csrf = login.json()["result"]["csrf"]
        assert browser.get("/console/api/session").json() == {"operator": "bob", "csrf": csrf, "tokens": True}
        body = {"command": "pause", "mission": "trial"}
        no_csrf = browser.post("/console/api/command", json=body)
        assert no_csrf.status_code == 403 and "CSRF" in no_csrf.json()["error"]
        cross = browser.post(
            "/console/api/command", json=body, headers={"X-CSRF-Token": csrf, "Origin": "http://evil.example"}
        )
        assert cross.status_code == 403 and "cross-site" in cross.json()["error"]
        assert rig.station.manager.missions["trial"].state.value == "ACTIVE"
        ok = browser.post("/console/api/command", json=body, headers={"X-CSRF-Token": csrf})
        assert ok.status_code == 200 and ok.json()["ok"]
        browser.post("/console/api/logout")
        after = browser.post("/console/api/command", json=body, headers={"X-CSRF-Token": csrf})
        assert after.status_code == 401
    commands = rig.station.audit.commands()
    assert [(c.operator, c.command, c.ok) for c in commands][-1] == ("bob", "pause", True)


def test_every_command_is_audited_in_history_and_graph_console_and_mqtt(rig: Rig) -> None:
    rig.start()
    rig.command({"command": "pause", "mission": "trial"})
    rig.command({"command": "pause", "mission": "trial"}, token=BOB)  # refused: already paused
    # The MQTT channel's commands too: operator unknown to this branch's parser, so anonymous.
    rig.bus.publish(protocol.COMMANDS, protocol.command_message("r-1", "resume", "trial"))
    rig.bus.pump()
    alert = next(
        a for a in httpx.get(rig.url + "/console/api/state").json()["alerts"] if a["kind"] == "mission_paused"
    )
    acked = rig.command({"command": "acknowledge", "alert": alert["id"]})
    assert acked.json()["ok"] and acked.json()["result"]["alert"]["acknowledged"] == "alice"
    rows = [(c.operator, c.via, c.command, c.mission, c.ok) for c in rig.station.audit.commands()]
    assert rows == [
        ("alice", "console", "start", "trial", True),
        ("alice", "console", "pause", "trial", True),
        ("bob", "console", "pause", "trial", False),
        ("anonymous", "mqtt", "resume", "trial", True),
        ("alice", "console", "acknowledge", "trial", True),
    ]
    start = rig.station.audit.commands()[0]
    assert start.args["plan"].endswith("bytes>")  # the plan's size, not its text
    refused = rig.station.audit.commands()[2]
    assert "only an active mission pauses" in refused.result
    graph = rig.station.graph
    rows_g = run_select(graph, "analyst/operator-commands")
    got = [(str(r["command"]), str(r["operator"]), cast(Literal, r["succeeded"]).toPython()) for r in rows_g]
    assert got == [(c, o, ok) for o, _, c, _, ok in rows]
    mission_iri = URIRef(rig.station.manager.missions["trial"].mission.iri)
    assert all(r.get("mission") == mission_iri for r in rows_g)
    assert vocab.OperatorCommand == URIRef("https://w3id.org/mtrr#OperatorCommand")


# ---------------------------------------------------------------------- the push stream
def _read_events(lines: Iterator[str], count: int) -> list[tuple[str, str, dict[str, Any]]]:
    """The next ``count`` SSE events (id, type, data) from a streaming response's lines."""
    out: list[tuple[str, str, dict[str, Any]]] = []
    fields: dict[str, str] = {}
    for line in lines:
        if line == "":
            if "data" in fields:
                out.append((fields.get("id", ""), fields.get("event", "message"), json.loads(fields["data"])))
                if len(out) == count:
                    return out
            fields = {}
        elif not line.startswith(":"):
            key, _, value = line.partition(":")
            fields[key] = fields.get(key, "") + value.removeprefix(" ")
    return out


def test_push_stream_replays_what_a_reconnecting_client_missed_without_gap_or_duplicate(rig: Rig) -> None:
    with httpx.stream("GET", rig.url + "/console/api/events", timeout=10) as response:
        first = response.iter_lines()
        ((snap_id, kind, snapshot),) = _read_events(first, 1)
        assert kind == "snapshot" and snap_id == f"{snapshot['epoch']}:{snapshot['seq']}"
        rig.fleet.state("NTNU", lat=63.4401)
        ((seen_id, kind, data),) = _read_events(first, 1)
        assert kind == "vehicle" and data["lat"] == 63.4401, data
    # While disconnected: three more positions and a mission start.
    for lat in (63.4402, 63.4403, 63.4404):
        rig.fleet.state("NTNU", lat=lat)
    rig.start()
    epoch, seq = seen_id.split(":")
    with httpx.stream(
        "GET", rig.url + "/console/api/events", headers={"Last-Event-ID": seen_id}, timeout=10
    ) as response:
        behind = rig.station_seq() - int(seq)
        assert behind > 4  # three positions, a mission, its alerts and fleet changes
        lines = response.iter_lines()
        missed = _read_events(lines, behind)
        ids = [int(i.split(":")[1]) for i, _, _ in missed]
        assert ids == list(range(int(seq) + 1, int(seq) + behind + 1))  # no gap, no duplicate
        assert [d["lat"] for _, t, d in missed if t == "vehicle"] == [63.4402, 63.4403, 63.4404]
        assert [d["state"] for _, t, d in missed if t == "mission"][-1] == "ACTIVE"
        # Then live events follow on the same stream, numbered on.
        rig.fleet.state("NTNU", lat=63.4405)
        live = _read_events(lines, 1)
        assert int(live[0][0].split(":")[1]) == int(seq) + behind + 1
    # A client of an earlier run of the server (another epoch) starts over from a snapshot.
    with httpx.stream(
        "GET", rig.url + "/console/api/events", headers={"Last-Event-ID": "0ld:3"}, timeout=10
    ) as response:
        ((_, kind, snap),) = _read_events(response.iter_lines(), 1)
        assert kind == "snapshot" and snap["epoch"] == epoch
        assert [m["mission"] for m in snap["missions"]] == ["trial"]


def test_a_proposal_is_shown_with_its_candidates_and_accepted_from_the_console(rig: Rig) -> None:
    rig.start()
    rig.fleet.report("PORTO1", "FAILED")
    state = httpx.get(rig.url + "/console/api/state", timeout=5).json()
    (mission,) = state["missions"]
    (proposal,) = mission["proposals"]
    assert proposal["vehicle"] == "PORTO1" and proposal["actions"]
    candidates = [c["vehicle"] for c in proposal["candidates"]]
    assert candidates, proposal
    assert any(a["kind"] == "reassignment_proposed" and a["severity"] == "warning" for a in state["alerts"])
    chosen = candidates[0]
    reply = rig.command({"command": "reassign", "mission": "trial", "vehicle": "PORTO1", "to": chosen})
    assert reply.status_code == 200 and reply.json()["ok"], reply.text
    rig.bus.pump()
    pending = reply.json()["result"]["pending"]  # what the chosen vehicle could not take
    (mission,) = httpx.get(rig.url + "/console/api/state", timeout=5).json()["missions"]
    assert mission["changes"] == 1
    assert [a for p in mission["proposals"] for a in p["actions"]] == [a.rsplit("/", 1)[-1] for a in pending]
    target = next(v for v in mission["vehicles"] if v["vehicle"] == chosen)
    assert any(t["copy_of"] for t in target["tasks"])  # the reassigned copies, named as such
    declined = rig.command({"command": "reassign", "mission": "trial", "vehicle": "PORTO1", "decline": True})
    assert declined.status_code == 200 and declined.json()["ok"] is bool(pending)
    (mission,) = httpx.get(rig.url + "/console/api/state", timeout=5).json()["missions"]
    assert mission["proposals"] == []


def test_tiles_are_an_opt_in_url_template_allowed_by_the_page_policy() -> None:
    from mtrr_kg.errors import InputError
    from mtrr_kg.web.console import _security_headers, check_tiles

    url = "https://tiles.example/{z}/{x}/{y}.png"
    assert check_tiles(url) == url
    for bad in ("ftp://x/{z}/{x}/{y}", "https://tiles.example/{z}/{x}.png", "tiles/{z}/{x}/{y}"):
        with pytest.raises(InputError, match="--tiles"):
            check_tiles(bad)
    assert "img-src 'self' data:;" in _security_headers(None)["Content-Security-Policy"]
    assert "img-src 'self' data: https://tiles.example;" in _security_headers(url)["Content-Security-Policy"]


# ---------------------------------------------------------------------- upload of other tools' plans
def _upload(rig: Rig, name: str, vehicles: str, **extra: Any) -> httpx.Response:
    import base64

    folder = DATA / "interchange" / ("qgc" if name.endswith(".plan") else "neptus")
    data = base64.b64encode((folder / name).read_bytes()).decode()
    body = {"command": "start", "plan_file": data, "plan_name": name, "vehicles": vehicles, **extra}
    return rig.command(body)


def test_a_qgroundcontrol_or_neptus_upload_is_converted_then_started(rig: Rig) -> None:
    # Vehicle IRIs from the fleet registry (the rig loaded the example fleet).
    qgc = _upload(rig, "waypoint-submarine.plan", "NTNU")
    assert qgc.status_code == 200 and qgc.json()["ok"], qgc.text
    neptus = _upload(rig, "rows.nmis", "auv-1=PORTO1")
    assert neptus.status_code == 200 and neptus.json()["ok"], neptus.text
    started = {m for m in rig.station.manager.missions}
    assert len(started) == 2
    commands = [c.command for c in rig.station.audit.commands()]
    assert commands.count("start") == 2


def test_a_foreign_plan_that_cannot_be_taken_is_refused_with_the_importers_reason(rig: Rig) -> None:
    # Converted fine, refused by validation: the same explanation as `mtrr validate`.
    hover = _upload(rig, "loiter-time.plan", "NTNU")
    assert hover.status_code == 200 and not hover.json()["ok"]
    assert "HOVER needs a vehicle of class USV; NTNU is not one" in hover.json()["result"]["validation"]
    # Not convertible: 400 naming the file's problem; nothing started.
    aerial = _upload(rig, "aerial.plan", "NTNU")
    assert aerial.status_code == 400 and "aerial" in aerial.json()["error"]
    unknown = _upload(rig, "goto.nmis", "auv-1=NOBODY")
    assert unknown.status_code == 400 and "NOBODY" in unknown.json()["error"]
    missing = _upload(rig, "goto.nmis", "")
    assert missing.status_code == 400 and "give the vehicles" in missing.json()["error"]
    garbled = rig.command({"command": "start", "plan_file": "@@", "plan_name": "x.plan", "vehicles": "NTNU"})
    assert garbled.status_code == 400 and "not base64" in garbled.json()["error"]
    assert rig.station.manager.missions == {}
