"""``mtrr query`` against a SPARQL endpoint (issue 16, item 2): ``--endpoint URL`` / ``MTRR_ENDPOINT``,
and the fallback when the default embedded store is locked by a running manager: the query goes to
that manager's endpoint (found through ``DATA/http.url``), and the user is told so."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from click.testing import CliRunner

from mtrr_kg.cli import main
from mtrr_kg.station import Station
from mtrr_kg.testing import ScriptedFleet
from mtrr_kg.transport import InProcessBus
from mtrr_kg.web.server import URL_FILE, WebContext, WebServer, WebSettings, create_app
from tests.conftest import EXAMPLES


@dataclass
class Running:
    data: Path
    url: str


@pytest.fixture(scope="module")
def running(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Running]:
    """A station holding DATA/graph open (locked), its HTTP server publishing DATA/http.url."""
    data = tmp_path_factory.mktemp("data")
    bus = InProcessBus()
    fleet = ScriptedFleet(bus)
    station = Station.open(bus, data=data, threaded_writer=False)
    assert station.manager.start_mission(EXAMPLES / "plan-fig4.ttl", EXAMPLES / "fleet.ttl").accepted
    bus.pump()
    for i in range(3):
        fleet.state("NTNU", lat=63.44 + i * 0.001)
    station.manager.flush_intake()
    station.writer.flush()
    server = WebServer(create_app(WebContext(station, WebSettings())), "127.0.0.1", 0)
    server.start(data / URL_FILE)
    for _ in range(100):
        try:
            httpx.get(server.url + "/queries", timeout=1)
            break
        except httpx.TransportError:
            time.sleep(0.05)
    yield Running(data, server.url)
    server.stop()
    station.close()


def mtrr(*args: str, env: dict[str, str] | None = None) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), env=env, catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def test_endpoint_option_and_environment(running: Running) -> None:
    code, out, _ = mtrr(
        "query", "analyst/where-is-everyone", "--endpoint", running.url + "/sparql", "--format", "csv"
    )
    assert code == 0, out
    lines = out.splitlines()
    assert lines[0].startswith("vehicle,codename,time") and "NTNU" in lines[1]
    code, env_out, _ = mtrr(
        "query",
        "analyst/where-is-everyone",
        "--format",
        "csv",
        env={"MTRR_ENDPOINT": running.url + "/sparql"},
    )
    assert code == 0 and env_out == out


def test_a_locked_store_is_read_through_the_running_managers_endpoint(running: Running) -> None:
    code, out, err = mtrr(
        "query",
        "analyst/vehicle-track",
        "--param",
        "vehicle=NTNU",
        "--data",
        str(running.data),
        "--format",
        "csv",
    )
    assert code == 0, err
    assert "locked by a running manager" in err and f"{running.url}/sparql" in err
    assert out.splitlines()[0] == "time,latitude,longitude,depth,vector" and len(out.splitlines()) == 4


def test_competency_query_through_the_fallback(running: Running) -> None:
    code, out, err = mtrr(
        "query", "competency/task-requirements", "--data", str(running.data), "--format", "csv"
    )
    assert code == 0, err
    assert "SURVEY,SideScanSonar" in out


def test_kg_stats_through_the_fallback(running: Running) -> None:
    code, out, err = mtrr("kg", "stats", "--data", str(running.data), "--format", "json")
    assert code == 0, err
    assert "https://w3id.org/mtrr/graph/ontology" in out and "https://w3id.org/mtrr/graph/fleet" in out


def test_a_locked_store_without_an_endpoint_says_what_to_do(running: Running, tmp_path: Path) -> None:
    url_file = running.data / URL_FILE
    saved = url_file.read_text()
    url_file.unlink()
    try:
        code, _, err = mtrr("query", "analyst/vehicles", "--data", str(running.data))
    finally:
        url_file.write_text(saved)
    assert code == 1
    assert "locked by a running manager" in err and "--endpoint" in err
    assert "Traceback" not in err


def test_updates_never_fall_back(running: Running) -> None:
    code, _, err = mtrr(
        "query",
        "store/remove-values",
        "--allow-update",
        "--data",
        str(running.data),
        "-p",
        "graph=urn:x:g",
        "-p",
        "s=urn:x:s",
        "-p",
        "p=urn:x:p",
    )
    assert code == 1 and "cannot open the graph store folder" in err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--endpoint", "ftp://x/sparql"], "expected an http(s) URL"),
        (["--endpoint", "http://127.0.0.1:1/sparql", "--graph", "memory:"], "give --endpoint or --graph"),
    ],
)
def test_endpoint_errors(args: list[str], message: str) -> None:
    code, _, err = mtrr("query", "analyst/vehicles", *args)
    assert code in (1, 2) and message in err
