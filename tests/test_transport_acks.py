"""Deferred acknowledgements (issue 20, item 1): PUBACKs in delivery order, and a QoS 1 state vector
acknowledged only once the group commit that holds it returned."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from mtrr_kg import protocol
from mtrr_kg.errors import StoreError
from mtrr_kg.station import Station
from mtrr_kg.transport import InProcessBus, Transport
from mtrr_kg.transport.acks import OrderedAcks
from mtrr_kg.transport.base import AckToken
from mtrr_kg.transport.mqtt import MqttTransport
from tests.mosquitto import client_factory, mosquitto

__all__ = ["client_factory", "mosquitto"]


def _recorded() -> tuple[OrderedAcks, list[int]]:
    """Ordered acknowledgements that send one at a time, and the packet ids they sent, in order."""
    sent: list[int] = []
    return OrderedAcks(lambda mid, qos: sent.append(mid)), sent


def test_acks_leave_in_delivery_order_whatever_order_they_are_released_in() -> None:
    acks, sent = _recorded()
    a, b, c = (acks.enter(mid, 1) for mid in (7, 8, 9))
    c.ack()
    b.ack()
    assert sent == []  # 7 still held for its commit
    a.ack()
    assert sent == [7, 8, 9]
    assert acks.waiting == 0


def test_an_abandoned_slot_is_passed_over_and_never_acknowledged() -> None:
    acks, sent = _recorded()
    a, b = acks.enter(1, 1), acks.enter(2, 1)
    b.ack()
    a.abandon()
    assert sent == [2]
    a.ack()  # a second release is ignored
    assert sent == [2] and acks.skipped == 1


def test_a_lost_connection_forgets_the_held_slots() -> None:
    acks, sent = _recorded()
    held = acks.enter(1, 1)
    acks.forget()
    held.ack()  # an old packet id must not be acknowledged on the next connection
    after = acks.enter(1, 1)
    after.ack()
    assert sent == [1] and acks.sent == 1 and acks.skipped == 1


def test_a_group_released_together_goes_out_in_one_write_in_delivery_order() -> None:
    one: list[int] = []
    many: list[list[int]] = []
    acks = OrderedAcks(lambda mid, qos: one.append(mid), lambda group: many.append([m for m, _ in group]))
    a, b, c, d = (acks.enter(mid, 1) for mid in (1, 2, 3, 4))
    acks.release_many([c, b])
    assert one == [] and many == []  # 1 still held for its commit: nothing may go out
    b.abandon()  # already released: ignored
    a.abandon()  # its commit failed: passed over, the group behind it goes out at once
    assert many == [[2, 3]] and one == []
    acks.release_many([d])  # a group of one: the plain send
    assert one == [4] and acks.sent == 3 and acks.skipped == 1 and acks.waiting == 0


def test_without_a_group_send_a_group_goes_out_one_by_one() -> None:
    acks, sent = _recorded()
    slots = [acks.enter(mid, 1) for mid in (5, 6, 7)]
    acks.release_many(reversed(slots))
    assert sent == [5, 6, 7]


def test_the_in_process_bus_has_nothing_to_defer() -> None:
    assert InProcessBus().defer_ack() is None


# --- through Mosquitto ------------------------------------------------------------------------------


def _redelivered(make: Callable[..., MqttTransport], topic: str, wait: float = 0.7) -> list[bytes]:
    got: list[bytes] = []
    again = make("manager", connect=False, ack_after_handler=True)
    again.subscribe(topic, lambda t, p: got.append(p), qos=1)
    again.connect(timeout=5)
    time.sleep(wait)
    again.close()
    return got


def _deferring(
    make: Callable[..., MqttTransport], topic: str, keep: Callable[[AckToken | None], None]
) -> MqttTransport:
    """The manager's side, connected, subscribed to ``topic`` at QoS 1: each message's handler defers
    its acknowledgement and hands what :meth:`MqttTransport.defer_ack` gave to ``keep``."""
    sub = make("manager", connect=False, ack_after_handler=True)
    sub.subscribe(topic, lambda t, p: keep(sub.defer_ack()), qos=1)
    sub.connect(timeout=5)
    return sub


def _holding(make: Callable[..., MqttTransport], topic: str) -> tuple[MqttTransport, list[AckToken]]:
    """:func:`_deferring`'s subscriber, and the list it keeps each message's token in (a QoS 1
    message must have one)."""
    tokens: list[AckToken] = []

    def keep(token: AckToken | None) -> None:
        assert token is not None
        tokens.append(token)

    return _deferring(make, topic, keep), tokens


def _wait_for(size: Callable[[], int], count: int) -> None:
    """Polls until ``size()`` reaches ``count``, for 5 s at most (the caller asserts what it needs)."""
    deadline = time.monotonic() + 5
    while size() < count and time.monotonic() < deadline:
        time.sleep(0.02)


def _close_after_pubacks(sub: MqttTransport) -> None:
    time.sleep(0.3)  # let the PUBACKs out before the clean disconnect
    sub.close()


@pytest.mark.real
def test_a_deferred_message_is_acknowledged_only_by_its_token(
    client_factory: Callable[..., MqttTransport],
) -> None:
    tokens: list[AckToken | None] = []
    sub = _deferring(client_factory, "mtrr/held", tokens.append)
    pub = client_factory("vehicle", clean_start=True)
    pub.publish("mtrr/held", b"first", qos=1)
    pub.publish("mtrr/held", b"second", qos=1)
    _wait_for(lambda: len(tokens), 2)
    first, second = tokens
    assert first is not None and second is not None
    second.ack()  # held behind the first: nothing is acknowledged yet
    sub.close()
    assert _redelivered(client_factory, "mtrr/held") == [
        b"first",
        b"second",
    ]  # the handler returned: not enough
    tokens.clear()
    sub = _deferring(client_factory, "mtrr/held", tokens.append)
    _wait_for(lambda: len(tokens), 2)
    for token in tokens:
        assert token is not None
        token.ack()
    _close_after_pubacks(sub)
    assert _redelivered(client_factory, "mtrr/held") == []


@pytest.mark.real
def test_a_group_of_deferred_messages_is_acknowledged_in_one_write(
    client_factory: Callable[..., MqttTransport], monkeypatch: pytest.MonkeyPatch
) -> None:
    sub, tokens = _holding(client_factory, "mtrr/group")
    queued: list[bytes] = []
    real = sub._queue_packet  # paho's _packet_queue, as connect() found it
    assert real is not None

    def spy(command: int, packet: bytes | bytearray, mid: int, qos: int, info: Any = None) -> Any:
        queued.append(bytes(packet))
        return real(command, packet, mid, qos, info)

    monkeypatch.setattr(sub, "_queue_packet", spy)
    pub = client_factory("vehicle", clean_start=True)
    for n in range(5):
        pub.publish("mtrr/group", f"m{n}".encode(), qos=1)
    _wait_for(lambda: len(tokens), 5)
    sub.ack_all(tokens)
    assert len(queued) == 1 and len(queued[0]) == 5 * 4  # five 4-byte PUBACKs side by side
    assert [queued[0][i] for i in range(0, 20, 4)] == [0x40] * 5
    _close_after_pubacks(sub)
    assert _redelivered(client_factory, "mtrr/group") == []  # the broker took every one


@pytest.mark.real
def test_a_failing_one_write_path_falls_back_to_one_ack_per_message(
    client_factory: Callable[..., MqttTransport], monkeypatch: pytest.MonkeyPatch
) -> None:
    sub, tokens = _holding(client_factory, "mtrr/fallback")
    calls: list[int] = []

    def broken(command: int, packet: bytes | bytearray, mid: int, qos: int, info: Any = None) -> Any:
        calls.append(mid)
        raise RuntimeError("paho changed (test)")

    assert sub._queue_packet is not None  # this paho has it
    monkeypatch.setattr(sub, "_queue_packet", broken)
    acked: list[int] = []
    real_ack = sub._client.ack

    def ack(mid: int, qos: int) -> Any:
        acked.append(mid)
        return real_ack(mid, qos)

    monkeypatch.setattr(sub._client, "ack", ack)
    pub = client_factory("vehicle", clean_start=True)
    for group in (4, 3):
        tokens.clear()
        for n in range(group):
            pub.publish("mtrr/fallback", f"m{n}".encode(), qos=1)
        _wait_for(lambda: len(tokens), group)
        assert len(tokens) == group
        sub.ack_all(tokens)  # before: the exception escaped and the group's slots were lost
    assert len(calls) == 1, "tried once, then one ack() per message"
    assert len(acked) == 7 and sub.pubacks.waiting == 0
    _close_after_pubacks(sub)
    assert _redelivered(client_factory, "mtrr/fallback") == []  # the broker took every one


def test_a_paho_without_a_usable_packet_queue_is_noticed_at_connect() -> None:
    from mtrr_kg.transport.mqtt import _packet_queue_of

    class Without:
        pass

    class OtherSignature:
        def _packet_queue(self, packet: bytes) -> None:
            pass

    class Same:
        def _packet_queue(self, command: int, packet: bytes, mid: int, qos: int, info: Any = None) -> None:
            pass

    assert _packet_queue_of(Without()) is None  # type: ignore[arg-type]
    assert _packet_queue_of(OtherSignature()) is None  # type: ignore[arg-type]
    assert _packet_queue_of(Same()) is not None  # type: ignore[arg-type]


@pytest.mark.real
def test_qos0_messages_have_no_token(client_factory: Callable[..., MqttTransport]) -> None:
    seen: list[AckToken | None] = []
    done = threading.Event()
    sub = client_factory("manager", ack_after_handler=True, state_qos=0)

    def handler(topic: str, payload: bytes) -> None:
        seen.append(sub.defer_ack())
        done.set()

    sub.subscribe(protocol.ALL_STATE, handler)
    client_factory("vehicle", clean_start=True).publish(protocol.state_topic("NTNU"), b"{}", qos=1)
    assert done.wait(5)
    assert seen == [None]
    assert sub.defer_ack() is None  # outside a delivery


def _vector(codename: str, n: int) -> bytes:
    return json.dumps(
        {
            "vehicle": codename,
            "time": f"2026-12-12T10:00:{n:02d}Z",
            "lat": 63.4,
            "lon": 10.4,
            "depth": 5.0,
            "altitude": 0.0,
            "speed": 1.0,
            "heading": 90.0,
            "msg_id": f"held-{n}",
        }
    ).encode()


def _station(transport: Transport, data: Path, *, propagate_store_errors: bool = False) -> Station:
    """A station as these tests run it: an in-memory graph, the graph writer inline, state vectors
    group-committed (200 at most, or a burst's end), vehicles taken unregistered."""
    return Station.open(
        transport,
        data=data,
        graph_url="memory:",
        threaded_writer=False,
        intake_batch=200,
        propagate_store_errors=propagate_store_errors,
        accept_unregistered=True,
    )


@pytest.mark.real
def test_the_manager_acknowledges_a_vector_only_after_the_commit_that_holds_it(
    client_factory: Callable[..., MqttTransport], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # As mtrr serve runs it: state vectors at QoS 1, group-committed (200 at most, or a burst's end).
    transport = client_factory("manager", connect=False, ack_after_handler=True, state_qos=1)
    transport.connect(timeout=5)
    station = _station(transport, tmp_path, propagate_store_errors=True)
    history = station.manager.history
    append = history.append_state_vectors
    commits: list[int] = []

    def down(batch: list[Any], iris: Any) -> int:
        commits.append(len(batch))
        raise StoreError("history unreachable")

    monkeypatch.setattr(history, "append_state_vectors", down)
    vehicle = client_factory("vehicle", clean_start=True, state_qos=1)
    for n in range(3):
        vehicle.publish(protocol.state_topic("NTNU"), _vector("NTNU", n), qos=1)
    _wait_for(lambda: len(station.manager._intake), 3)
    assert commits, "the burst's end did not trigger a commit"
    # Every commit failed: the vectors are held for the next flush, and none was acknowledged.
    assert [v.msg_id for v, _, _ in station.manager._intake] == ["held-0", "held-1", "held-2"]
    assert transport.pubacks.sent == 0 and transport.pubacks.waiting == 3
    monkeypatch.setattr(history, "append_state_vectors", append)
    assert station.manager.flush_intake() == 3
    assert transport.pubacks.sent == 3 and transport.pubacks.waiting == 0
    assert len(history.state_vectors(vehicle="NTNU")) == 3
    station.close()


# --- the intake, stepped in process -------------------------------------------------------------------


class _Token:
    def __init__(self, log: list[str], name: str) -> None:
        self.log, self.name = log, name

    def ack(self) -> None:
        self.log.append(f"ack {self.name}")

    def abandon(self) -> None:
        self.log.append(f"abandon {self.name}")


class _DeferringBus(InProcessBus):
    """An in-process bus whose state vectors carry acknowledgement tokens, as QoS 1 ones do on MQTT."""

    def __init__(self, log: list[str]) -> None:
        super().__init__()
        self.acks = log
        self.waiting = True
        self.current: str | None = None

    def defer_ack(self) -> AckToken | None:
        return None if self.current is None else _Token(self.acks, self.current)

    def more_waiting(self) -> bool:
        return self.waiting


def test_held_vectors_are_acknowledged_after_their_commit_in_arrival_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log: list[str] = []
    bus = _DeferringBus(log)
    station = _station(bus, tmp_path)
    history = station.manager.history
    append = history.append_state_vectors

    def logged(batch: list[Any], iris: Any) -> int:
        log.append(f"commit {len(batch)}")
        return append(batch, iris)

    monkeypatch.setattr(history, "append_state_vectors", logged)
    for n in range(3):
        bus.current = f"held-{n}"
        station.manager.on_state(protocol.state_topic("NTNU"), _vector("NTNU", n))
    assert log == []  # more messages wait behind them: held, not acknowledged
    bus.waiting = False  # the end of the burst: the fourth vector closes the group
    bus.current = "held-3"
    station.manager.on_state(protocol.state_topic("NTNU"), _vector("NTNU", 3))
    assert log == ["commit 4", "ack held-0", "ack held-1", "ack held-2", "ack held-3"]
    station.close()
