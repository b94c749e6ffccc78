"""``mtrr events MISSION``: inferred and reported events from the history and from the graph."""

from __future__ import annotations

import json
from datetime import timedelta
from pathlib import Path

import pytest
from click.testing import CliRunner

from mtrr_kg import protocol
from mtrr_kg.cli import main
from mtrr_kg.manager import MissionManager
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock, ScriptedFleet
from mtrr_kg.transport import InProcessBus
from tests.conftest import DATA, EXAMPLES


def mtrr(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data folder where mission "infer" saw a low battery (raised, cleared), a depth excursion
    (still open) and one event reported by the vehicle itself."""
    folder = tmp_path_factory.mktemp("data")
    graph = open_graph_store(f"oxigraph:{folder / 'graph'}")
    history = History(f"sqlite:///{folder / 'history.sqlite'}")
    bus = InProcessBus()
    fleet = ScriptedFleet(bus)
    clock = FakeClock()
    manager = MissionManager(graph, history, bus, clock=clock)
    manager.attach()
    assert manager.start_mission(DATA / "inference" / "plan-ntnu.ttl", EXAMPLES / "fleet.ttl").accepted
    bus.pump()

    def state(**values: float) -> None:
        fleet.state("NTNU", time=protocol.format_time(clock.now), **values)

    state(battery=12.0)
    manager.infer()
    state(battery=80.0)
    manager.infer()
    clock.now += timedelta(seconds=5)
    state(battery=80.0, depth=130.0)
    manager.infer()
    bus.publish(
        protocol.events_topic("NTNU"),
        {
            "vehicle": "NTNU",
            "time": protocol.format_time(clock.now),
            "type": "LEAK",
            "severity": "warning",
            "description": "humidity rising",
            "msg_id": "ev-1",
        },
    )
    bus.pump()
    manager.close()
    history.close()
    graph.close()
    return folder


@pytest.mark.parametrize("source", ["history", "graph"])
def test_events_lists_inferred_and_reported_events(data: Path, source: str) -> None:
    code, out, err = mtrr("events", "infer", "--data", str(data), "--from", source, "--format", "json")
    assert code == 0, err
    rows = json.loads(out)
    kinds = [(r["source"], r["kind"]) for r in rows]
    assert kinds.count(("inferred", "LowBattery")) == 1
    assert kinds.count(("inferred", "DepthLimitExceeded")) == 1
    assert ("vehicle", "LEAK") in kinds
    leak = next(r for r in rows if r["kind"] == "LEAK")
    assert leak["vehicle"] == "NTNU" and leak["description"] == "humidity rising"
    low = next(r for r in rows if r["kind"] == "LowBattery")
    depth = next(r for r in rows if r["kind"] == "DepthLimitExceeded")
    assert low["cleared"] is not None and depth["cleared"] is None
    assert low["vehicle"] == "NTNU" and low["severity"] == "warning"
    assert "/inferred/infer/NTNU/LowBattery/" in low["event"]
    times = [r["time"] for r in rows]
    assert times == sorted(times)


def test_open_shows_only_what_has_not_cleared(data: Path) -> None:
    code, out, _ = mtrr("events", "infer", "--data", str(data), "--open", "--format", "json")
    assert code == 0
    assert [r["kind"] for r in json.loads(out)] == ["DepthLimitExceeded"]


def test_table_output(data: Path) -> None:
    code, out, _ = mtrr("events", "infer", "--data", str(data))
    assert code == 0
    assert "LowBattery" in out and "DepthLimitExceeded" in out and "open" in out and "LEAK" in out


@pytest.mark.parametrize("source", ["history", "graph"])
def test_an_unknown_mission_is_an_error(data: Path, source: str) -> None:
    code, _, err = mtrr("events", "nope", "--data", str(data), "--from", source)
    assert code == 2
    assert "no mission 'nope'" in err
