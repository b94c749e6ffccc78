"""Limits: message size, plan size and report rate per vehicle. Over a limit: a refusal and a
``limit_exceeded`` notification, nothing written, the manager goes on."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner

from mtrr_kg import protocol
from mtrr_kg.cli.serve import command as serve_command
from mtrr_kg.errors import ConfigError
from mtrr_kg.limits import Limits, RateLimiter
from mtrr_kg.manager import MissionManager
from mtrr_kg.model import Notification
from mtrr_kg.plan import read_rdf
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock, state_vector
from mtrr_kg.transport import InProcessBus
from tests.reliability import FLEET, plan_text, store_digest


class Rig:
    def __init__(self, tmp_path: Path) -> None:
        self.graph = open_graph_store("memory:")
        self.history = History(f"sqlite:///{tmp_path / 'h.sqlite'}")
        self.bus = InProcessBus()
        self.manager = MissionManager(self.graph, self.history, self.bus, clock=FakeClock())
        self.notes: list[Notification] = []
        # Reports of unregistered vehicles are refused before any limit is looked at (mtrr_kg/gate.py).
        self.manager.load_fleet(read_rdf(FLEET))
        self.manager.observe(self.notes.append)
        self.manager.attach()

    def send(self, topic: str, payload: bytes) -> None:
        self.bus.publish(topic, payload, qos=1)
        self.bus.pump()

    def limited(self) -> list[Notification]:
        return [n for n in self.notes if n.kind == "limit_exceeded"]

    def stored(self) -> tuple[int, int, int, tuple[int, str]]:
        self.manager.flush_intake()
        self.manager.writer.flush()
        h = self.history
        return (
            h.count("state_vectors"),
            h.count("status_reports"),
            h.count("events"),
            store_digest(self.graph),
        )


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    yield r
    r.history.close()
    r.graph.close()


def vector(codename: str, n: int, **extra: object) -> bytes:
    return json.dumps(
        state_vector(codename, time="2026-12-12T10:00:00Z", msg_id=f"{codename}-{n}", **extra)
    ).encode()


def test_defaults_are_safe_and_configurable_from_the_environment() -> None:
    d = Limits()
    assert d.max_message_bytes == protocol.MAX_MESSAGE_BYTES and d.max_report_rate > 0
    env = {"MTRR_MAX_MESSAGE_BYTES": "1000", "MTRR_MAX_REPORT_RATE": "5", "MTRR_REPORT_BURST": "7"}
    got = Limits.from_env(env, max_plan_bytes=99)
    assert (got.max_message_bytes, got.max_plan_bytes, got.max_report_rate, got.report_burst) == (
        1000,
        99,
        5,
        7,
    )
    with pytest.raises(ConfigError, match="MTRR_MAX_PLAN_BYTES"):
        Limits.from_env({"MTRR_MAX_PLAN_BYTES": "lots"})
    with pytest.raises(ConfigError):
        Limits(max_message_bytes=0)


def test_the_token_bucket_refills_at_the_rate() -> None:
    now = [0.0]
    rl = RateLimiter(2.0, 3, clock=lambda: now[0])
    assert [rl.allow("A") for _ in range(4)] == [True, True, True, False]
    assert rl.allow("B"), "buckets are per vehicle"
    now[0] += 0.5  # one token back
    assert rl.allow("A") and not rl.allow("A")
    assert RateLimiter(0, 1).allow("A"), "rate 0 = no limit"


def test_an_oversized_report_is_refused_and_notified_and_nothing_is_written(rig: Rig) -> None:
    rig.manager.set_limits(Limits(max_message_bytes=400))
    before = rig.stored()
    big = vector("NTNU", 1, description="x" * 500)
    for topic in (protocol.state_topic("NTNU"), protocol.status_topic("NTNU"), protocol.events_topic("NTNU")):
        rig.send(topic, big)
    assert len(rig.limited()) == 3
    assert rig.limited()[0].detail["limit"] == "max_message_bytes"
    assert rig.stored() == before
    rig.send(protocol.state_topic("NTNU"), vector("NTNU", 2))  # still serving
    assert rig.stored()[0] == before[0] + 1


def test_a_vehicle_over_its_report_rate_is_refused_the_others_go_on(rig: Rig) -> None:
    rig.manager.set_limits(Limits(max_report_rate=0.001, report_burst=5))
    for n in range(20):
        rig.send(protocol.state_topic("PORTO1"), vector("PORTO1", n))
    rig.send(protocol.state_topic("PORTO2"), vector("PORTO2", 1))
    assert rig.stored()[0] == 6  # PORTO1's burst of 5, and PORTO2's one
    limited = rig.limited()
    assert len(limited) == 1, "one notification per burst of refusals, not one per message"
    assert limited[0].vehicle == "PORTO1" and limited[0].detail["limit"] == "max_report_rate"


def test_an_oversized_plan_is_refused_before_parsing(rig: Rig) -> None:
    rig.manager.set_limits(Limits(max_plan_bytes=1000))
    before = rig.stored()
    result = rig.manager.start_mission(plan_text("big"), FLEET.read_text())
    assert not result.accepted and "over the limit" in result.explain()
    assert [n.detail["limit"] for n in rig.limited()] == ["max_plan_bytes"]
    assert rig.stored()[1:] == before[1:] and rig.history.missions() == []
    rig.manager.set_limits(Limits())
    assert rig.manager.start_mission(plan_text("big"), FLEET).accepted


def test_serve_takes_the_limits_as_options() -> None:
    result = CliRunner().invoke(serve_command, ["--help"])
    for option in ("--max-message-bytes", "--max-plan-bytes", "--max-report-rate", "--report-burst"):
        assert option in result.output
    bad = CliRunner().invoke(serve_command, ["--max-report-rate", "-1"])
    assert bad.exit_code == 2
