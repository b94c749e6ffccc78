"""The audit of operator commands: history rows on every back end, PROV-O in the graph, and never an
error into the command path."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any, cast

import pytest
from rdflib import Literal

from mtrr_kg.audit import MAX_TEXT, AuditLog, outcome_text, summarize_args
from mtrr_kg.errors import StoreError, StoreUnavailable
from mtrr_kg.queries import run_select
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from tests.test_history import db_url  # noqa: F401  (fixture: SQLite, PostgreSQL, MariaDB)

T0 = datetime(2026, 12, 15, 12, 0, 0, 123456, tzinfo=UTC)


def test_commands_round_trip_on_every_back_end(db_url: str) -> None:  # noqa: F811
    graph = open_graph_store("memory:")
    with History(db_url) as history:
        audit = AuditLog(history, graph, clock=lambda: T0, mission_iri=lambda m: f"https://ex.org/{m}")
        got: list[Any] = []
        audit.listeners.append(got.append)
        plan = "@prefix : <x:> .\n" + ":a :b 'ü' .\n" * 50
        first = audit.record("alice", "start", via="console", args={"plan": plan, "mode": "task"},
                             ok=True, result="mission 'trial' started")  # fmt: skip
        second = audit.record(None, "pause", via="mqtt", mission="trial", ok=False, result="x" * 5000)
        assert first is not None and second is not None and got == [first, second]
        rows = audit.commands()
        assert [(r.operator, r.via, r.command, r.mission, r.ok) for r in rows] == [
            ("alice", "console", "start", None, True),
            ("anonymous", "mqtt", "pause", "trial", False),
        ]
        assert rows[0].time == T0  # microseconds, UTC, on every engine
        assert rows[0].args == {"plan": f"<{len(plan.encode())} bytes>", "mode": "task"}
        assert len(rows[1].result) < 5000 and rows[1].result.startswith("x" * MAX_TEXT)
        found = run_select(graph, "analyst/operator-commands")
        assert [
            (str(r["operator"]), str(r["command"]), cast(Literal, r["succeeded"]).toPython()) for r in found
        ] == [
            ("alice", "start", True),
            ("anonymous", "pause", False),
        ]
        assert [str(r["mission"]) if "mission" in r else None for r in found] == [
            None,
            "https://ex.org/trial",
        ]


class _FlakyGraph:
    """A graph that refuses the first write."""

    def __init__(self) -> None:
        self.quads: list[Any] = []
        self.fail = True

    def add(self, quads: Iterable[Any]) -> int:
        if self.fail:
            self.fail = False
            raise StoreUnavailable("graph down")
        self.quads.extend(quads)
        return len(self.quads)


def test_a_graph_that_refuses_gets_the_command_with_the_next_one(tmp_path: Any) -> None:
    graph = _FlakyGraph()
    with History(f"sqlite:///{tmp_path / 'h.sqlite'}") as history:
        audit = AuditLog(history, graph)  # type: ignore[arg-type]
        assert audit.record("alice", "pause", via="console", ok=True, result="ok") is not None
        assert graph.quads == []
        audit.record("alice", "resume", via="console", ok=True, result="ok")
        names = sorted(str(o) for s, p, o, g in graph.quads if str(p).endswith("commandName"))
        assert names == ["pause", "resume"]


class _DownHistory:
    @contextmanager
    def batch(self) -> Iterator[Any]:
        raise StoreUnavailable("history database cannot be reached")
        yield


def test_a_history_outage_is_logged_not_raised(caplog: pytest.LogCaptureFixture) -> None:
    audit = AuditLog(_DownHistory(), open_graph_store("memory:"))  # type: ignore[arg-type]
    assert audit.record("alice", "pause", via="console", ok=True, result="ok") is None
    assert "not recorded" in caplog.text and isinstance(StoreUnavailable("x"), StoreError)


def test_outcomes_and_arguments_in_words() -> None:
    assert outcome_text(False, "only an active mission pauses", {}) == "only an active mission pauses"
    assert outcome_text(True, None, {"explanation": "started"}) == "started"
    assert outcome_text(True, None, {"mission": "m", "state": "PAUSED"}) == "mission 'm' is PAUSED"
    assert outcome_text(True, None, {}) == "done"
    assert summarize_args({"to": "NTNU", "decline": True, "n": [1, 2]}) == {
        "to": "NTNU",
        "decline": True,
        "n": "[1, 2]",
    }
