"""``mtrr mission`` and ``mtrr fleet`` against a running ``mtrr serve`` (issue 13 items 1 and 10):
a mission that ended before this manager started is reported as ended, never as unknown, and each
operator command follows docs/cli.md's exit codes (0 done, 1 refused, 2 bad input or unknown name)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from mtrr_kg.manager import MissionManager
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.transport import InProcessBus
from tests.conftest import EXAMPLES, REPO
from tests.mosquitto import Broker, mosquitto
from tests.test_serve import Serve

__all__ = ["mosquitto"]

pytestmark = pytest.mark.real

FLEET = str(EXAMPLES / "fleet.ttl")
RELAY = str(EXAMPLES / "plan-relay.ttl")


def _ended_relay(data: Path) -> None:
    """A data folder where mission 'relay' ran and was aborted by an earlier manager."""
    data.mkdir(parents=True)
    graph = open_graph_store(f"oxigraph:{data / 'graph'}")
    history = History(f"sqlite:///{data / 'history.sqlite'}")
    bus = InProcessBus()
    manager = MissionManager(graph, history, bus)
    manager.attach()
    assert manager.start_mission(Path(RELAY), Path(FLEET)).accepted
    bus.pump()
    manager.abort("relay", reason="operator")
    bus.pump()
    manager.close()
    history.close()
    graph.close()


@pytest.fixture
def serve(mosquitto: Broker, tmp_path: Path) -> Iterator[Serve]:
    _ended_relay(tmp_path / "data")
    s = Serve(mosquitto, tmp_path / "data", "--no-check-availability", "--http", "127.0.0.1:0")
    yield s
    if s.proc.poll() is None:
        s.proc.kill()
        s.proc.wait()


def test_a_mission_that_ended_before_the_manager_started_is_ended_not_unknown(serve: Serve) -> None:
    status = serve.mtrr("mission", "status", "relay")
    assert status.returncode == 0, status.stderr
    assert status.stdout.startswith("mission relay: ABORTED (task mode), ended ")
    assert "before this manager started" in status.stdout
    for command in (["abort", "relay"], ["abort", "relay", "--vehicle", "MAROB"], ["pause", "relay"]):
        out = serve.mtrr("mission", *command)
        assert out.returncode == 1, out.stderr
        assert "mission 'relay' is ABORTED: it ended at " in out.stderr and "no mission" not in out.stderr
    again = serve.mtrr("mission", "start", RELAY, "--fleet", FLEET)
    assert again.returncode == 1 and "mission id 'relay' is already used" in again.stdout + again.stderr


#: (arguments, exit code, part of the message): one manager serves them all.
OPERATOR_EXIT_CODES: list[tuple[list[str], int, str]] = [
    (["mission", "status", "nope"], 2, "no mission 'nope'"),
    (["mission", "abort", "nope"], 2, "no mission 'nope'"),
    (["mission", "pause", "nope"], 2, "no mission 'nope'"),
    (["mission", "resume", "nope"], 2, "no mission 'nope'"),
    (["mission", "reassign", "nope", "NTNU"], 2, "no mission 'nope'"),
    (["mission", "edit", "nope", "NTNU", "--skip", "urn:x:a"], 2, "no mission 'nope'"),
    (["mission", "start", str(REPO / "README.md")], 2, "README.md"),
    (["mission", "start", str(EXAMPLES / "plan-invalid-legacy.ttl"), "--fleet", FLEET], 1, "PORTO1"),
    (["mission", "edit", "relay", "NTNU"], 2, "nothing to do"),
    (["fleet", "show", "NOPE"], 2, "no vehicle 'NOPE' in the fleet registry"),
    (["fleet", "remove", "NOPE"], 2, "no vehicle 'NOPE'"),
    (["fleet", "load", str(REPO / "README.md")], 2, "README.md"),
    (["fleet", "list", "--format", "yaml"], 2, "'yaml' is not one of 'table', 'json'"),
    (["fleet", "load", FLEET], 0, "loaded: MAROB, NTNU, PORTO1, PORTO2"),
    (["fleet", "show", "NTNU"], 0, "codename:      NTNU"),
]


def test_operator_exit_codes(serve: Serve) -> None:
    wrong = []
    for args, code, message in OPERATOR_EXIT_CODES:
        out = serve.mtrr(*args)
        if out.returncode != code or message not in out.stdout + out.stderr or "Traceback" in out.stderr:
            wrong.append(
                f"{' '.join(args)}: exit {out.returncode} (expected {code}): {out.stdout}{out.stderr}"
            )
    assert wrong == []


def test_format_json_and_the_deprecated_json_flag(serve: Serve) -> None:
    import json

    new = serve.mtrr("mission", "status", "relay", "--format", "json")
    old = serve.mtrr("mission", "status", "relay", "--json")
    assert new.returncode == old.returncode == 0
    assert json.loads(new.stdout)["result"] == json.loads(old.stdout)["result"]
    assert "--json is deprecated, use --format json" in old.stderr and new.stderr == ""


def test_validate_against_the_registry_of_the_running_manager(serve: Serve) -> None:
    """Issue 13 item 5: without a fleet file, `mtrr validate --registry` uses the running manager's
    fleet registry (here the fleet the earlier 'relay' start registered)."""
    plan = str(EXAMPLES / "plan-fig4.ttl")
    ok = serve.mtrr("validate", plan, "--registry")
    assert (ok.returncode, ok.stdout) == (0, "conforms: yes\n"), ok.stderr
    both = serve.mtrr("validate", plan, "--registry", "--fleet", FLEET)
    assert both.returncode == 2 and "exclude each other" in both.stderr
    for codename in ("NTNU", "PORTO1", "PORTO2", "MAROB"):
        assert serve.mtrr("fleet", "remove", codename).returncode == 0
    empty = serve.mtrr("validate", plan, "--registry")
    assert empty.returncode == 2 and "holds no vehicle" in empty.stderr
