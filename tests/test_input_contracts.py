"""Limits that agree end to end (issue 14, item 4) and operator commands checked against their schema
before they act (item 10)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest

from mtrr_kg import protocol
from mtrr_kg.errors import MessageError
from mtrr_kg.manager import MissionManager
from mtrr_kg.model import EventReport, Notification, StateVector, TaskStatus, TaskStatusReport
from mtrr_kg.operator import CommandChannel
from mtrr_kg.plan import read_rdf
from mtrr_kg.protocol import OperatorCommand
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.history import schema as hs
from mtrr_kg.testing import FakeClock
from mtrr_kg.transport import InProcessBus
from tests.reliability import FLEET, plan_text

T0 = datetime(2026, 12, 12, 10, 0, tzinfo=UTC)


class Rig:
    def __init__(self, tmp_path: Path) -> None:
        self.graph = open_graph_store("memory:")
        self.history = History(f"sqlite:///{tmp_path / 'h.sqlite'}")
        self.bus = InProcessBus()
        self.manager = MissionManager(self.graph, self.history, self.bus, clock=FakeClock())
        self.manager.load_fleet(read_rdf(FLEET))
        self.notes: list[Notification] = []
        self.manager.observe(self.notes.append)
        self.manager.attach()
        self.channel = CommandChannel(self.manager, self.bus)
        self.channel.attach()
        self.replies: dict[str, dict[str, Any]] = {}
        self.sent: list[tuple[str, dict[str, Any]]] = []
        self.bus.subscribe(f"{protocol.REPLIES}/+", lambda t, p: self.replies.update({t: json.loads(p)}))
        self.bus.subscribe("mtrr/vehicles/+/control", lambda t, p: self.sent.append((t, json.loads(p))))

    def send(self, topic: str, payload: dict[str, Any] | bytes) -> None:
        self.bus.publish(topic, payload, qos=1)
        self.bus.pump()

    def command(self, rid: str, **fields: Any) -> dict[str, Any]:
        self.send(protocol.COMMANDS, {"request_id": rid, **fields})
        return self.replies[protocol.reply_topic(rid)]

    def close(self) -> None:
        self.history.close()
        self.graph.close()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    yield r
    r.close()


# --- item 4: the protocol's limits are the history's ----------------------------------------------------
def test_the_protocol_limits_are_the_history_column_sizes() -> None:
    assert protocol.MAX_MSG_ID_LENGTH == hs.MSG_ID_LEN
    assert protocol.MAX_CODENAME_LENGTH == hs.NAME_LEN
    assert protocol.MAX_MISSION_ID_LENGTH == hs.ID_LEN
    for kind in ("task_status", "state", "event"):
        props = protocol.SCHEMAS[kind]["properties"]
        assert props["msg_id"]["maxLength"] == hs.MSG_ID_LEN
        assert props["vehicle"]["maxLength"] == hs.NAME_LEN
    assert protocol.SCHEMAS["task_status"]["properties"]["mission"]["maxLength"] == hs.ID_LEN


def test_the_longest_report_the_protocol_accepts_can_be_stored(tmp_path: Path) -> None:
    code = "V" * protocol.MAX_CODENAME_LENGTH
    msg = "m" * protocol.MAX_MSG_ID_LENGTH
    with History(f"sqlite:///{tmp_path / 'h.sqlite'}") as h:
        v = StateVector(code, T0, 1.0, 2.0, 3.0, 0.0, 1.0, 90.0, msg)
        assert h.append_state_vectors([(v, None)]) == 1
        assert h.append_event(EventReport(code, T0, "LEAK", "info", "x", msg), None)
        r = TaskStatusReport(code, "i" * protocol.MAX_MISSION_ID_LENGTH, "urn:t", TaskStatus.RUNNING, T0, msg)
        assert h.append_status(r, accepted=False, note="unknown mission")


@pytest.mark.parametrize("length", [256, 1024])
def test_a_msg_id_the_history_cannot_keep_is_refused_before_it_is_acknowledged(rig: Rig, length: int) -> None:
    vector = {
        "vehicle": "NTNU",
        "time": "2026-12-12T10:00:00Z",
        "lat": 63.4,
        "lon": 10.4,
        "depth": 5.0,
        "altitude": 0.0,
        "speed": 1.0,
        "heading": 90.0,
        "msg_id": "x" * length,
    }
    status = {
        "vehicle": "NTNU",
        "mission": "nope",
        "task": "urn:t",
        "status": "COMPLETED",
        "time": "2026-12-12T10:00:00Z",
        "msg_id": "y" * length,
    }
    rig.send(protocol.state_topic("NTNU"), vector)
    rig.send(protocol.status_topic("NTNU"), status)
    # The parser refuses them (a MessageError: the transport acknowledges a malformed message, which
    # would fail again) and the operator is told why; before, they passed, and the history dropped them.
    refused = [n for n in rig.notes if n.kind == "message_refused"]
    assert len(refused) == 2
    assert all("msg_id" in n.detail["reason"] and "255" in n.detail["reason"] for n in refused)
    rig.manager.flush_intake()
    assert rig.history.count("state_vectors") == 0 and rig.history.count("status_reports") == 0
    with pytest.raises(MessageError):
        protocol.parse_state_vector(protocol.state_topic("NTNU"), json.dumps(vector).encode())


def test_a_codename_longer_than_the_history_keeps_is_no_topic() -> None:
    with pytest.raises(MessageError):
        protocol.state_topic("N" * (protocol.MAX_CODENAME_LENGTH + 1))
    assert protocol.state_topic("N" * protocol.MAX_CODENAME_LENGTH)


# --- item 10: operator commands checked before they act -------------------------------------------------
def test_an_abort_whose_vehicle_is_malformed_is_refused_and_aborts_nothing(rig: Rig) -> None:
    started = rig.command("s1", command="start", plan=plan_text("c1"))
    assert started["ok"], started
    reply = rig.command("a1", command="abort", mission="c1", vehicle=["NTNU"])
    assert not reply["ok"] and "'vehicle'" in reply["error"]
    assert rig.sent == [], "no ABORT sent to any vehicle"
    assert rig.manager.status("c1")[0]["state"] == "ACTIVE"
    assert not [n for n in rig.notes if n.kind in ("mission_aborted", "vehicle_plan_aborted")]
    # A well-formed one aborts that vehicle only.
    ok = rig.command("a2", command="abort", mission="c1", vehicle="NTNU")
    assert ok["ok"] and [t for t, _ in rig.sent] == ["mtrr/vehicles/NTNU/control"]


@pytest.mark.parametrize(
    ("fields", "named"),
    [
        ({"command": "reassign", "mission": "c1", "vehicle": "NTNU", "decline": "yes"}, "decline"),
        ({"command": "reassign", "mission": "c1", "vehicle": "NTNU", "to": {"v": 1}}, "to"),
        ({"command": "reassign", "mission": "c1"}, "vehicle"),
        ({"command": "edit", "mission": "c1", "vehicle": "NTNU", "edit": "delete"}, "edit"),
        ({"command": "edit", "mission": "c1", "vehicle": "NTNU"}, "edit"),
        ({"command": "edit", "mission": "c1", "vehicle": "NTNU", "edit": "skip", "action": 7}, "action"),
        ({"command": "fleet_status", "refresh": "true"}, "refresh"),
        ({"command": "fleet_show"}, "vehicle"),
        ({"command": "fleet_remove", "vehicle": "NT+NU"}, "vehicle"),
        ({"command": "fleet_load"}, "fleet"),
        ({"command": "start", "plan": "x", "mode": "fast"}, "mode"),
        ({"command": "status", "mission": ["c1"]}, "mission"),
    ],
)
def test_every_malformed_command_is_refused_naming_its_field(
    rig: Rig, fields: dict[str, Any], named: str
) -> None:
    assert rig.command("s1", command="start", plan=plan_text("c1"))["ok"]
    before = (rig.history.count("notifications"), rig.history.count("task_state_log"), len(rig.sent))
    reply = rig.command("bad", **fields)
    assert not reply["ok"] and f"'{named}'" in reply["error"], reply
    assert (rig.history.count("notifications"), rig.history.count("task_state_log"), len(rig.sent)) == before
    assert rig.manager.fleet_list()  # nothing removed


def test_execute_refuses_a_malformed_vehicle_too(rig: Rig) -> None:
    assert rig.command("s1", command="start", plan=plan_text("c1"))["ok"]
    ok, error, _ = rig.channel.execute(OperatorCommand("x", "abort", "c1", {"vehicle": ["NTNU"]}))
    assert not ok and error is not None and "'vehicle'" in error
    assert rig.manager.status("c1")[0]["state"] == "ACTIVE" and rig.sent == []
