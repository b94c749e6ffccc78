"""The graph is the same whether or not the manager crashed (issue 14, item 3): a replayed journal
entry names its vehicle as the live write did — by the IRI journaled with the report, and for older
entries (journaled without one) by the fleet IRI, the registry being loaded before the replay."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

from mtrr_kg import protocol, vocab
from mtrr_kg.model import StateVector
from mtrr_kg.plan import read_rdf
from mtrr_kg.station import Station
from mtrr_kg.store.history import History
from mtrr_kg.testing import state_vector
from mtrr_kg.transport import InProcessBus
from tests.reliability import FLEET

NTNU = "https://example.org/trondheim/fleet/NTNU"
REPORTED_BY = f"""SELECT ?report ?vehicle WHERE {{
  GRAPH ?g {{ ?report <{vocab.MTRR_NS}reportedBy> ?vehicle }}
}}"""


def _vector(n: int) -> bytes:
    payload = state_vector(
        "NTNU",
        time=f"2026-12-12T10:00:{n:02d}Z",
        msg_id=f"sv-{n}",
        lat=63.4,
        lon=10.4,
        altitude=0.0,
        speed=1.0,
    )
    return json.dumps(payload).encode()


def _event() -> bytes:
    return json.dumps(
        {
            "vehicle": "NTNU",
            "time": "2026-12-12T10:01:00Z",
            "type": "LEAK",
            "severity": "warning",
            "description": "water",
            "msg_id": "ev-1",
        }
    ).encode()


def _open(folder: Path) -> Station:
    return Station.open(InProcessBus(), data=folder, threaded_writer=False)


def _reported_by(station: Station) -> list[tuple[str, str]]:
    station.writer.flush()
    return sorted((str(r["report"]), str(r["vehicle"])) for r in station.graph.select(REPORTED_BY))


def _run(folder: Path, *, crash: bool) -> list[tuple[str, str]]:
    station = _open(folder)
    station.manager.load_fleet(read_rdf(FLEET))
    bus = station.transport
    assert isinstance(bus, InProcessBus)
    for n in range(5):
        bus.publish(protocol.state_topic("NTNU"), _vector(n), qos=0)
    bus.publish(protocol.events_topic("NTNU"), _event(), qos=1)
    bus.pump()
    station.manager.flush_intake()
    if crash:
        # kill -9 before the writer wrote anything: the history has the reports, the graph does not.
        station.history.close()
        station.graph.close()
    else:
        station.close()
    again = _open(folder)
    try:
        return _reported_by(again)
    finally:
        again.close()


def test_the_graph_names_vehicles_the_same_with_and_without_a_crash(tmp_path: Path) -> None:
    clean = _run(tmp_path / "clean", crash=False)
    crashed = _run(tmp_path / "crash", crash=True)
    assert crashed == clean
    assert len(clean) == 6 and {v for _, v in clean} == {NTNU}, "one mtrr:reportedBy each, the fleet IRI"


def test_older_entries_journaled_without_an_iri_are_replayed_with_the_fleet_iri(tmp_path: Path) -> None:
    station = _open(tmp_path)
    station.manager.load_fleet(read_rdf(FLEET))
    station.close()
    # Entries as an older version journaled them (no vehicle IRI), not yet in the graph (a crash).
    with History(f"sqlite:///{tmp_path / 'history.sqlite'}") as h:
        t = datetime(2026, 12, 12, 10, tzinfo=UTC)
        vectors = [
            (StateVector("NTNU", t, 63.4, 10.4, 5.0, 0.0, 1.0, 90.0, f"old-{n}"), None) for n in range(3)
        ]
        assert h.append_state_vectors(vectors) == 3
        payloads = [e.payload for e in h.journal_after(0, 100) if e.kind == "sv"]
        assert payloads and all(p[12] is None for p in payloads)
    again = _open(tmp_path)  # the replay ran before the registry was loaded, and minted …/id/vehicle/NTNU
    try:
        rows = _reported_by(again)
    finally:
        again.close()
    assert len(rows) == 3 and {v for _, v in rows} == {NTNU}


def test_reports_journal_the_vehicle_iri(tmp_path: Path) -> None:
    station = _open(tmp_path)
    try:
        station.manager.load_fleet(read_rdf(FLEET))
        bus = station.transport
        assert isinstance(bus, InProcessBus)
        bus.publish(protocol.state_topic("NTNU"), _vector(1), qos=0)
        bus.publish(protocol.events_topic("NTNU"), _event(), qos=1)
        bus.pump()
        station.manager.flush_intake()
        entries = {e.kind: e.payload for e in station.history.journal_after(0, 100)}
        assert entries["sv"][12] == NTNU and entries["event"][6] == NTNU
    finally:
        station.close()
