"""The writer's fast N-Quads path from a journaled state vector agrees with the record's path."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
from rdflib import URIRef

from mtrr_kg import vocab
from mtrr_kg.model import StateVector
from mtrr_kg.store import rdfmap
from mtrr_kg.store.history import History, journal
from mtrr_kg.store.memory import MemoryStore
from mtrr_kg.store.writer import GraphWriter

_FLOAT = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
_OPT = st.none() | _FLOAT
_TIME = st.datetimes(min_value=datetime(1990, 1, 1), max_value=datetime(2100, 1, 1), timezones=st.just(UTC))


@st.composite
def vectors(draw: st.DrawFn) -> StateVector:
    time = draw(_TIME)
    if draw(st.booleans()):
        time = time.replace(microsecond=0)  # isoformat then omits the fraction
    return StateVector(
        vehicle=draw(st.sampled_from(["auv1", "usv-2", "a b", "ü"])),
        time=time,
        lat=draw(_FLOAT),
        lon=draw(_FLOAT),
        depth=draw(_FLOAT),
        altitude=draw(_FLOAT),
        speed=draw(_FLOAT),
        heading=draw(_FLOAT),
        msg_id=draw(st.sampled_from(["m1", "x/y", 'q"uote', "sp ace", "ok-1.2_~"])),
        battery=draw(_OPT),
        salinity=draw(_OPT),
        temperature=draw(_OPT),
    )


@settings(max_examples=300, deadline=None)
@given(vectors(), st.sampled_from([None, "https://example.org/mission/m1"]))
def test_the_journaled_path_writes_what_the_record_path_writes(v: StateVector, mission: str | None) -> None:
    graph = rdfmap.mission_graph_of("m1" if mission else None)
    vehicle = "https://example.org/vehicle/" + v.vehicle.replace(" ", "_")
    payload = journal.loads(journal.dumps(journal.sv_payload(v, vehicle)))
    fast = rdfmap.journaled_state_vector_nquads(payload, vehicle, mission, graph)
    assert fast is not None
    text, node, literal, key = fast
    assert text == rdfmap.state_vector_nquads(journal.sv_record(payload), vehicle, mission, graph)
    assert node == f"<{rdfmap.report_node('sv', v.vehicle, v.msg_id)}>"
    assert literal == rdfmap.date_time(v.time)
    assert key == rdfmap.utc_key(v.time)


@given(_TIME, _TIME)
def test_utc_keys_sort_as_the_times_do(a: datetime, b: datetime) -> None:
    a0 = a.replace(microsecond=0)
    for x, y in ((a, b), (a0, b), (a, a0)):
        assert (rdfmap.utc_key(x) < rdfmap.utc_key(y)) == (x < y)


def test_a_time_not_written_in_utc_takes_the_record_path() -> None:
    t = datetime(2026, 12, 24, 10, 0, tzinfo=timezone(timedelta(hours=2)))
    v = StateVector("auv1", t, 1.0, 2.0, 3.0, 0.0, 1.0, 90.0, "m1")
    payload = journal.sv_payload(v, "https://example.org/vehicle/auv1")
    graph = URIRef(vocab.GRAPH["observations"])
    assert (
        rdfmap.journaled_state_vector_nquads(payload, "https://example.org/vehicle/auv1", None, graph) is None
    )


def test_the_pointer_moves_to_the_latest_vector_whatever_the_offset_and_fraction(tmp_path: Path) -> None:
    # Three vectors of one vehicle in one batch: a whole second, half a second later, and an earlier
    # one written with a +02:00 offset (the record's path): the pointer goes to the half second.
    history = History(f"sqlite:///{tmp_path}/h.sqlite")
    base = datetime(2026, 12, 24, 8, 0, 0, tzinfo=UTC)
    items = [
        (StateVector("auv1", base, 1.0, 2.0, 3.0, 0.0, 1.0, 90.0, "whole"), None),
        (StateVector("auv1", base + timedelta(seconds=0.5), 1.0, 2.0, 3.0, 0.0, 1.0, 90.0, "half"), None),
        (
            StateVector(
                "auv1", (base - timedelta(seconds=1)).astimezone(timezone(timedelta(hours=2))),
                1.0, 2.0, 3.0, 0.0, 1.0, 90.0, "earlier",
            ),
            None,
        ),
    ]  # fmt: skip
    history.append_state_vectors(items)
    graph = MemoryStore()
    GraphWriter(history, graph, replay=False).flush()
    rows = graph.select("SELECT ?sv WHERE { GRAPH ?g { ?v <https://w3id.org/mtrr#currentState> ?sv } }")
    assert [str(r["sv"]) for r in rows] == [rdfmap.report_node("sv", "auv1", "half")]
    history.close()
