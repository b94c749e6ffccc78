"""Graph server outage under load: with the graph on a real ``oxigraph serve`` (remote back end), the
server is stopped (60 s in the long run, a few seconds in ``make test``); intake goes on (the history
grows), and when the server is back the writer flushes the backlog: the counts match."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import httpx
import pytest

from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.testing import wait_until
from tests.conftest import free_port, unavailable
from tests.mosquitto import Broker, mosquitto
from tests.reliability import ServeProcess, SimThread, figure, history_ids, size, sv_counts
from tests.servers import find_oxigraph
from tests.test_crash import start_mission

__all__ = ["mosquitto"]


class Oxigraph:
    """An ``oxigraph serve`` that can be stopped and started again on the same port and store."""

    def __init__(self, binary: str, folder: Path) -> None:
        self.binary, self.folder, self.port = binary, folder, free_port()
        self.http = f"http://127.0.0.1:{self.port}"
        self.url = f"oxigraph+{self.http}"
        self.process: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        with (self.folder / "oxigraph.log").open("ab") as log:
            self.process = subprocess.Popen(
                [
                    self.binary,
                    "serve",
                    "--location",
                    str(self.folder / "db"),
                    "--bind",
                    f"127.0.0.1:{self.port}",
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
            )

        def up() -> bool:
            try:
                httpx.get(f"{self.http}/query?query=ASK%7B%7D", timeout=2.0)
                return True
            except httpx.TransportError:
                return False

        wait_until(up, 60, "oxigraph serve to answer")

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=10)


def graph_vectors(url: str) -> int:
    graph = open_graph_store(url)
    try:
        return sv_counts(graph)[0]
    finally:
        graph.close()


@pytest.mark.slow
@pytest.mark.real
def test_graph_outage_under_load_intake_goes_on_and_the_backlog_is_flushed(
    mosquitto: Broker, tmp_path: Path
) -> None:
    binary = find_oxigraph()
    if binary is None:
        unavailable("the oxigraph server binary is not installed")
    outage = float(size(3, 60))
    ox = Oxigraph(binary, tmp_path)
    ox.start()
    serve = ServeProcess(mosquitto.url, tmp_path, extra=("--graph", ox.url))
    sqlite = tmp_path / "data" / "history.sqlite"
    try:
        serve.start()
        sim = SimThread(mosquitto.url, rate_hz=2.5, speedup=20.0).start()
        try:
            start_mission(mosquitto, "outage")
            time.sleep(2.0)
            ox.stop()
            at_stop = history_ids(sqlite, "state_vectors")[0]
            time.sleep(outage)
            during = history_ids(sqlite, "state_vectors")[0] - at_stop
            assert during > 0, "intake stopped with the graph"
            assert serve.alive, serve.tail()
            ox.start()
            time.sleep(2.0)
        finally:
            sim.stop()
        n_sv = history_ids(sqlite, "state_vectors")[0]
        wait_until(lambda: graph_vectors(ox.url) >= n_sv, 120, "the writer to flush the backlog", step=0.5)
        serve.stop()
        n_sv, ids = history_ids(sqlite, "state_vectors")
        assert n_sv == len(ids)
        graph = open_graph_store(ox.url)
        try:
            assert sv_counts(graph) == (n_sv, n_sv)
        finally:
            graph.close()
    finally:
        serve.stop()
        ox.stop()
    figure("outage.seconds_without_graph", int(outage))
    figure("outage.vectors_taken_during_outage", during)
    figure("outage.vectors_in_graph_after", n_sv)
