"""``mtrr console`` finds the running manager's page; ``mtrr demo --http`` serves it during the demo."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest
from click.testing import CliRunner

from mtrr_kg.cli import main
from mtrr_kg.demo import run_demo
from mtrr_kg.sim.fleet import SimFleet
from mtrr_kg.station import Station
from tests.conftest import EXAMPLES


def test_console_without_a_running_server_says_so(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["console", "--data", str(tmp_path)])
    assert result.exit_code != 0
    assert f"no running mtrr serve on {tmp_path}" in result.stderr
    assert "Traceback" not in result.output


@pytest.mark.parametrize("opened", [True, False])
def test_console_opens_the_page_or_prints_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, opened: bool
) -> None:
    (tmp_path / "http.url").write_text("http://127.0.0.1:45678\n")
    asked: list[str] = []

    def browser_open(url: str) -> bool:
        asked.append(url)
        return opened

    monkeypatch.setattr("webbrowser.open", browser_open)
    result = CliRunner().invoke(main, ["console", "--data", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert result.stdout == "http://127.0.0.1:45678/console/\n"
    assert asked == ["http://127.0.0.1:45678/console/"]
    assert ("no browser to open here" in result.stderr) is not opened
    printed = CliRunner().invoke(main, ["console", "--data", str(tmp_path), "--print-url"])
    assert printed.stdout == "http://127.0.0.1:45678/console/\n" and len(asked) == 1


@pytest.mark.long
def test_demo_with_http_serves_the_console_while_the_mission_runs(tmp_path: Path) -> None:
    urls: list[str] = []
    seen: list[dict[str, object]] = []

    def look(station: Station, sim: SimFleet, mission_id: str) -> None:
        if not seen:  # once, mid-mission: what a person watching the page would get
            seen.append(httpx.get(urls[0].replace("/console/", "/console/api/state"), timeout=10).json())
            assert (tmp_path / "http.url").read_text().strip() + "/console/" == urls[0]

    summary = run_demo(
        tmp_path, plans=[EXAMPLES / "plan-trial.ttl"], http="127.0.0.1:0", on_http=urls.append, on_step=look
    )
    assert [m.state for m in summary.missions] == ["COMPLETED"]
    assert urls and urls[0].startswith("http://127.0.0.1:") and urls[0].endswith("/console/")
    (state,) = seen
    missions = state["missions"]
    assert isinstance(missions, list) and [(m["mission"], m["state"]) for m in missions] == [
        ("trial", "ACTIVE")
    ]
    positions = state["positions"]
    assert isinstance(positions, list)
    assert {p["vehicle"] for p in positions} == {"NTNU", "PORTO1", "PORTO2", "MAROB"}
    assert not (tmp_path / "http.url").exists()  # the server stopped with the demo


def test_demo_pace_stretches_each_step_to_real_time() -> None:
    from mtrr_kg.demo import _paced

    calls: list[str] = []
    step = _paced(lambda station, sim, mission: calls.append(mission), 0.05)
    t0 = time.monotonic()
    for _ in range(4):
        step(None, None, "m")  # type: ignore[arg-type]
    assert calls == ["m"] * 4 and time.monotonic() - t0 >= 0.15


def test_serve_refuses_a_bad_tiles_url_before_connecting() -> None:
    result = CliRunner().invoke(
        main, ["serve", "--broker", "mqtt://127.0.0.1:9", "--http", "127.0.0.1:0", "--tiles", "ftp://x/{z}"]
    )
    assert (
        result.exit_code != 0 and "--tiles 'ftp://x/{z}': expected an http(s) URL template" in result.stderr
    )
    assert "Traceback" not in result.output


@pytest.mark.long
def test_mtrr_demo_with_http_prints_the_console_url(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        main,
        ["demo", "--data", str(tmp_path), "--no-live", "--plan", str(EXAMPLES / "plan-relay.ttl"),
         "--http", "127.0.0.1:0", "--pace", "1000000"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "operator console: http://127.0.0.1:" in result.stdout and "/console/" in result.stdout
