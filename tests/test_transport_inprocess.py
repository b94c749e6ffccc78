from __future__ import annotations

import json

from mtrr_kg.transport import InProcessBus, topic_matches


def test_topic_matching_follows_mqtt_rules() -> None:
    assert topic_matches("mtrr/vehicles/+/state", "mtrr/vehicles/NTNU/state")
    assert not topic_matches("mtrr/vehicles/+/state", "mtrr/vehicles/NTNU/tasks")
    assert topic_matches("mtrr/#", "mtrr/vehicles/NTNU/state")
    assert not topic_matches("mtrr/vehicles/+", "mtrr/vehicles/NTNU/state")
    assert topic_matches("a/b", "a/b")
    assert not topic_matches("a/b/c", "a/b")


def test_publish_is_deferred_until_pump_and_reentrant_publishes_are_delivered() -> None:
    bus = InProcessBus()
    seen: list[tuple[str, dict[str, object]]] = []

    def echo(topic: str, data: bytes) -> None:
        seen.append((topic, json.loads(data)))
        if topic == "ping":
            bus.publish("pong", {"n": 2})

    bus.subscribe("ping", echo)
    bus.subscribe("pong", echo)
    bus.publish("ping", {"n": 1})
    assert seen == []
    assert bus.pump() == 2
    assert seen == [("ping", {"n": 1}), ("pong", {"n": 2})]


def test_unsubscribe_stops_delivery() -> None:
    bus = InProcessBus()
    got: list[str] = []
    sub = bus.subscribe("x/+", lambda t, d: got.append(t))
    bus.publish("x/1", b"{}")
    bus.pump()
    bus.unsubscribe(sub)
    bus.publish("x/2", b"{}")
    bus.pump()
    assert got == ["x/1"]
