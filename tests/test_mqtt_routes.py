"""The transport's topic → handlers table follows subscribe and unsubscribe (no broker: the network
callback is called directly), and stays bounded whatever topics arrive."""

from __future__ import annotations

import paho.mqtt.client as paho
import pytest

from mtrr_kg import protocol
from mtrr_kg.config import BrokerSettings
from mtrr_kg.transport import mqtt
from mtrr_kg.transport.mqtt import MqttTransport


def _message(topic: str, payload: bytes) -> paho.MQTTMessage:
    m = paho.MQTTMessage(topic=topic.encode())
    m.payload, m.qos = payload, 0
    return m


def test_a_topic_reaches_the_handlers_subscribed_when_it_arrives() -> None:
    transport = MqttTransport(BrokerSettings(url="mqtt://127.0.0.1:1"), client_id="routes")
    got: dict[str, list[bytes]] = {"state": [], "all": []}
    topic = protocol.state_topic("NTNU")
    deliver = transport._on_message
    try:
        first = transport.subscribe("mtrr/vehicles/+/state", lambda t, p: got["state"].append(p))
        deliver(transport._client, None, _message(topic, b"1"))
        everything = transport.subscribe("mtrr/vehicles/#", lambda t, p: got["all"].append(p))
        deliver(transport._client, None, _message(topic, b"2"))
        transport.unsubscribe(first)
        deliver(transport._client, None, _message(topic, b"3"))
        transport.unsubscribe(everything)
        deliver(transport._client, None, _message(topic, b"4"))  # kept as early: no handler now
        assert got == {"state": [b"1", b"2"], "all": [b"2", b"3"]}
        assert transport.received == 3
    finally:
        transport.close()


def test_the_table_is_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mqtt, "MAX_ROUTES", 8)
    transport = MqttTransport(BrokerSettings(url="mqtt://127.0.0.1:1"), client_id="routes-bound")
    got: list[str] = []
    try:
        transport.subscribe("mtrr/vehicles/+/state", lambda t, p: got.append(t))
        for i in range(50):
            transport._on_message(transport._client, None, _message(protocol.state_topic(f"v{i}"), b"x"))
        assert len(transport._routes) <= 8
        assert len(got) == 50
    finally:
        transport.close()
