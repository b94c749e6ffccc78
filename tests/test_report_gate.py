"""The report gate (mtrr_kg/gate.py): reports of unregistered vehicles refused by default and counted
(issue 14, item 11), one ``limit_exceeded`` per burst per vehicle and a cap across vehicles (item 12)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from mtrr_kg import gate, protocol, vocab
from mtrr_kg.gate import NoticeThrottle, ReportGate
from mtrr_kg.limits import Limits, RateLimiter
from mtrr_kg.manager import MissionManager
from mtrr_kg.model import Notification
from mtrr_kg.plan import read_rdf
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock, state_vector
from mtrr_kg.transport import InProcessBus
from tests.reliability import FLEET


class Tick:
    """A monotonic clock the test moves by hand."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def fleet_text(n: int) -> str:
    lines = [
        "@prefix mtrr: <https://w3id.org/mtrr#> .",
        "@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .",
        "@prefix f: <https://example.org/fleet/> .",
    ]
    for i in range(n):
        lines.append(f'f:V{i} a mtrr:AUV ; mtrr:codename "V{i}" ; mtrr:maxDepth "100"^^xsd:decimal .')
    return "\n".join(lines)


class Rig:
    def __init__(self, tmp_path: Path, *, accept_unregistered: bool = False) -> None:
        self.graph = open_graph_store("memory:")
        self.history = History(f"sqlite:///{tmp_path / 'h.sqlite'}")
        self.bus = InProcessBus()
        self.manager = MissionManager(
            self.graph, self.history, self.bus, clock=FakeClock(), accept_unregistered=accept_unregistered
        )
        self.manager.intake_batch = 500
        self.notes: list[Notification] = []
        self.manager.observe(self.notes.append)
        self.manager.attach()
        self.tick = Tick()

    def limits(self, limits: Limits) -> None:
        """Set limits with a gate on the test's clock."""
        m = self.manager
        m.set_limits(limits)
        m.gate = ReportGate(
            limits, m.codename_iris.__contains__, accept_unregistered=m.accept_unregistered, clock=self.tick
        )

    def send(self, topic: str, payload: bytes) -> None:
        self.bus.publish(topic, payload, qos=1)
        self.bus.pump()

    def kinds(self, kind: str) -> list[Notification]:
        return [n for n in self.notes if n.kind == kind]

    def close(self) -> None:
        self.history.close()
        self.graph.close()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    yield r
    r.close()


def vector(codename: str, n: int) -> bytes:
    time = f"2026-12-12T10:{n // 60 % 60:02d}:{n % 60:02d}Z"
    return json.dumps(
        state_vector(codename, time=time, msg_id=f"sv-{n}", lat=63.4, lon=10.4, altitude=0.0, speed=1.0)
    ).encode()


def event(codename: str, n: int, severity: str = "critical") -> bytes:
    return json.dumps(
        {
            "vehicle": codename,
            "time": "2026-12-12T10:00:00Z",
            "type": "LEAK",
            "severity": severity,
            "description": "forged",
            "msg_id": f"ev-{n}",
        }
    ).encode()


# --- item 11: unregistered vehicles -------------------------------------------------------------------
def test_reports_of_500_invented_vehicles_are_refused_counted_and_notified_once(rig: Rig) -> None:
    rig.manager.load_fleet(read_rdf(FLEET))
    for i in range(500):
        rig.send(protocol.events_topic(f"GHOST{i}"), event(f"GHOST{i}", i))
        rig.send(protocol.state_topic(f"GHOST{i}"), vector(f"GHOST{i}", i))
    rig.manager.flush_intake()
    h = rig.history
    assert (h.count("events"), h.count("state_vectors")) == (0, 0)
    assert rig.kinds("vehicle_event") == [] and rig.kinds("vehicle_available") == []
    refused = rig.kinds("report_unregistered")
    assert len(refused) == 1, "one notification for the burst, not one per message or codename"
    assert refused[0].vehicle is None and refused[0].detail["codenames"] == ["GHOST0"]
    assert rig.manager.gate.unregistered == 1000
    assert rig.manager.gate.rates._buckets == {}, "no rate-limit bucket for an invented codename"
    assert h.count("notifications") == 1 + len(rig.kinds("fleet_loaded"))
    # A registered vehicle is served as before.
    rig.send(protocol.events_topic("NTNU"), event("NTNU", 1))
    assert h.count("events") == 1 and len(rig.kinds("vehicle_event")) == 1


def test_a_removed_vehicle_is_unregistered_again(rig: Rig) -> None:
    rig.manager.load_fleet(read_rdf(FLEET))
    rig.manager.remove_vehicle("MAROB")
    rig.send(protocol.events_topic("MAROB"), event("MAROB", 1))
    assert rig.history.count("events") == 0 and len(rig.kinds("report_unregistered")) == 1


def test_accept_unregistered_announces_each_new_codename_once(tmp_path: Path) -> None:
    r = Rig(tmp_path, accept_unregistered=True)
    try:
        for n in range(3):
            r.send(protocol.events_topic("GHOST"), event("GHOST", n, "info"))
        assert r.history.count("events") == 3
        announced = r.kinds("vehicle_announced")
        assert [n.vehicle for n in announced] == ["GHOST"]
        assert r.manager.codename_iris["GHOST"] == str(vocab.data_iri("vehicle", "GHOST"))
        assert r.kinds("report_unregistered") == []
    finally:
        r.close()


# --- item 12: one limit_exceeded per burst, a cap across vehicles ----------------------------------------
def test_15000_vectors_from_one_vehicle_give_one_limit_exceeded(rig: Rig) -> None:
    rig.manager.load_fleet(read_rdf(FLEET))
    rig.limits(Limits(max_report_rate=500, report_burst=1000))
    for n in range(15_000):
        rig.tick.now += 0.0005  # 2,000 messages/s: four times the rate, tokens trickle back
        rig.send(protocol.state_topic("NTNU"), vector("NTNU", n))
    rig.manager.flush_intake()
    limited = rig.kinds("limit_exceeded")
    assert len(limited) == 1, f"{len(limited)} notifications for one burst"
    assert limited[0].vehicle == "NTNU" and limited[0].detail["limit"] == "max_report_rate"
    stored = rig.history.count("state_vectors")
    assert 1000 + 3000 <= stored <= 1000 + 3800  # the burst, then 500/s over 7.5 s
    # Quiet long enough, and a new burst is a new notification.
    rig.tick.now += gate.QUIET_S + 10
    for n in range(15_000, 17_000):
        rig.send(protocol.state_topic("NTNU"), vector("NTNU", n))
    assert len(rig.kinds("limit_exceeded")) == 2


def test_limit_notifications_are_capped_across_vehicles(rig: Rig) -> None:
    rig.manager.load_fleet(read_rdf(fleet_text(100), name="fleet text"))
    rig.limits(Limits(max_report_rate=1, report_burst=1))
    for i in range(100):
        for n in range(3):
            rig.send(protocol.state_topic(f"V{i}"), vector(f"V{i}", n))
    limited = rig.kinds("limit_exceeded")
    assert len(limited) == gate.NOTICE_BURST, "a cap across vehicles, not one per vehicle"
    rig.manager.flush_intake()
    assert rig.history.count("state_vectors") == 100  # each vehicle's one token
    # Later, a notification that passes says how many were held back.
    rig.tick.now += 60.0
    rig.send(protocol.state_topic("V0"), vector("V0", 100))
    rig.send(protocol.state_topic("V0"), vector("V0", 101))
    last = rig.kinds("limit_exceeded")[-1]
    assert last.vehicle == "V0" and last.detail["suppressed"] == 100 - gate.NOTICE_BURST


def test_the_throttle_keeps_its_memory_bounded() -> None:
    tick = Tick()
    throttle = NoticeThrottle(tick)
    for i in range(gate.MAX_TRACKED + 500):
        throttle.refused(("x", str(i)))
    assert len(throttle._bursts) <= gate.MAX_TRACKED
    limiter = RateLimiter(1.0, 2, clock=tick)
    for i in range(20_000):
        limiter.allow(f"v{i}")
    tick.now += 10
    limiter.allow("last")
    assert len(limiter._buckets) <= 10_001


def test_a_vehicle_over_its_rate_on_every_topic_is_one_burst(rig: Rig) -> None:
    rig.manager.load_fleet(read_rdf(FLEET))
    rig.limits(Limits(max_report_rate=1, report_burst=1))
    for n in range(30):
        rig.send(protocol.state_topic("NTNU"), vector("NTNU", n))
        rig.send(protocol.events_topic("NTNU"), event("NTNU", n, "info"))
    assert len(rig.kinds("limit_exceeded")) == 1
