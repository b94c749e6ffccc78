"""Shared helpers of the reliability tests (crash, outage, broker restart, chaos, fuzz, injection).

Sizes come from ``MTRR_RELIABILITY``: unset (``make test``) runs each test small; ``long``
(``make reliability``) runs the long targets (20+ SIGKILLs, 10,000+ fuzz cases, a 60 s outage).

:class:`ServeProcess` runs ``mtrr serve`` as a child process (so that it can be SIGKILLed);
:class:`SimThread` runs a :class:`~mtrr_kg.sim.SimFleet` on MQTT in a thread of the test process, so
the test reads the fleet's own log of the tasks it received. Everything talks to 127.0.0.1 only.
"""

from __future__ import annotations

import hashlib
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path

from mtrr_kg import vocab
from mtrr_kg.config import BrokerSettings
from mtrr_kg.plan import parse_fleet, read_rdf
from mtrr_kg.sim import Faults, SimFleet
from mtrr_kg.store.base import GraphStore
from mtrr_kg.transport.mqtt import MqttTransport
from tests.conftest import EXAMPLES, REPO

LONG = os.environ.get("MTRR_RELIABILITY") == "long"
FLEET = EXAMPLES / "fleet.ttl"
FIG4 = EXAMPLES / "plan-fig4.ttl"

#: Totals across the run, printed by the tests (``pytest -s``) for the report.
FIGURES: dict[str, int] = {}


def size(small: int, long: int) -> int:
    """``small`` in ``make test``, ``long`` under ``MTRR_RELIABILITY=long``."""
    return long if LONG else small


def figure(name: str, value: int) -> None:
    """Record and print one figure of a reliability run."""
    FIGURES[name] = FIGURES.get(name, 0) + value
    print(f"[reliability] {name}: {value}")


def plan_text(mission_id: str, source: Path = FIG4) -> str:
    """The example plan with its mission id replaced (a fresh mission per test)."""
    text = source.read_text()
    return text.replace('mtrr:missionId "fig4"', f'mtrr:missionId "{mission_id}"')


class ServeProcess:
    """``mtrr serve`` in a child process, with its log in ``folder/serve-N.log``."""

    def __init__(
        self,
        broker: str,
        folder: Path,
        *,
        extra: tuple[str, ...] = (),
        env: Mapping[str, str] | None = None,
    ) -> None:
        self.broker = broker
        self.folder = folder
        self.extra = extra
        self.env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
        self.process: subprocess.Popen[bytes] | None = None
        self.starts = 0
        self.log: Path | None = None

    def command(self) -> list[str]:
        return [
            sys.executable, "-m", "mtrr_kg", "serve", "--broker", self.broker,
            "--data", str(self.folder / "data"), "--client-id", "mtrr-manager-test",
            "--flush-interval", "0.05", *self.extra,
        ]  # fmt: skip

    def start(self, timeout: float = 60.0) -> None:
        """Start and wait for ``ready`` (RuntimeError with the log tail if it exits first)."""
        self.starts += 1
        self.log = self.folder / f"serve-{self.starts}.log"
        with self.log.open("wb") as out:
            self.process = subprocess.Popen(self.command(), env=self.env, stdout=out, stderr=out)
        deadline = time.monotonic() + timeout
        while b"mtrr serve: ready" not in self.log.read_bytes():
            if self.process.poll() is not None:
                raise RuntimeError(f"mtrr serve exited with {self.process.returncode}:\n{self.tail()}")
            if time.monotonic() > deadline:
                self.kill()
                raise RuntimeError(f"mtrr serve not ready within {timeout:g} s:\n{self.tail()}")
            time.sleep(0.05)

    def tail(self, lines: int = 30) -> str:
        if self.log is None or not self.log.exists():
            return "(no log)"
        return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])

    @property
    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def kill(self) -> None:
        """SIGKILL (no flush, no clean disconnect) and wait."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(timeout=20)

    def stop(self) -> None:
        """SIGTERM (flush and exit cleanly); SIGKILL after 30 s."""
        if self.process is None or self.process.poll() is not None:
            return
        self.process.terminate()
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.kill()


class SimThread:
    """A simulated fleet on the broker, stepped in real time (``speedup``) in a background thread."""

    def __init__(
        self,
        broker: str,
        *,
        rate_hz: float,
        speedup: float,
        seed: int = 8,
        faults: Faults | None = None,
        settings: BrokerSettings | None = None,
    ) -> None:
        vehicles = list(parse_fleet(read_rdf(FLEET)).values())
        self.transport = MqttTransport(
            settings or BrokerSettings(url=broker),
            client_id=f"mtrr-sim-test-{os.getpid()}",
            clean_start=False,
        )
        self.transport.connect()
        self.fleet = SimFleet(
            self.transport, vehicles, state_rate_hz=rate_hz, seed=seed, faults=faults, log_state_vectors=False
        )
        self.speedup = speedup
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="sim", daemon=True)

    def _run(self) -> None:
        try:
            self.fleet.run(self.speedup, tick=0.05)
        except BaseException as exc:  # reported by stop()
            self.error = exc

    def start(self) -> SimThread:
        self._thread.start()
        return self

    def stop(self) -> None:
        self.fleet.stop()
        self._thread.join(timeout=30)
        self.fleet.close()
        self.transport.close()
        if self.error is not None:
            raise AssertionError(f"the simulator failed: {self.error!r}")

    def published(self) -> int:
        return self.transport.published


def graph_counts(graph: GraphStore, cls: str) -> tuple[int, int]:
    """(COUNT, COUNT DISTINCT) of the nodes of class ``cls`` (a vocab IRI) across every graph."""
    [row] = graph.select(
        f"SELECT (COUNT(?s) AS ?n) (COUNT(DISTINCT ?s) AS ?d) WHERE {{ GRAPH ?g {{ ?s a <{cls}> }} }}"
    )
    return int(str(row["n"])), int(str(row["d"]))


def sv_counts(graph: GraphStore) -> tuple[int, int]:
    return graph_counts(graph, str(vocab.StateVector))


def status_counts(graph: GraphStore) -> tuple[int, int]:
    return graph_counts(graph, str(vocab.TaskStatusReport))


def store_digest(graph: GraphStore) -> tuple[int, str]:
    """(quad count, SHA-256 of the sorted N-Quads export): equal before/after means unchanged."""
    lines = sorted(graph.export("nquads").decode().splitlines())
    return len(lines), hashlib.sha256("\n".join(lines).encode()).hexdigest()


def check_task_log(received: list[str], plan: list[str]) -> tuple[int, int]:
    """Check a vehicle's received tasks against its plan order: no task skipped, none out of order, and
    none sent twice except as an immediate repeat of the task just sent (a restart re-sending the
    current task). Returns (distinct tasks received, immediate repeats)."""
    distinct: list[str] = []
    repeats = 0
    for task in received:
        if distinct and task == distinct[-1]:
            repeats += 1
            continue
        assert task not in distinct, f"task {task} dispatched again after a later task: {received}"
        distinct.append(task)
    assert distinct == plan[: len(distinct)], f"tasks skipped or out of order: {distinct} vs plan {plan}"
    return len(distinct), repeats


def history_ids(sqlite_file: Path, table: str) -> tuple[int, set[tuple[str, str]]]:
    """(rows, distinct (vehicle, msg_id)) of a history table, read straight from the SQLite file."""
    con = sqlite3.connect(f"file:{sqlite_file}?mode=ro", uri=True, timeout=30)
    try:
        rows = con.execute(f"SELECT vehicle, msg_id FROM {table}").fetchall()
    finally:
        con.close()
    return len(rows), {(str(v), str(m)) for v, m in rows}


def plan_order(plan: str) -> dict[str, list[str]]:
    """Each vehicle's tasks in dispatch order (task mode), read by a throw-away in-memory manager."""
    from mtrr_kg.manager import MissionManager
    from mtrr_kg.store.graph import open_graph_store
    from mtrr_kg.store.history import History
    from mtrr_kg.transport import InProcessBus

    graph = open_graph_store("memory:")
    with History("sqlite://") as history:
        manager = MissionManager(graph, history, InProcessBus())
        result = manager.start_mission(plan, FLEET)
        assert result.accepted, result.explain()
        rt = manager.missions[str(result.mission_id)]
        return {vv.codename: [t.task for t in vv.tasks] for vv in rt.vehicles.values()}
