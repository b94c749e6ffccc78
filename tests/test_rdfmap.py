"""Records → N-Quads: the term serializer is strict, and what it writes parses back to the same values."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta, timezone

import pyoxigraph as ox
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rdflib import Dataset, Literal, URIRef

from mtrr_kg import vocab
from mtrr_kg.model import EventReport, StateVector, Task, TaskStatus, TaskStatusReport
from mtrr_kg.store import rdfmap

T0 = datetime(2026, 5, 4, 10, 37, 15, 123456, tzinfo=UTC)
G = vocab.mission_graph("m 1")


def parse(nquads: str) -> list[ox.Quad]:
    return list(ox.parse(nquads.encode(), format=ox.RdfFormat.N_QUADS))


@pytest.mark.parametrize(
    "bad",
    [
        "",
        "no-scheme",
        "http://a b",
        "http://a>b",
        'http://a"b',
        "http://a{b}",
        "http://a\\b",
        "http://a\nb",
        "1x:y",
    ],
)
def test_non_iris_are_refused(bad: str) -> None:
    assert not rdfmap.is_iri(bad)
    with pytest.raises(ValueError, match="not an absolute IRI"):
        rdfmap.iri(bad)


def test_iris_are_passed_through() -> None:
    assert rdfmap.iri("urn:x:1") == "<urn:x:1>"
    assert rdfmap.iri("https://example.org/é?a=1#f") == "<https://example.org/é?a=1#f>"


@given(st.text())
def test_any_string_literal_parses_back_to_itself(text: str) -> None:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return  # lone surrogates cannot be stored anywhere; the history refuses them first
    line = f"<urn:s> <urn:p> {rdfmap.string(text)} <urn:g> .\n"
    [quad] = parse(line)
    assert isinstance(quad.object, ox.Literal) and quad.object.value == text


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_doubles_round_trip_exactly(x: float) -> None:
    [quad] = parse(f"<urn:s> <urn:p> {rdfmap.double(x)} <urn:g> .\n")
    back = Literal(quad.object.value, datatype=vocab.XSD.double).toPython()  # type: ignore[union-attr]
    assert (math.isnan(back) and math.isnan(x)) or back == x


def test_date_times_are_utc_with_microseconds_and_naive_ones_are_refused() -> None:
    local = T0.astimezone(timezone(timedelta(hours=-3)))
    assert rdfmap.date_time(local) == f'"2026-05-04T10:37:15.123456Z"^^<{vocab.XSD}dateTime>'
    with pytest.raises(ValueError, match="timezone-aware"):
        rdfmap.date_time(datetime(2026, 1, 1))


def test_a_ten_minute_window_touches_at_most_two_buckets() -> None:
    assert rdfmap.track_bucket("AUV 1", T0) == vocab.data_iri("track", "AUV 1", "2026-05-04T10:30")
    start = T0
    assert rdfmap.track_buckets("A", start, start + timedelta(minutes=10)) == [
        rdfmap.track_bucket("A", start),
        rdfmap.track_bucket("A", start + timedelta(minutes=10)),
    ]
    aligned = datetime(2026, 5, 4, 10, 40, tzinfo=UTC)
    assert len(rdfmap.track_buckets("A", aligned, aligned + timedelta(minutes=9, seconds=59))) == 1


def test_a_state_vector_is_fifteen_triples_at_most_in_its_graph() -> None:
    v = StateVector("AUV1", T0, 59.5, 10.25, 12.0, 3.0, 1.5, 90.0, 'm"1', 80.0, 35.0, 4.0)
    text = rdfmap.state_vector_nquads(v, "https://example.org/auv1", "https://example.org/m1", G)
    quads = parse(text)
    assert len(quads) == 15
    assert {q.graph_name.value for q in quads} == {str(G)}  # type: ignore[union-attr]
    assert {q.subject.value for q in quads} == {str(vocab.data_iri("sv", "AUV1", 'm"1'))}  # type: ignore[union-attr]
    bare = StateVector("AUV1", T0, 59.5, 10.25, 12.0, 3.0, 1.5, 90.0, "m2")
    assert len(parse(rdfmap.state_vector_nquads(bare, "urn:v", None, rdfmap.OBSERVATIONS_GRAPH))) == 11


def test_reports_and_dispatches_parse_with_rdflib_too() -> None:
    status = TaskStatusReport("AUV1", "m1", "urn:a1", TaskStatus.FAILED, T0, "s1", progress=12.5)
    event = EventReport("AUV1", T0, "LEAK", "critical", 'line1\n"line2"\t\\', "e1")
    text = (
        rdfmap.status_nquads(status, "urn:auv1", "urn:m1", G)
        + rdfmap.event_nquads(event, "urn:auv1", None, G)
        + rdfmap.dispatch_nquads(
            URIRef("urn:d1"), Task("m1", "urn:a1", "HOVER", "high", 3), "urn:auv1", "urn:m1", T0, G
        )
    )
    g = Dataset(default_union=True)
    g.parse(data=text, format="nquads")
    assert len(list(g.quads((None, None, None, None)))) == 8 + 7 + 7
    desc = g.value(vocab.data_iri("event", "AUV1", "e1"), vocab.description)
    assert str(desc) == 'line1\n"line2"\t\\'
    assert g.value(vocab.data_iri("status", "AUV1", "s1"), vocab.status) == vocab.FAILED
    with pytest.raises(ValueError):
        rdfmap.status_nquads(
            TaskStatusReport("AUV1", "m1", "not an iri", TaskStatus.FAILED, T0, "s2"), "urn:v", "urn:m", G
        )


def test_terms_for_values_blocks() -> None:
    assert rdfmap.term(URIRef("urn:x")) == "<urn:x>"
    assert rdfmap.term(Literal('a"b', lang="en")) == '"a\\"b"@en'
    assert rdfmap.term(Literal(3)) == f'"3"^^<{vocab.XSD}integer>'
    with pytest.raises(ValueError):
        rdfmap.term(URIRef("bad iri"))
    block = rdfmap.values_block(("a", "b"), [("<urn:1>", '"x"'), ("<urn:2>", '"y"')])
    assert block == 'VALUES (?a ?b) {\n(<urn:1> "x")\n(<urn:2> "y")\n}'
