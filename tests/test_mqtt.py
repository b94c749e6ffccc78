"""MqttTransport against a private Mosquitto (tests/mosquitto.py): delivery, QoS, sessions, auth."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from mtrr_kg import protocol
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import ConfigError, MessageError, TransportError
from mtrr_kg.transport.mqtt import MqttTransport, parse_broker_url
from tests.conftest import free_port, unavailable
from tests.mosquitto import (
    Broker,
    client_factory,
    make_tls_files,
    mosquitto,
    mosquitto_binary,
    password_file,
    running_mosquitto,
)

__all__ = ["client_factory", "mosquitto"]  # the fixtures, re-exported for pytest


class Inbox:
    """A thread-safe handler that records (topic, payload) and lets the test wait for a count."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bytes]] = []
        self._cond = threading.Condition()

    def __call__(self, topic: str, payload: bytes) -> None:
        with self._cond:
            self.items.append((topic, payload))
            self._cond.notify_all()

    def wait(self, n: int, timeout: float = 10.0) -> list[tuple[str, bytes]]:
        with self._cond:
            self._cond.wait_for(lambda: len(self.items) >= n, timeout)
            return list(self.items)


def test_parse_broker_url() -> None:
    assert parse_broker_url("mqtt://127.0.0.1:1884").port == 1884
    assert parse_broker_url("mqtts://broker.example").port == 8883
    assert parse_broker_url("mqtts://broker.example").tls
    for bad in ("http://x", "mqtt://user:pw@host", "mqtt://", "mqtt://h:99999", "mqtt://h/path"):
        with pytest.raises(ConfigError):
            parse_broker_url(bad)


@pytest.mark.real
def test_unreachable_broker_is_a_transport_error() -> None:
    t = MqttTransport(BrokerSettings(url=f"mqtt://127.0.0.1:{free_port()}"), client_id="nobody")
    with pytest.raises(TransportError, match="cannot reach the MQTT broker"):
        t.connect(timeout=2)


@pytest.mark.real
@pytest.mark.parametrize("qos", [0, 1])
def test_publish_subscribe_with_wildcard(client_factory: Callable[..., MqttTransport], qos: int) -> None:
    sub = client_factory("sub", clean_start=True)
    pub = client_factory("pub", clean_start=True)
    inbox = Inbox()
    sub.subscribe(protocol.ALL_TASK_STATUS, inbox, qos=qos)
    for v in ("NTNU", "PORTO1"):
        pub.publish(protocol.status_topic(v), {"vehicle": v, "n": 1}, qos=qos)
    pub.publish(protocol.events_topic("NTNU"), {"not": "matched"}, qos=qos)
    items = inbox.wait(2)
    assert sorted(t for t, _ in items) == [protocol.status_topic("NTNU"), protocol.status_topic("PORTO1")]
    time.sleep(0.2)
    assert len(inbox.items) == 2  # the events message did not match the filter


@pytest.mark.real
def test_unsubscribe_stops_delivery(client_factory: Callable[..., MqttTransport]) -> None:
    sub = client_factory("sub", clean_start=True)
    pub = client_factory("pub", clean_start=True)
    inbox = Inbox()
    s = sub.subscribe("mtrr/x", inbox)
    pub.publish("mtrr/x", b"1")
    inbox.wait(1)
    sub.unsubscribe(s)
    time.sleep(0.2)
    pub.publish("mtrr/x", b"2")
    time.sleep(0.3)
    assert [p for _, p in inbox.items] == [b"1"]


@pytest.mark.real
def test_reconnects_and_resubscribes_after_broker_restart(
    mosquitto: Broker, client_factory: Callable[..., MqttTransport]
) -> None:
    # clean_start=True: the broker forgets the subscription, so delivery after the restart proves
    # that the transport subscribed again by itself.
    sub = client_factory("sub", clean_start=True)
    inbox = Inbox()
    sub.subscribe("mtrr/restart", inbox)
    mosquitto.stop()
    time.sleep(0.5)
    assert not sub.connected
    mosquitto.start()
    deadline = time.monotonic() + 20
    while not sub.connected and time.monotonic() < deadline:
        time.sleep(0.1)
    assert sub.connected
    time.sleep(0.3)  # let the re-subscription reach the broker
    pub = client_factory("pub", clean_start=True)
    pub.publish("mtrr/restart", b"after", qos=1)
    assert inbox.wait(1) == [("mtrr/restart", b"after")]


@pytest.mark.real
def test_persistent_session_delivers_messages_queued_while_offline(
    client_factory: Callable[..., MqttTransport],
) -> None:
    first = client_factory("manager")
    first.subscribe(protocol.ALL_TASK_STATUS, Inbox(), qos=1)
    first.close()
    pub = client_factory("vehicle", clean_start=True)
    for i in range(5):
        pub.publish(protocol.status_topic("NTNU"), {"i": i}, qos=1)
    time.sleep(0.3)
    inbox = Inbox()
    again = client_factory("manager", connect=False)
    again.subscribe(protocol.ALL_TASK_STATUS, inbox, qos=1)  # before connect: queued messages need it
    again.connect(timeout=5)
    items = inbox.wait(5)
    assert [p for _, p in items] == [f'{{"i":{i}}}'.encode() for i in range(5)]


@pytest.mark.real
def test_state_topics_use_state_qos_and_qos0_is_not_queued_offline(
    client_factory: Callable[..., MqttTransport],
) -> None:
    first = client_factory("manager")
    first.subscribe(protocol.ALL_STATE, Inbox(), qos=1)  # downgraded to state_qos=0
    first.close()
    pub = client_factory("vehicle", clean_start=True)
    pub.publish(protocol.state_topic("NTNU"), {"x": 1}, qos=1)
    time.sleep(0.3)
    inbox = Inbox()
    again = client_factory("manager", connect=False)
    again.subscribe(protocol.ALL_STATE, inbox)
    again.connect(timeout=5)
    time.sleep(0.5)
    assert inbox.items == []  # QoS 0 messages are not kept for an offline subscriber


@pytest.mark.real
def test_ack_after_handler_redelivers_when_the_handler_failed(
    client_factory: Callable[..., MqttTransport],
) -> None:
    calls: list[bytes] = []

    def failing(topic: str, payload: bytes) -> None:
        calls.append(payload)
        raise RuntimeError("history commit failed")

    sub = client_factory("manager", connect=False, ack_after_handler=True)
    sub.subscribe("mtrr/durable", failing, qos=1)
    sub.connect(timeout=5)
    pub = client_factory("vehicle", clean_start=True)
    pub.publish("mtrr/durable", b"report", qos=1)
    deadline = time.monotonic() + 5
    while not calls and time.monotonic() < deadline:
        time.sleep(0.05)
    assert calls == [b"report"]
    sub.close()
    inbox = Inbox()
    again = client_factory("manager", connect=False, ack_after_handler=True)
    again.subscribe("mtrr/durable", inbox, qos=1)
    again.connect(timeout=5)
    assert inbox.wait(1) == [("mtrr/durable", b"report")]  # not acknowledged ⇒ delivered again
    again.close()
    third = Inbox()
    last = client_factory("manager", connect=False, ack_after_handler=True)
    last.subscribe("mtrr/durable", third, qos=1)
    last.connect(timeout=5)
    time.sleep(0.5)
    assert third.items == []  # acknowledged after the handler returned ⇒ not delivered again


@pytest.mark.real
def test_message_error_in_handler_is_acknowledged(client_factory: Callable[..., MqttTransport]) -> None:
    seen: list[bytes] = []

    def refusing(topic: str, payload: bytes) -> None:
        seen.append(payload)
        protocol.parse_task_status(topic, payload)  # raises MessageError: not JSON

    sub = client_factory("manager", connect=False, ack_after_handler=True)
    sub.subscribe(protocol.ALL_TASK_STATUS, refusing, qos=1)
    sub.connect(timeout=5)
    pub = client_factory("vehicle", clean_start=True)
    pub.publish(protocol.status_topic("NTNU"), b"not json", qos=1)
    deadline = time.monotonic() + 5
    while not seen and time.monotonic() < deadline:
        time.sleep(0.05)
    with pytest.raises(MessageError):
        protocol.parse_task_status(protocol.status_topic("NTNU"), seen[0])
    sub.close()
    again = Inbox()
    sub2 = client_factory("manager", connect=False, ack_after_handler=True)
    sub2.subscribe(protocol.ALL_TASK_STATUS, again, qos=1)
    sub2.connect(timeout=5)
    time.sleep(0.5)
    assert again.items == []  # a malformed message is not redelivered forever


@pytest.fixture
def auth_broker(tmp_path: Path) -> Iterator[Broker]:
    if mosquitto_binary() is None:
        unavailable("mosquitto is not installed")
    secrets = password_file(tmp_path, {"mtrr": "s3cret"})
    with running_mosquitto(tmp_path, password_file=secrets) as broker:
        yield broker


@pytest.mark.real
def test_username_and_password(auth_broker: Broker) -> None:
    good = MqttTransport(
        BrokerSettings(url=auth_broker.url, username="mtrr", password="s3cret"), client_id="ok"
    )
    good.connect(timeout=5)
    inbox = Inbox()
    good.subscribe("mtrr/auth", inbox)
    good.publish("mtrr/auth", b"hello")
    assert inbox.wait(1) == [("mtrr/auth", b"hello")]
    good.close()


@pytest.mark.real
@pytest.mark.parametrize(("user", "secret"), [("mtrr", "wrong"), (None, None)])
def test_wrong_or_missing_password_is_a_transport_error(
    auth_broker: Broker, user: str | None, secret: str | None
) -> None:
    bad = MqttTransport(BrokerSettings(url=auth_broker.url, username=user, password=secret), client_id="bad")
    start = time.monotonic()
    with pytest.raises(TransportError, match="refused the connection"):
        bad.connect(timeout=5)
    assert time.monotonic() - start < 4  # refused promptly, not after the timeout


@pytest.mark.real
def test_tls_with_a_private_ca(tmp_path: Path) -> None:
    if mosquitto_binary() is None:
        unavailable("mosquitto is not installed")
    files = make_tls_files(tmp_path / "tls")
    with running_mosquitto(tmp_path, tls=files) as broker:
        assert broker.url.startswith("mqtts://")
        secure = MqttTransport(BrokerSettings(url=broker.url, ca_file=str(files.ca)), client_id="tls")
        secure.connect(timeout=5)
        inbox = Inbox()
        secure.subscribe("mtrr/tls", inbox)
        secure.publish("mtrr/tls", b"secret")
        assert inbox.wait(1) == [("mtrr/tls", b"secret")]
        secure.close()
        # Without our CA the server certificate is not trusted.
        untrusted = MqttTransport(BrokerSettings(url=broker.url), client_id="tls2")
        with pytest.raises(TransportError, match="cannot reach the MQTT broker"):
            untrusted.connect(timeout=5)
        # A plain client on the TLS port gets no MQTT answer.
        plain = MqttTransport(BrokerSettings(url=broker.url.replace("mqtts", "mqtt")), client_id="plain")
        with pytest.raises(TransportError):
            plain.connect(timeout=2)


@pytest.mark.real
def test_qos1_published_while_the_broker_is_down_arrives_after_restart(
    mosquitto: Broker, client_factory: Callable[..., MqttTransport]
) -> None:
    inbox = Inbox()
    sub = client_factory("manager", connect=False)
    sub.subscribe("mtrr/queued", inbox, qos=1)
    sub.connect(timeout=5)
    pub = client_factory("vehicle")
    mosquitto.stop()
    time.sleep(0.3)
    for i in range(3):
        pub.publish("mtrr/queued", f"{i}".encode(), qos=1)  # queued in the client while offline
    pub.publish("mtrr/queued", b"lost", qos=0)
    assert pub.dropped == 1
    mosquitto.start()
    items = inbox.wait(3, timeout=30)
    assert [p for _, p in items] == [b"0", b"1", b"2"]


@pytest.mark.real
@pytest.mark.parametrize("ack_after_handler", [False, True])
def test_queued_messages_reach_a_handler_subscribed_after_connect(
    client_factory: Callable[..., MqttTransport], ack_after_handler: bool
) -> None:
    # mtrr serve connects first and attaches the manager afterwards: the session's queue arrives in
    # between and must neither be lost nor (with ack_after_handler) acknowledged unhandled.
    first = client_factory("manager", ack_after_handler=ack_after_handler)
    first.subscribe(protocol.ALL_TASK_STATUS, Inbox(), qos=1)
    first.subscribe(protocol.ALL_EVENTS, Inbox(), qos=1)
    first.close()
    pub = client_factory("vehicle", clean_start=True)
    for i in range(20):
        pub.publish(protocol.status_topic("NTNU"), {"i": i}, qos=1)
    pub.publish(protocol.events_topic("NTNU"), {"e": 1}, qos=1)
    time.sleep(0.3)
    again = client_factory("manager", ack_after_handler=ack_after_handler)  # connects
    time.sleep(0.5)  # the queue has arrived by now, before any handler
    statuses, events = Inbox(), Inbox()
    again.subscribe(protocol.ALL_TASK_STATUS, statuses, qos=1)
    assert [p for _, p in statuses.wait(20)] == [f'{{"i":{i}}}'.encode() for i in range(20)]
    assert events.items == []
    again.subscribe(protocol.ALL_EVENTS, events, qos=1)
    assert [p for _, p in events.wait(1)] == [b'{"e":1}']
    again.close()
    # Everything was handled, hence acknowledged: nothing comes a second time.
    late = Inbox()
    last = client_factory("manager", connect=False, ack_after_handler=ack_after_handler)
    last.subscribe("mtrr/#", late, qos=1)
    last.connect(timeout=5)
    time.sleep(0.5)
    assert late.items == []


def test_a_flood_of_early_qos0_messages_does_not_push_out_a_qos1_one(monkeypatch: pytest.MonkeyPatch) -> None:
    # A restart under load: state vectors (QoS 0) pour in before the handlers are subscribed. They are
    # capped (oldest dropped); a task status (QoS 1) kept among them must survive, and both kinds are
    # replayed in arrival order. No broker: the network callback is called directly.
    import paho.mqtt.client as paho

    from mtrr_kg.transport import mqtt

    monkeypatch.setattr(mqtt, "MAX_EARLY_MESSAGES", 5)
    transport = MqttTransport(BrokerSettings(url="mqtt://127.0.0.1:1"), client_id="early")

    def message(topic: str, payload: bytes, qos: int) -> paho.MQTTMessage:
        m = paho.MQTTMessage(topic=topic.encode())
        m.payload, m.qos = payload, qos
        return m

    try:
        transport._on_message(transport._client, None, message(protocol.status_topic("NTNU"), b"s", 1))
        for i in range(12):
            transport._on_message(
                transport._client, None, message(protocol.state_topic("NTNU"), b"%d" % i, 0)
            )
        everything = Inbox()
        transport.subscribe("mtrr/vehicles/#", everything)
        assert [p for _, p in everything.items] == [b"s", b"7", b"8", b"9", b"10", b"11"]
    finally:
        transport.close()


@pytest.mark.real
def test_on_sent_runs_once_the_broker_acknowledged_even_after_an_outage(
    mosquitto: Broker, client_factory: Callable[..., MqttTransport]
) -> None:
    pub = client_factory("dispatcher")
    acked: list[str] = []
    done = threading.Event()

    def sent(name: str) -> Callable[[], None]:
        def callback() -> None:
            acked.append(name)
            if len(acked) == 2:
                done.set()

        return callback

    pub.publish("mtrr/acked", b"1", qos=1, on_sent=sent("online"))
    mosquitto.stop()
    time.sleep(0.3)
    pub.publish("mtrr/acked", b"2", qos=1, on_sent=sent("offline"))
    time.sleep(0.5)
    assert acked == ["online"]  # the second is queued in the client: not acknowledged yet
    mosquitto.start()
    assert done.wait(30)
    assert acked == ["online", "offline"]
