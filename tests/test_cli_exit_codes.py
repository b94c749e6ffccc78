"""Every local command's exit codes follow docs/cli.md (issue 13 item 10): 0 done, 1 refused / does not
conform / failed, 2 unreadable input, unknown name or missing store; and reading commands never create
a store (item 8). The operator commands' table is in tests/test_cli_mission_codes.py (they need a manager)."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from mtrr_kg.cli import main
from mtrr_kg.manager import MissionManager
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.transport import InProcessBus
from tests.conftest import EXAMPLES, free_port

FLEET = str(EXAMPLES / "fleet.ttl")


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data folder where mission 'relay' started (its start timings recorded) and was aborted."""
    folder = tmp_path_factory.mktemp("data")
    graph = open_graph_store(f"oxigraph:{folder / 'graph'}")
    history = History(f"sqlite:///{folder / 'history.sqlite'}")
    bus = InProcessBus()
    manager = MissionManager(graph, history, bus)
    manager.attach()
    assert manager.start_mission(EXAMPLES / "plan-relay.ttl", EXAMPLES / "fleet.ttl").accepted
    bus.pump()
    manager.abort("relay")
    bus.pump()
    manager.persist_timings()
    manager.close()
    history.close()
    graph.close()
    return folder


def _ask(tmp_path: Path, answer: bool) -> str:
    path = tmp_path / f"ask-{answer}.rq"
    path.write_text(f"ASK {{ FILTER({str(answer).lower()}) }}\n")
    return str(path)


#: (arguments, exit code, part of stderr); {data} is the data folder above, {tmp} an empty folder.
EXIT_CODES: list[tuple[list[str], int, str]] = [
    (["validate", str(EXAMPLES / "plan-fig4.ttl"), "--fleet", FLEET], 0, ""),
    (["validate", str(EXAMPLES / "plan-invalid-legacy.ttl"), "--fleet", FLEET], 1, ""),
    (["validate", "{tmp}/missing.ttl", "--fleet", FLEET], 2, "no such file"),
    (["validate", str(EXAMPLES / "plan-fig4.ttl")], 2, "no description of its vehicles"),
    (["validate", str(EXAMPLES / "plan-fig4.ttl"), "--format", "xml"], 2, "Invalid value for '--format'"),
    (["query", "analyst/vehicles", "--data", "{data}"], 0, ""),
    (["query", "--file", "{ask-true}", "--data", "{data}"], 0, ""),
    (["query", "--file", "{ask-false}", "--data", "{data}"], 1, ""),
    (["query", "analyst/nope", "--data", "{data}"], 2, "no query named 'analyst/nope'"),
    (["query", "analyst/vehicles", "-p", "colour=red", "--data", "{data}"], 2, "has no parameter 'colour'"),
    (
        [
            "query",
            "analyst/vehicle-track-10min",
            "-p",
            "firstBucket=urn:x:b",
            "-p",
            "lastBucket=urn:x:b",
            "--data",
            "{data}",
        ],
        2,
        "needs parameter",
    ),
    (["query", "analyst/vehicles", "--format", "turtle", "--data", "{data}"], 2, "gives rows"),
    (["query", "analyst/vehicles", "--data", "{tmp}/typo"], 2, "no graph store at {tmp}/typo/graph"),
    (["query", "analyst/vehicles", "--graph", "nosuch:x"], 2, "unknown scheme 'nosuch'"),
    (
        ["query", "analyst/vehicles", "--graph", "oxigraph+http://127.0.0.1:{port}?timeout=2"],
        1,
        "cannot reach",
    ),
    (["kg", "stats", "--data", "{data}"], 0, ""),
    (["kg", "stats", "--data", "{tmp}/typo"], 2, "no graph store at {tmp}/typo/graph"),
    (["kg", "stats", "--data", "{data}", "--history", "sqlite:///{tmp}/typo.sqlite"], 2, "no history at"),
    (["kg", "export", "--data", "{tmp}/typo"], 2, "no graph store at"),
    (["kg", "export", "--format", "turtle", "--data", "{data}"], 2, "name the graph to export"),
    (["kg", "load", "{tmp}/missing.ttl", "--data", "{tmp}/new"], 2, "cannot read"),
    (["events", "relay", "--data", "{data}"], 0, ""),
    (["events", "nope", "--data", "{data}"], 2, "no mission 'nope'"),
    (["events", "relay", "--data", "{tmp}/typo"], 2, "no history at {tmp}/typo/history.sqlite"),
    (["events", "relay", "--from", "graph", "--data", "{tmp}/typo"], 2, "no graph store at"),
    (["report", "timings", "relay", "--data", "{data}"], 0, ""),
    (["report", "timings", "nope", "--data", "{data}"], 2, "no mission 'nope'"),
    (["report", "timings", "relay", "--data", "{tmp}/typo"], 2, "no history at"),
    (["mission", "start", "{tmp}/missing.ttl"], 2, "no such file"),
    (["mission", "status", "--broker", "http://x"], 2, "scheme must be mqtt:// or mqtts://"),
    (["sim", "--fleet", FLEET, "--silence", "NOPE:5"], 2, "no vehicle with codename NOPE"),
    (["demo", "--silence", "NTNU"], 2, "expected CODENAME:SECONDS"),
    (["serve", "--freshness", "0", "--no-http"], 2, "freshness 0.0 s: must be > 0"),
    (["nosuchcommand"], 2, "No such command"),
]


@pytest.mark.parametrize(
    ("args", "code", "message"), EXIT_CODES, ids=[" ".join(a[:2]) for a, _, _ in EXIT_CODES]
)
def test_exit_codes(data: Path, tmp_path: Path, args: list[str], code: int, message: str) -> None:
    values = {
        "{data}": str(data),
        "{tmp}": str(tmp_path),
        "{ask-true}": _ask(tmp_path, True),
        "{ask-false}": _ask(tmp_path, False),
        "{port}": str(free_port()),
    }

    def fill(text: str) -> str:
        for key, value in values.items():
            text = text.replace(key, value)
        return text

    result = CliRunner().invoke(main, [fill(a) for a in args], catch_exceptions=False)
    assert result.exit_code == code, result.output
    assert fill(message) in result.stderr
    assert "Traceback" not in result.output
    if code:
        assert result.output.strip(), "every non-zero exit says why (the problems, the answer, the error)"
    # Reading commands never create a store (item 8): the typo'd folders stay absent.
    assert not (tmp_path / "typo").exists() and not (tmp_path / "typo.sqlite").exists()
