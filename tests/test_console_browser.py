"""The operator console in a real browser: headless Chromium (Debian) against a real ``mtrr serve`` on
a private Mosquitto, with the simulator flying the trial mission.

Mandatory in CI (``real``): ``.ci/run`` installs chromium and chromium-driver.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.browser import (
    ServeProcess,
    SimProcess,
    chrome,
    chrome_paths,
    console_stats,
    login,
    marker_positions,
    outside_loopback,
    requested_urls,
    wait_for,
    write_tokens,
)
from tests.conftest import DATA, EXAMPLES, free_port
from tests.mosquitto import Broker, mosquitto  # noqa: F401  (fixture)

pytestmark = pytest.mark.real

ALICE = "alice-console-token-0123"
TRIAL = ("MAROB", "NTNU", "PORTO1", "PORTO2")
#: Where a screenshot of the console mid-mission is saved when set (docs/console.png is made so).
SCREENSHOT = os.environ.get("MTRR_CONSOLE_SCREENSHOT")

COMPLETED_TASKS = (
    "return document.querySelectorAll(\".mission[data-mission='trial'] li[data-state='COMPLETED']\").length"
)
PAUSE_DISABLED = "return document.querySelector(\"button[data-command='pause']\").disabled"
#: Records in the page the moment (its clock: the same machine's) the mission shows PAUSED.
WATCH_PAUSE = (
    "window.pausedAt = null; const t = setInterval(() => {"
    " const m = document.querySelector(\".mission[data-mission='trial']\");"
    " if (m && m.dataset.state === 'PAUSED') { window.pausedAt = Date.now(); clearInterval(t); } }, 5);"
)


def start_trial(url: str) -> None:
    reply = httpx.post(
        url + "/console/api/command",
        json={
            "command": "start",
            "plan": (EXAMPLES / "plan-trial.ttl").read_text(),
            "fleet": (EXAMPLES / "fleet.ttl").read_text(),
        },
        headers={"Authorization": f"Bearer {ALICE}"},
        timeout=60,
    )
    assert reply.status_code == 200 and reply.json()["ok"], reply.text


def mission_state(web: Any, mission: str = "trial") -> str | None:
    state: str | None = web.execute_script(
        "const m = document.querySelector(`.mission[data-mission='${arguments[0]}']`);"
        "return m ? m.dataset.state : null;",
        mission,
    )
    return state


@pytest.fixture
def station(mosquitto: Broker, tmp_path: Path) -> Iterator[tuple[ServeProcess, SimProcess]]:  # noqa: F811
    chrome_paths()
    tokens = write_tokens(tmp_path / "tokens", {"alice": ALICE})
    http = f"127.0.0.1:{free_port()}"  # fixed: a restarted server must come back on the same address
    serve = ServeProcess(mosquitto, tmp_path / "data", http, "--operator-token-file", str(tokens))
    sim = SimProcess(mosquitto, tmp_path / "sim", EXAMPLES / "fleet.ttl", "--speedup", "25", "--rate", "0.1")
    try:
        yield serve, sim
    finally:
        sim.stop()
        serve.stop()


def test_the_console_follows_the_trial_mission_live_in_two_browsers(
    station: tuple[ServeProcess, SimProcess],
) -> None:
    serve, _ = station
    with chrome() as first, chrome() as second:
        first.get(serve.url + "/console/")
        wait_for(lambda: console_stats(first).get("snapshots"), 20, "the first snapshot")
        start_trial(serve.url)

        # The four trial vehicles are on the map, and they move.
        def all_four() -> dict[str, tuple[float, float]] | None:
            positions = marker_positions(first)
            return positions if set(TRIAL) <= set(positions) else None

        seen = wait_for(all_four, 30, "the four trial vehicles on the map")
        assert seen is not None  # wait_for returns only a truthy answer
        wait_for(
            lambda: sum(marker_positions(first)[c] != seen[c] for c in TRIAL) >= 3, 30, "vehicles moving"
        )
        # A COMPLETED reported by a vehicle appears in the mission's task list.
        wait_for(lambda: first.execute_script(COMPLETED_TASKS), 60, "a COMPLETED task in the task list")
        if SCREENSHOT:  # a little further into the mission: a few tasks done, trails drawn
            wait_for(lambda: first.execute_script(COMPLETED_TASKS) >= 4, 60, "four COMPLETED tasks")
            first.save_screenshot(SCREENSHOT)

        # Without logging in, the second browser is read-only: a command is refused by the server.
        second.get(serve.url + "/console/")
        wait_for(lambda: mission_state(second) == "ACTIVE", 20, "the mission in the second browser")
        refused = second.execute_async_script(
            "const done = arguments[arguments.length - 1];"
            "window.mtrrConsole.send({command: 'pause', mission: 'trial'}).then(done);"
        )
        assert refused["ok"] is False and "log in first" in refused["error"]
        assert "Refused" in second.find_element("id", "result").text
        assert second.execute_script(PAUSE_DISABLED)
        assert mission_state(first) == "ACTIVE"

        # A pause made in the first browser is seen by the second within 1 s.
        login(first, ALICE)
        wait_for(lambda: not first.execute_script(PAUSE_DISABLED), 10, "the pause button enabled")
        second.execute_script(WATCH_PAUSE)
        first.find_element("css selector", "button[data-command='pause']").click()
        clicked = first.execute_script("return Date.now()")
        first.find_element("id", "confirm-yes").click()
        paused_at = wait_for(
            lambda: second.execute_script("return window.pausedAt"), 5, "the pause in browser 2"
        )
        assert paused_at - clicked <= 1000, f"second browser saw the pause {paused_at - clicked} ms later"
        print(f"second browser saw the pause {paused_at - clicked} ms after the click in the first")
        wait_for(lambda: "Done" in first.find_element("id", "result").text, 5, "the manager's answer")
        assert "PAUSED" in first.find_element("id", "result").text

        # A start from the page with a plan that does not conform: refused, with `mtrr validate`'s words.
        bad = DATA / "plans" / "target-outside-area.ttl"
        first.find_element("css selector", "#start").find_element("xpath", "..").click()  # open <details>
        first.find_element("id", "plan-file").send_keys(str(bad))
        first.find_element("id", "fleet-file").send_keys(str(EXAMPLES / "fleet.ttl"))
        first.find_element("css selector", "#start button").click()
        first.find_element("id", "confirm-yes").click()
        wait_for(lambda: "Refused" in first.find_element("id", "result").text, 30, "the refusal")
        validate = subprocess.run(
            [sys.executable, "-m", "mtrr_kg", "validate", str(bad), "--fleet", str(EXAMPLES / "fleet.ttl")],
            capture_output=True,
            text=True,
        )
        shown = first.find_element("css selector", "#result pre").text.splitlines()
        # Every problem `mtrr validate` names, in its words; the running manager adds its own (here: the
        # vehicles are busy in mission trial).
        problems = [line for line in validate.stdout.splitlines() if line.startswith("- ")]
        assert validate.returncode == 1 and problems and set(problems) <= set(shown), shown
        assert any("trial" in line for line in shown if line.startswith("- "))

        # Every request of both pages went to the station, none beyond 127.0.0.1.
        urls = requested_urls(first) + requested_urls(second)
        assert any("/console/leaflet/leaflet.js" in u for u in urls) and any("/api/events" in u for u in urls)
        assert outside_loopback(urls) == []
        for web in (first, second):
            stats = console_stats(web)
            assert stats["gaps"] == 0 and stats["duplicates"] == 0, stats
            errors = [e["message"] for e in web.get_log("browser") if e["level"] == "SEVERE"]
            expected = (
                "/console/api/command - Failed to load resource: the server responded with a status of 401"
            )
            assert [e for e in errors if expected not in e] == [], errors  # no script error, no other failure


def test_a_page_reconnects_after_a_server_restart_and_shows_the_true_state(
    station: tuple[ServeProcess, SimProcess],
    mosquitto: Broker,  # noqa: F811
) -> None:
    serve, _ = station
    with chrome() as web:
        web.get(serve.url + "/console/")
        wait_for(lambda: console_stats(web).get("snapshots"), 20, "the first snapshot")
        start_trial(serve.url)
        wait_for(lambda: mission_state(web) == "ACTIVE", 20, "the mission")
        pause = httpx.post(
            serve.url + "/console/api/command",
            json={"command": "pause", "mission": "trial"},
            headers={"Authorization": f"Bearer {ALICE}"},
            timeout=30,
        )
        assert pause.json()["ok"], pause.text
        wait_for(lambda: mission_state(web) == "PAUSED", 5, "the pause")
        before = console_stats(web)
        assert serve.stop() == 0
        wait_for(lambda: console_stats(web)["reconnects"] > before["reconnects"], 10, "the page to notice")

        # The same data and address: the page reconnects by itself and takes the new run's snapshot.
        tokens = serve.data.parent / "tokens"
        restarted = ServeProcess(mosquitto, serve.data, serve.http, "--operator-token-file", str(tokens))
        try:
            wait_for(lambda: console_stats(web)["snapshots"] == before["snapshots"] + 1, 20, "the reconnect")
            after = console_stats(web)
            assert after["epoch"] != before["epoch"]
            assert mission_state(web) == "PAUSED"  # restored as it was, not "ongoing"
            # Live events follow the snapshot on the new stream with no gap and no duplicate.
            moved = marker_positions(web)
            wait_for(lambda: marker_positions(web) != moved, 20, "vehicles moving after the restart")
            resumed = httpx.post(
                restarted.url + "/console/api/command",
                json={"command": "resume", "mission": "trial"},
                headers={"Authorization": f"Bearer {ALICE}"},
                timeout=30,
            )
            assert resumed.json()["ok"], resumed.text
            wait_for(lambda: mission_state(web) == "ACTIVE", 5, "the resume")
            stats = console_stats(web)
            assert stats["gaps"] == 0 and stats["duplicates"] == 0, stats
            assert stats["seq"] > after["seq"] - 1
        finally:
            restarted.stop()


def test_text_from_a_plan_is_never_run_as_html(mosquitto: Broker, tmp_path: Path) -> None:  # noqa: F811
    chrome_paths()
    tokens = write_tokens(tmp_path / "tokens", {"alice": ALICE})
    serve = ServeProcess(
        mosquitto, tmp_path / "data", "127.0.0.1:0", "--operator-token-file", str(tokens),
        "--no-check-availability",
    )  # fmt: skip
    hostile = '<img src=x onerror="window.pwned=1">'
    plan = (
        (EXAMPLES / "plan-trial.ttl")
        .read_text()
        .replace('mtrr:missionId "trial"', f"mtrr:missionId '{hostile}'")
    )
    try:
        reply = httpx.post(
            serve.url + "/console/api/command",
            json={"command": "start", "plan": plan, "fleet": (EXAMPLES / "fleet.ttl").read_text()},
            headers={"Authorization": f"Bearer {ALICE}"},
            timeout=60,
        )
        assert reply.json()["ok"], reply.text
        with chrome() as web:
            web.get(serve.url + "/console/")
            wait_for(lambda: mission_state(web, hostile) == "ACTIVE", 20, "the mission")
            # Every tooltip of the map opened (areas and targets), every panel drawn.
            web.execute_script(
                "const l = window.mtrrConsole.layers;"
                "l.area.eachLayer(g => g.openTooltip()); l.targets.eachLayer(m => m.openTooltip());"
            )
            tip = web.execute_script("return document.querySelector('.leaflet-tooltip').textContent")
            assert hostile in tip
            assert web.execute_script("return document.querySelectorAll('img[src=x]').length") == 0
            assert web.execute_script("return window.pwned === undefined")
            assert hostile in web.find_element("id", "missions").text
    finally:
        serve.stop()
