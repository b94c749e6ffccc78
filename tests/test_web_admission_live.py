"""Admission control through the real endpoint: while the station's graph writer has two full
batches pending (the intake is busy), analysts' queries wait, and past the timeout are refused with 503 and
Retry-After; once the writer has caught up they are answered again, and the counts show it."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from mtrr_kg.station import Station
from mtrr_kg.testing import ScriptedFleet
from mtrr_kg.transport import InProcessBus
from mtrr_kg.web.server import WebContext, WebServer, WebSettings, create_app
from tests.conftest import EXAMPLES

WHERE = (EXAMPLES.parent / "queries" / "analyst" / "where-is-everyone.rq").read_text()


class Rig:
    def __init__(self, station: Station, fleet: ScriptedFleet) -> None:
        self.station = station
        self.fleet = fleet
        self.servers: list[WebServer] = []

    def serve(self, **options: object) -> str:
        settings = WebSettings()
        settings.options.update(options)
        server = WebServer(create_app(WebContext(self.station, settings)), "127.0.0.1", 0)
        server.start()
        self.servers.append(server)
        for _ in range(100):
            try:
                httpx.get(server.url + "/queries", timeout=1)
                return server.url
            except httpx.TransportError:
                threading.Event().wait(0.05)
        raise AssertionError(f"{server.url} does not answer")

    def intake_busy(self) -> None:
        """Two full batches of state vectors journaled and not yet written (the writer is not threaded)."""
        for i in range(2 * self.station.writer.batch_size):
            self.fleet.state("NTNU", lat=63.44 + i * 1e-6)
        self.station.manager.flush_intake()
        assert self.station.writer.pending >= 2 * self.station.writer.batch_size

    def intake_idle(self) -> None:
        self.station.writer.flush()
        assert self.station.writer.pending == 0


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    bus = InProcessBus()
    fleet = ScriptedFleet(bus)
    station = Station.open(bus, data=tmp_path, threaded_writer=False, batch_size=50)
    assert station.manager.start_mission(EXAMPLES / "plan-fig4.ttl", EXAMPLES / "fleet.ttl").accepted
    bus.pump()
    holder = Rig(station, fleet)
    yield holder
    for server in holder.servers:
        server.stop()
    station.close()


def _stats(url: str) -> dict[str, object]:
    response = httpx.get(url + "/sparql/stats", timeout=10)
    assert response.status_code == 200
    stats: dict[str, object] = response.json()
    return stats


def test_a_query_is_held_back_while_the_intake_is_busy_and_refused_past_the_timeout(rig: Rig) -> None:
    # A budget so small that one query admitted while busy overdraws it for good.
    url = rig.serve(sparql_timeout=0.5, sparql_busy_cpu=1e-9)
    rig.intake_busy()
    first = httpx.get(url + "/sparql", params={"query": WHERE}, timeout=10)
    assert first.status_code == 200  # admitted on the initial credit, and charged its CPU time
    held = httpx.get(url + "/sparql", params={"query": WHERE}, timeout=10)
    assert held.status_code == 503
    assert "intake is busy" in held.text and "--sparql-busy-cpu" in held.text
    assert int(held.headers["Retry-After"]) >= 1
    stats = _stats(url)
    assert stats["intake_busy"] is True
    assert stats["held_back"] == 1 and stats["refused"] == 1 and stats["admitted_while_busy"] == 1
    assert stats["refused_intake_busy"] == 1 and stats["refused_queries_running"] == 0


def test_a_held_back_query_is_answered_once_the_intake_is_idle(rig: Rig) -> None:
    url = rig.serve(sparql_timeout=20, sparql_busy_cpu=1e-9)
    rig.intake_busy()
    assert (
        httpx.get(url + "/sparql", params={"query": WHERE}, timeout=30).status_code == 200
    )  # spends the budget
    answers: list[httpx.Response] = []
    waiting = threading.Thread(
        target=lambda: answers.append(httpx.get(url + "/sparql", params={"query": WHERE}, timeout=60))
    )
    waiting.start()
    for _ in range(400):  # until the gate counts the query as waiting
        if _stats(url)["held_back"] == 1:
            break
        threading.Event().wait(0.05)
    assert _stats(url)["held_back"] == 1 and not answers
    rig.intake_idle()  # the writer caught up: the query is admitted once the hold has passed
    waiting.join(timeout=60)
    assert answers and answers[0].status_code == 200
    assert "NTNU" in answers[0].text
    stats = _stats(url)
    assert stats["intake_busy"] is False and stats["refused"] == 0


def test_without_admission_control_a_busy_intake_holds_nothing_back(rig: Rig) -> None:
    url = rig.serve(sparql_timeout=0.5, sparql_busy_cpu=1e-9, sparql_admission=False)
    rig.intake_busy()
    for _ in range(3):
        assert httpx.get(url + "/sparql", params={"query": WHERE}, timeout=10).status_code == 200
    stats = _stats(url)
    assert stats["held_back"] == 0 and stats["admission"] is False


def test_stopping_the_server_answers_the_waiting_queries_503_at_once(rig: Rig) -> None:
    url = rig.serve(sparql_timeout=60, sparql_busy_cpu=1e-9)
    rig.intake_busy()
    assert httpx.get(url + "/sparql", params={"query": WHERE}, timeout=30).status_code == 200
    answers: list[httpx.Response | Exception] = []

    def ask() -> None:
        try:
            answers.append(httpx.get(url + "/sparql", params={"query": WHERE}, timeout=60))
        except httpx.HTTPError as exc:  # without the release: cut when the server gives up waiting
            answers.append(exc)

    waiting = threading.Thread(target=ask)
    waiting.start()
    for _ in range(400):
        if _stats(url)["waiting"] == 1:
            break
        threading.Event().wait(0.05)
    assert _stats(url)["waiting"] == 1
    rig.servers[0].stop()
    waiting.join(timeout=60)
    answer = answers[0]
    assert isinstance(answer, httpx.Response), answer
    assert answer.status_code == 503 and "stopping" in answer.text
    assert answer.headers["Retry-After"] == "5"
