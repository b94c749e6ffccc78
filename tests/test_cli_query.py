"""``mtrr query``: named queries, files, parameters, output formats, the read-only guard, exit codes."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner

from mtrr_kg import vocab
from mtrr_kg.cli import main
from mtrr_kg.store.graph import open_graph_store
from tests.conftest import EXAMPLES
from tests.servers import Server, oxigraph_server

__all__ = ["oxigraph_server"]


@pytest.fixture
def graph_url(tmp_path: Path) -> str:
    url = f"oxigraph:{tmp_path / 'graph'}"
    with open_graph_store(url) as store:
        store.load((EXAMPLES / "fleet.ttl").read_text(), format="turtle", graph=vocab.FLEET_GRAPH)
        store.load(
            (EXAMPLES / "plan-trial.ttl").read_text(), format="turtle", graph=vocab.mission_graph("trial")
        )
    return url


def mtrr(*args: str, env: dict[str, str] | None = None) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), env=env, catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def test_named_query_as_table(graph_url: str) -> None:
    code, out, _ = mtrr("query", "analyst/vehicles", "--graph", graph_url)
    assert code == 0
    assert "codename" in out.splitlines()[1]
    assert "mtrr:USV" in out  # IRIs shortened in tables
    assert "4 rows" in out


def test_graph_from_environment(graph_url: str) -> None:
    code, out, _ = mtrr("query", "analyst/vehicles", "--format", "csv", env={"MTRR_GRAPH": graph_url})
    assert code == 0
    assert len(out.strip().splitlines()) == 5


def test_csv_keeps_full_iris_and_column_order(graph_url: str) -> None:
    code, out, _ = mtrr(
        "query",
        "analyst/vehicles",
        "--param",
        "capability=mtrr:CTDSensor",
        "--format",
        "csv",
        "--graph",
        graph_url,
    )
    assert code == 0
    rows = list(csv.reader(io.StringIO(out)))
    assert rows[0] == ["vehicle", "codename", "class", "maxDepth", "capabilities"]
    assert {r[1] for r in rows[1:]} == {"NTNU", "PORTO1", "PORTO2"}
    assert rows[1][2] == "https://w3id.org/mtrr#AUV"


def test_json_output_uses_json_numbers(graph_url: str) -> None:
    code, out, _ = mtrr(
        "query", "analyst/mission-progress", "-p", "missionId=trial", "--format", "json", "--graph", graph_url
    )
    assert code == 0
    rows = json.loads(out)
    assert sum(row["tasks"] for row in rows) == 36
    assert all(isinstance(row["tasks"], int) for row in rows)


def test_list(graph_url: str) -> None:
    code, out, _ = mtrr("query", "--list", "--format", "json")
    assert code == 0
    listed = {q["name"]: q for q in json.loads(out)}
    track = listed["analyst/vehicle-track"]
    assert [p["name"] for p in track["params"]] == ["vehicle", "start", "end"]
    assert listed["analyst/tasks-by-status"]["params"][0]["optional"] is True
    code, out, _ = mtrr("query", "--list")
    assert code == 0 and "analyst/where-is-everyone" in out


def test_file_query_with_parameters(graph_url: str, tmp_path: Path) -> None:
    query = tmp_path / "q.rq"
    query.write_text(
        "# title: Vehicle by codename\n# description: D\n# param: name string The codename\n"
        "PREFIX mtrr: <https://w3id.org/mtrr#>\n"
        "SELECT ?v WHERE { GRAPH ?g { ?v mtrr:codename ?name } }\n"
    )
    code, out, _ = mtrr(
        "query", "--file", str(query), "-p", "name=MAROB", "--format", "csv", "--graph", graph_url
    )
    assert code == 0
    assert out.splitlines() == ["v", "https://example.org/trondheim/fleet/MAROB"]


def test_file_without_header(graph_url: str, tmp_path: Path) -> None:
    query = tmp_path / "q.rq"
    query.write_text("SELECT (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } }")
    code, out, _ = mtrr("query", "--file", str(query), "--format", "json", "--graph", graph_url)
    assert code == 0
    assert json.loads(out) == [{"n": 420}]


def test_ask_exit_code_follows_the_answer(graph_url: str, tmp_path: Path) -> None:
    yes, no = tmp_path / "yes.rq", tmp_path / "no.rq"
    yes.write_text("ASK { GRAPH ?g { ?s ?p ?o } }")
    no.write_text("ASK { GRAPH ?g { ?s <urn:x:none> ?o } }")
    assert mtrr("query", "--file", str(yes), "--graph", graph_url)[:2] == (0, "true\n")
    assert mtrr("query", "--file", str(no), "--graph", graph_url)[:2] == (1, "false\n")


def test_construct_prints_turtle(graph_url: str, tmp_path: Path) -> None:
    query = tmp_path / "c.rq"
    query.write_text(
        "PREFIX mtrr: <https://w3id.org/mtrr#>\n"
        "CONSTRUCT { ?v mtrr:codename ?c } WHERE { GRAPH ?g { ?v mtrr:codename ?c } }"
    )
    code, out, _ = mtrr("query", "--file", str(query), "--graph", graph_url)
    assert code == 0
    assert '"NTNU"' in out and "codename" in out


def test_update_needs_allow_update(graph_url: str, tmp_path: Path) -> None:
    update = tmp_path / "u.rq"
    update.write_text(
        "# title: Drop the fleet\n# description: D\n# kind: update\n"
        "DELETE { GRAPH ?g { ?s ?p ?o } } WHERE { GRAPH ?g { ?s ?p ?o } "
        "FILTER(?g = <https://w3id.org/mtrr/graph/fleet>) }"
    )
    code, _, err = mtrr("query", "--file", str(update), "--graph", graph_url)
    assert code == 1
    assert "read-only" in err and "--allow-update" in err
    with open_graph_store(graph_url) as store:
        assert store.count(vocab.FLEET_GRAPH) == 25
    code, _, err = mtrr("query", "--file", str(update), "--allow-update", "--graph", graph_url)
    assert code == 0 and "applied" in err
    with open_graph_store(graph_url) as store:
        assert store.count(vocab.FLEET_GRAPH) == 0


def test_update_text_without_kind_is_refused(graph_url: str, tmp_path: Path) -> None:
    sneaky = tmp_path / "s.rq"
    sneaky.write_text("# SELECT * {}\nDROP ALL")
    code, _, err = mtrr("query", "--file", str(sneaky), "--graph", graph_url)
    assert code == 1 and "read-only" in err
    with open_graph_store(graph_url) as store:
        assert store.count() == 420


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["query"], 2, "give a query NAME or --file"),
        (["query", "analyst/vehicles", "--file", "x.rq"], 2, "give a query NAME or --file"),
        (["query", "--file", "missing.rq"], 2, "cannot read the query file missing.rq"),
        (["query", "analyst/nope"], 2, "no query named 'analyst/nope'"),
        (["query", "analyst/vehicle-track", "-p", "vehicle"], 2, "--param 'vehicle': write NAME=VALUE"),
        (["query", "analyst/vehicle-track", "-p", "a=1", "-p", "a=2"], 2, "given twice"),
        (
            ["query", "analyst/vehicle-track-10min", "-p", "firstBucket=urn:x:b", "-p", "lastBucket=urn:x:b"],
            2,
            "needs parameter(s) start, end",
        ),
        (["query", "analyst/vehicle-track", "-p", "vehicle=NOBODY"], 2, "no vehicle named 'NOBODY'"),
        (
            ["query", "analyst/vehicle-track", "-p", "vehicle=urn:x:v", "-p", "start=now", "-p", "end=later"],
            2,
            "parameter 'start' (dateTime): 'now' is not a valid dateTime",
        ),
        (["query", "analyst/vehicles", "-p", "colour=red"], 2, "has no parameter 'colour'"),
        (["query", "analyst/vehicles", "--graph", "http://127.0.0.1:1"], 2, "bad graph store URL"),
    ],
)
def test_errors_are_one_line_with_exit_codes(
    graph_url: str, args: list[str], code: int, message: str
) -> None:
    if "--graph" not in args:
        args = [*args, "--graph", graph_url]
    exit_code, _, err = mtrr(*args)
    assert exit_code == code
    assert err.startswith("mtrr: error: ")
    assert message in err
    assert "Traceback" not in err


def test_unreachable_store_is_a_clean_error() -> None:
    from tests.conftest import free_port

    code, _, err = mtrr(
        "query", "analyst/vehicles", "--graph", f"oxigraph+http://127.0.0.1:{free_port()}?timeout=2"
    )
    assert code == 1
    assert "cannot reach the graph store" in err


@pytest.mark.real
def test_query_a_real_oxigraph_server(oxigraph_server: Server) -> None:
    with open_graph_store(oxigraph_server.url) as store:
        store.clear()
        store.load((EXAMPLES / "fleet.ttl").read_text(), format="turtle", graph=vocab.FLEET_GRAPH)
    try:
        code, out, _ = mtrr("query", "analyst/vehicles", "--format", "json", "--graph", oxigraph_server.url)
        assert code == 0
        assert sorted(row["codename"] for row in json.loads(out)) == ["MAROB", "NTNU", "PORTO1", "PORTO2"]
    finally:
        with open_graph_store(oxigraph_server.url) as store:
            store.clear()


class _Listener:
    """A loopback TCP server that counts connections and closes each at once (a failing endpoint)."""

    def __init__(self) -> None:
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.connections = 0
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.connections += 1
            conn.close()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)  # wakes the accept() (a bare close does not)
        self.sock.close()


@pytest.fixture
def endpoint() -> Iterator[_Listener]:
    listener = _Listener()
    yield listener
    listener.close()


@pytest.mark.parametrize(
    "text",
    [
        "SELECT * WHERE { SERVICE <http://127.0.0.1:{port}/sparql> { ?s ?p ?o } }",
        "ask { service silent <http://127.0.0.1:{port}/sparql> { ?s ?p ?o } }",
        "CONSTRUCT { ?s ?p ?o } WHERE { ?s ?p ?o . SERVICE <http://127.0.0.1:{port}/q> { ?s ?p ?x } }",
    ],
    ids=["select", "ask-silent-lowercase", "construct"],
)
def test_service_is_refused_without_allow_service(
    graph_url: str, tmp_path: Path, endpoint: _Listener, text: str
) -> None:
    # Issue 14 item 15: a read-only query must not make the station reach the network.
    query = tmp_path / "federated.rq"
    query.write_text(text.replace("{port}", str(endpoint.port)) + "\n")
    code, out, err = mtrr("query", "--file", str(query), "--graph", graph_url)
    assert code == 1 and out == ""
    assert err.count("\n") == 1 and "SERVICE clause" in err and "--allow-service" in err
    time.sleep(0.2)
    assert endpoint.connections == 0


def test_service_word_in_a_comment_or_string_is_not_a_service_clause(graph_url: str, tmp_path: Path) -> None:
    query = tmp_path / "q.rq"
    query.write_text('# SERVICE in a comment\nSELECT ?x WHERE { BIND("SERVICE <http://x/>" AS ?x) }\n')
    code, out, _ = mtrr("query", "--file", str(query), "--graph", graph_url, "--format", "csv")
    assert code == 0 and out.splitlines()[1] == "SERVICE <http://x/>"


def test_allowed_service_that_fails_is_one_line(graph_url: str, tmp_path: Path, endpoint: _Listener) -> None:
    query = tmp_path / "federated.rq"
    url = f"http://127.0.0.1:{endpoint.port}/sparql"
    query.write_text(f"SELECT * WHERE {{ SERVICE <{url}> {{ ?s ?p ?o }} }}\n")
    code, out, err = mtrr("query", "--file", str(query), "--graph", graph_url, "--allow-service")
    assert code == 1 and out == ""
    assert err.startswith("mtrr: error: query failed") and err.count("\n") == 1, err
    assert endpoint.connections >= 1
