"""Operator commands off the MQTT network thread (issue 14, item 6): while a start is read and
validated, the manager goes on storing reports; commands still run one at a time, in order.

Against a private Mosquitto, with the station's own MQTT transport (``ack_after_handler``, as in
``mtrr serve``). The slow part of the start is held on a gate so the test does not depend on timing:
before the fix, the check ran on the network thread under the manager's lock, so no vector was
stored until it ended.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mtrr_kg import protocol, validation
from mtrr_kg.config import BrokerSettings
from mtrr_kg.operator import CommandChannel, OperatorClient
from mtrr_kg.plan import read_rdf
from mtrr_kg.protocol import Reply
from mtrr_kg.station import Station
from mtrr_kg.testing import state_vector, wait_until
from mtrr_kg.transport.mqtt import MqttTransport
from tests.mosquitto import Broker, mosquitto
from tests.reliability import FLEET, plan_text

__all__ = ["mosquitto"]


def vector(codename: str, n: int) -> bytes:
    return json.dumps(
        state_vector(codename, time=f"2026-12-12T10:00:{n:02d}Z", msg_id=f"{codename}-{n}")
    ).encode()


class Rig:
    def __init__(self, broker: Broker, folder: Path) -> None:
        settings = BrokerSettings(url=broker.url)
        self.manager_transport = MqttTransport(
            settings, client_id="mtrr-manager", clean_start=True, ack_after_handler=True
        )
        self.manager_transport.connect(timeout=10)
        self.station = Station.open(self.manager_transport, data=folder / "data", threaded_writer=False)
        self.station.manager.load_fleet(read_rdf(FLEET))
        self.operator = MqttTransport(settings, client_id="operator", clean_start=True)
        self.operator.connect(timeout=10)
        self.vehicle = MqttTransport(settings, client_id="vehicle-ntnu", clean_start=True)
        self.vehicle.connect(timeout=10)
        self.client = OperatorClient(self.operator, timeout=60)

    def stored(self) -> int:
        return len(self.station.history.state_vectors(vehicle="NTNU"))

    def request_in_background(self, command: str, **args: Any) -> tuple[threading.Thread, list[Reply]]:
        replies: list[Reply] = []
        thread = threading.Thread(target=lambda: replies.append(self.client.request(command, **args)))
        thread.start()
        return thread, replies

    def close(self) -> None:
        self.vehicle.close()
        self.operator.close()
        self.station.close()
        self.manager_transport.close()


@pytest.fixture
def rig(mosquitto: Broker, tmp_path: Path) -> Iterator[Rig]:
    r = Rig(mosquitto, tmp_path)
    yield r
    r.close()


@pytest.fixture
def gate(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[threading.Event, threading.Event]]:
    """(entered, release): validation's shapes step signals ``entered`` and waits for ``release``."""
    entered, release = threading.Event(), threading.Event()
    real = validation._run_shapes

    def held(*args: object, **kwargs: object) -> object:
        entered.set()
        release.wait(30)
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(validation, "_run_shapes", held)
    yield entered, release
    release.set()


@pytest.mark.real
def test_state_vectors_are_stored_while_a_start_is_checked(
    rig: Rig, gate: tuple[threading.Event, threading.Event]
) -> None:
    entered, release = gate
    thread, replies = rig.request_in_background("start", plan=plan_text("while-checked"))
    assert entered.wait(20), "the start never reached validation"
    for n in range(5):
        rig.vehicle.publish(protocol.state_topic("NTNU"), vector("NTNU", n), qos=0)
    try:
        wait_until(lambda: rig.stored() == 5, 15, "5 state vectors stored while the start is checked")
        # A second command waits its turn behind the start (one at a time, in order) but is taken.
        status_thread, status = rig.request_in_background("status")
        time.sleep(0.3)
        assert status == []
    finally:
        release.set()
    thread.join(60)
    status_thread.join(60)
    assert replies and replies[0].ok, replies
    assert replies[0].result["mission"] == "while-checked"
    assert status and status[0].ok
    assert [m["mission"] for m in status[0].result["missions"]] == ["while-checked"]


@pytest.mark.real
def test_a_full_queue_is_refused_at_once(rig: Rig, gate: tuple[threading.Event, threading.Event]) -> None:
    entered, release = gate
    channel = rig.station.channel
    channel.max_queued = 2
    first, _ = rig.request_in_background("start", plan=plan_text("queue-head"))
    assert entered.wait(20)
    second, queued = rig.request_in_background("status")  # the second in the queue
    wait_until(lambda: channel._queued == 2, 10, "two commands queued")
    try:
        refused = rig.client.request("status")
        assert not refused.ok and refused.error is not None and "busy" in refused.error
    finally:
        release.set()
    first.join(60)
    second.join(60)
    assert queued and queued[0].ok


@pytest.mark.real
def test_without_background_a_command_is_replied_before_on_command_returns(rig: Rig) -> None:
    # The library default (tests, in-process runs): no worker, the reply is published synchronously;
    # on the legacy shared topic the operator is "anonymous", on an operator's topic its name.
    published: list[tuple[str, object]] = []

    class Recorder:
        def publish(self, topic: str, payload: object, qos: int = 1, on_sent: object = None) -> None:
            published.append((topic, payload))

    channel = CommandChannel(rig.station.manager, Recorder())  # type: ignore[arg-type]
    channel.on_command(protocol.COMMANDS, json.dumps(protocol.command_message("r1", "list")).encode())
    channel.on_command(
        protocol.operator_commands_topic("alice"), json.dumps(protocol.command_message("r2", "list")).encode()
    )
    assert [(t, p["operator"]) for t, p in published] == [  # type: ignore[index]
        (protocol.reply_topic("r1"), "anonymous"),
        (protocol.reply_topic("r2"), "alice"),
    ]
