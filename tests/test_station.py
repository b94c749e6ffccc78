"""The station assembles the manager with its stores, writer, limits and sinks before anything
subscribes: what a resumed session delivers during the open is judged as it will be later."""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from mtrr_kg import protocol
from mtrr_kg.clock import FutureStamps
from mtrr_kg.errors import StoreError
from mtrr_kg.limits import Limits
from mtrr_kg.station import Station
from mtrr_kg.transport import InProcessBus
from mtrr_kg.transport.base import Handler, Subscription, topic_matches


class SessionBus(InProcessBus):
    """An in-process bus that, like a resumed MQTT persistent session, hands each new subscription
    the messages the broker queued for it while the station was down, at once (as paho does right
    after the SUBACK, on its network thread, before ``Station.open`` has returned)."""

    def __init__(self, backlog: list[tuple[str, bytes]]) -> None:
        super().__init__()
        self.backlog = list(backlog)

    def subscribe(self, pattern: str, handler: Handler, qos: int = 1) -> Subscription:
        sub = super().subscribe(pattern, handler, qos)
        queued = [m for m in self.backlog if topic_matches(pattern, m[0])]
        for topic, payload in queued:
            self.backlog.remove((topic, payload))
            handler(topic, payload)
        return sub


def vector(codename: str, msg_id: str, at: datetime, pad: int = 0) -> bytes:
    body = {
        "vehicle": codename,
        "time": protocol.format_time(at),
        "lat": 63.44,
        "lon": 10.35,
        "depth": 5.0,
        "altitude": 20.0,
        "speed": 1.5,
        "heading": 90.0,
        "msg_id": msg_id,
    }
    return json.dumps(body).encode() + b" " * pad  # trailing blanks: valid JSON, just bigger


def test_a_resumed_sessions_backlog_is_judged_by_the_limits_the_station_opens_with(tmp_path: Path) -> None:
    now = datetime.now(UTC)
    topic = protocol.state_topic("NTNU")
    backlog = [
        (topic, vector("NTNU", "big", now, pad=600)),  # over a 500-byte limit, well under the default
        (topic, vector("NTNU", "ahead", now + timedelta(minutes=5))),  # within a 1-hour tolerance only
    ]
    station = Station.open(
        SessionBus(backlog),
        data=tmp_path,
        threaded_writer=False,
        accept_unregistered=True,
        limits=Limits(max_message_bytes=500),
        future_stamps=FutureStamps(3600.0),
    )
    try:
        kinds = [n.kind for n in station.history.notifications()]
        stored = {v.msg_id for v in station.history.state_vectors()}
        assert "limit_exceeded" in kinds, "the oversized vector is refused by the station's limit"
        assert "clock_skew" not in kinds, "the station's clock tolerance holds from the first report"
        assert stored == {"ahead"}
        assert station.manager.limits.max_message_bytes == 500
    finally:
        station.close()


def test_closing_during_a_graph_outage_still_closes_the_stores(tmp_path: Path, monkeypatch: Any) -> None:
    # The last flush fails while the graph store is out; the history (the journal the next start
    # replays) and the graph must still be closed, or the next start finds them locked.
    station = Station.open(InProcessBus(), data=tmp_path, threaded_writer=False, accept_unregistered=True)
    closed: list[str] = []

    def outage() -> None:
        raise StoreError("graph store unreachable")

    monkeypatch.setattr(station.manager, "close", outage)
    real_history_close, real_graph_close = station.history.close, station.graph.close

    def close_history() -> None:
        closed.append("history")
        real_history_close()

    def close_graph() -> None:
        closed.append("graph")
        real_graph_close()

    monkeypatch.setattr(station.history, "close", close_history)
    monkeypatch.setattr(station.graph, "close", close_graph)
    station.close()
    assert closed == ["history", "graph"]
    reopened = Station.open(InProcessBus(), data=tmp_path, threaded_writer=False, accept_unregistered=True)
    reopened.close()
