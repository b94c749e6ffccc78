"""Broker access control and operator identity (issue 14, item 13), against a real private Mosquitto
with a password file and the ACL *as printed in docs/operations.md* (so the documented ACL is the
tested one): the manager alone writes control topics, only operators write their own command topic,
and a command carries its operator's name into the log and the reply.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mtrr_kg import protocol
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import MessageError
from mtrr_kg.operator import OperatorClient
from mtrr_kg.plan import read_rdf
from mtrr_kg.station import Station
from mtrr_kg.testing import wait_until
from mtrr_kg.transport.mqtt import MqttTransport
from tests.conftest import REPO, unavailable
from tests.mosquitto import Broker, mosquitto_binary, password_file, running_mosquitto
from tests.reliability import FLEET, plan_text

USERS = {
    "mtrr-manager": "manager-pass",
    "alice": "alice-pass",
    "NTNU": "ntnu-pass",
    "PORTO1": "porto1-pass",
}
QUIET_S = 1.5  # how long "nothing arrives" is waited for: the broker drops denied messages at once


def documented_acl() -> str:
    """The ACL file text from docs/operations.md (the fenced block starting with its title line)."""
    text = (REPO / "docs" / "operations.md").read_text()
    match = re.search(r"```text\n(# mtrr-kg broker ACL.*?)```", text, re.DOTALL)
    assert match, "docs/operations.md has no ACL block"
    return match.group(1)


class Inbox:
    def __init__(self) -> None:
        self.items: list[tuple[str, bytes]] = []
        self.lock = threading.Lock()

    def __call__(self, topic: str, payload: bytes) -> None:
        with self.lock:
            self.items.append((topic, payload))

    def topics(self) -> list[str]:
        with self.lock:
            return [t for t, _ in self.items]

    def replies(self) -> list[protocol.Reply]:
        with self.lock:
            return [protocol.parse_reply(t, p) for t, p in self.items]


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    if mosquitto_binary() is None:
        unavailable("mosquitto is not installed")
    acl = tmp_path / "mosquitto.acl"
    acl.write_text(documented_acl())
    with running_mosquitto(tmp_path, password_file=password_file(tmp_path, USERS), acl_file=acl) as b:
        yield b


class Rig:
    def __init__(self, broker: Broker, folder: Path) -> None:
        self.broker = broker
        self.clients: list[MqttTransport] = []
        manager = self.client("mtrr-manager", ack_after_handler=True)
        self.station = Station.open(manager, data=folder / "data", threaded_writer=False)
        self.station.manager.load_fleet(read_rdf(FLEET))

    def client(self, user: str, **kwargs: object) -> MqttTransport:
        settings = BrokerSettings(self.broker.url, user, USERS[user], None)
        t = MqttTransport(settings, client_id=f"{user}-{len(self.clients)}", clean_start=True, **kwargs)  # type: ignore[arg-type]
        t.connect(timeout=10)
        self.clients.append(t)
        return t

    def close(self) -> None:
        self.station.close()
        for t in reversed(self.clients):
            t.close()


@pytest.fixture
def rig(broker: Broker, tmp_path: Path) -> Iterator[Rig]:
    r = Rig(broker, tmp_path)
    yield r
    r.close()


def command(request_id: str, name: str, **args: Any) -> bytes:
    return json.dumps(protocol.command_message(request_id, name, **args)).encode()


@pytest.mark.real
def test_the_acl_lets_only_the_manager_control_vehicles_and_only_operators_command(
    rig: Rig, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="mtrr_kg.operator")
    ntnu = rig.client("NTNU")
    control, tasks = Inbox(), Inbox()
    ntnu.subscribe(protocol.control_topic("NTNU"), control, qos=1)
    ntnu.subscribe(protocol.tasks_topic("NTNU"), tasks, qos=1)
    alice = rig.client("alice")
    replies = Inbox()
    alice.subscribe(f"{protocol.REPLIES}/+", replies, qos=1)
    porto1 = rig.client("PORTO1")
    abort = json.dumps(protocol.control_message("fig4", "ABORT")).encode()

    # Nobody but the manager writes a vehicle's control topic: an operator, another vehicle.
    alice.publish(protocol.control_topic("NTNU"), abort, qos=1)
    porto1.publish(protocol.control_topic("NTNU"), abort, qos=1)
    # Nobody may write the legacy shared command topic, nor another operator's.
    ntnu.publish(protocol.COMMANDS, command("spoof-legacy", "list"), qos=1)
    porto1.publish(protocol.operator_commands_topic("alice"), command("spoof-alice", "list"), qos=1)
    alice.publish(protocol.operator_commands_topic("bob"), command("spoof-bob", "list"), qos=1)
    # A vehicle may write "its own" operator topic (the %u pattern): the manager refuses it.
    ntnu.publish(protocol.operator_commands_topic("NTNU"), command("vehicle-as-operator", "list"), qos=1)
    wait_until(lambda: len(replies.topics()) >= 1, 10, "the manager's refusal of the vehicle's command")
    time.sleep(QUIET_S)
    assert control.topics() == []
    got = replies.replies()
    assert [(r.request_id, r.ok, r.operator) for r in got] == [("vehicle-as-operator", False, "NTNU")]
    assert got[0].error is not None and "vehicles cannot send operator commands" in got[0].error

    # The operator's own topic works, and the reply names who was obeyed.
    client = OperatorClient(rig.client("alice"), timeout=30, operator="alice")
    listed = client.request("list")
    assert (listed.ok, listed.operator) == (True, "alice")
    started = client.request("start", plan=plan_text("acl"))
    assert started.ok and started.operator == "alice", started.error
    wait_until(lambda: len(tasks.topics()) >= 1, 10, "NTNU's first task, written by the manager")
    aborted = client.request("abort", "acl", vehicle="NTNU")
    assert aborted.ok and aborted.operator == "alice", aborted.error
    wait_until(lambda: len(control.topics()) == 1, 10, "the manager's ABORT on NTNU's control topic")
    logged = [r.getMessage() for r in caplog.records if r.name == "mtrr_kg.operator"]
    assert any(re.fullmatch(r"operator command abort \(request .+\) from alice", m) for m in logged), logged


def test_operator_names_from_topics() -> None:
    assert protocol.operator_of(protocol.COMMANDS) == protocol.ANONYMOUS_OPERATOR == "anonymous"
    assert protocol.operator_of("mtrr/operator/alice/commands") == "alice"
    assert protocol.operator_commands_topic("alice") == "mtrr/operator/alice/commands"
    for topic in (
        "mtrr/operator/replies/commands",  # a reply whose request id is "commands"
        "mtrr/operator/anonymous/commands",
        "mtrr/operator/a/b/commands",
        "mtrr/vehicles/NTNU/commands",
    ):
        with pytest.raises(MessageError):
            protocol.operator_of(topic)
    with pytest.raises(MessageError):
        protocol.operator_commands_topic("a+b")
