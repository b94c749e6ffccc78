"""Issue 16's "done when", automated: while ``mtrr serve`` runs a mission on the default embedded
store (over a private Mosquitto), ``mtrr query`` answers through the running manager's endpoint, the
competency questions answer on its store, and a plain HTTP client gets CSV from ``/sparql``."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from click.testing import CliRunner

from mtrr_kg.cli import main
from tests.conftest import EXAMPLES
from tests.mosquitto import Broker, mosquitto  # noqa: F401  (fixture)
from tests.test_serve import MTRR, Serve, _env

pytestmark = pytest.mark.real


@pytest.fixture
def serving(mosquitto: Broker, tmp_path: Path) -> Iterator[Serve]:  # noqa: F811
    # --http explicitly: Serve's environment drops every MTRR_ variable, MTRR_HTTP included.
    s = Serve(mosquitto, tmp_path / "data", "--no-check-availability", "--http", "127.0.0.1:0")
    yield s
    if s.proc.poll() is None:
        s.proc.kill()
        s.proc.wait()


def test_queries_answer_while_serve_runs_a_mission(serving: Serve) -> None:
    started = serving.mtrr(
        "mission", "start", str(EXAMPLES / "plan-fig4.ttl"), "--fleet", str(EXAMPLES / "fleet.ttl")
    )
    assert started.returncode == 0, started.stdout + started.stderr

    def query(*args: str) -> str:
        # No --broker for a query: run it the way a user would, on the same data folder.
        result = subprocess.run(
            [*MTRR, "query", *args], env=_env(serving.data), capture_output=True, text=True, timeout=120
        )
        assert result.returncode == 0, result.stderr
        assert "locked by a running manager" in result.stderr
        return result.stdout

    rows = json.loads(query("competency/legacy-actions", "--format", "json"))
    assert [(r["codename"], r["level"], r["actions"]) for r in rows] == [
        ("PORTO1", "high", 3),
        ("PORTO1", "low", 8),
        ("PORTO2", "high", 3),
        ("PORTO2", "low", 8),
    ]
    assert "SURVEY,SideScanSonar" in query("competency/task-requirements", "--format", "csv")
    decomposition = query("competency/decomposition", "-p", "action=porto1-h2", "--format", "csv")
    assert decomposition.splitlines()[1:] == [
        "2,GOTO_WAYPOINT",
        "3,FOLLOW_ROW",
        "4,GOTO_WAYPOINT",
        "5,FOLLOW_ROW",
        "6,GOTO_WAYPOINT",
        "7,FOLLOW_ROW",
    ]
    assert query("analyst/vehicle-track", "--param", "vehicle=NTNU", "--format", "csv").startswith("time,")
    url = (serving.data / "http.url").read_text().strip()
    where = (EXAMPLES.parent / "queries" / "analyst" / "where-is-everyone.rq").read_text()
    response = httpx.post(url + "/sparql", data={"query": where}, headers={"Accept": "text/csv"}, timeout=30)
    assert response.status_code == 200 and response.text.startswith("vehicle,codename,time")
    assert serving.stop() == 0
    assert not (serving.data / "http.url").exists()


def test_sparql_update_needs_operator_tokens() -> None:
    result = CliRunner().invoke(main, ["serve", "--sparql-update"], env={"MTRR_OPERATOR_TOKENS": ""})
    assert result.exit_code == 2
    assert "--sparql-update needs operator tokens" in result.output
