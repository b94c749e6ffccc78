"""The endpoint under load: how it keeps out of the manager's way (issue 16, item 6).

The speed itself is measured by ``benchmarks/bench_endpoint.py``; these tests check the mechanisms:
answers written by the engine (not fetched row by row), lossless in every format; the worker threads
at a lower CPU priority; the GIL switch interval while a server runs.
"""

from __future__ import annotations

import json
import os
import sys
import threading
from types import SimpleNamespace
from typing import Any

import pyoxigraph as ox
import pytest

from mtrr_kg.web.server import SWITCH_INTERVAL, WebContext, WebServer, WebSettings, create_app
from mtrr_kg.web.sparql import Endpoint
from mtrr_kg.web.sparql_protocol import Answer, EndpointLimits, ProtocolError, evaluate, serialize

XSD = "http://www.w3.org/2001/XMLSchema#"
EX = "http://example.org/"


def _store() -> ox.Store:
    store = ox.Store()
    objects: list[Any] = [
        ox.Literal("1.5", datatype=ox.NamedNode(XSD + "double")),
        ox.Literal("7", datatype=ox.NamedNode(XSD + "integer")),
        ox.Literal('tab\there, newline\nthere, "quoted" \\ back'),
        ox.Literal("hei", language="nb"),
        ox.Literal("2026-03-01T12:00:00Z", datatype=ox.NamedNode(XSD + "dateTime")),
        ox.Literal("x", datatype=ox.NamedNode(EX + "custom")),
        ox.BlankNode("b1"),
        ox.NamedNode(EX + "o"),
        ox.Triple(ox.NamedNode(EX + "s"), ox.NamedNode(EX + "p"), ox.NamedNode(EX + "o")),
    ]
    for i, obj in enumerate(objects):
        store.add(ox.Quad(ox.NamedNode(EX + "s"), ox.NamedNode(f"{EX}p{i}"), obj))
    return store


QUERY = "SELECT ?p ?o ?unbound WHERE { ?s ?p ?o } ORDER BY ?p"


def _rows_answer(store: ox.Store) -> Answer:
    """The answer as the endpoint built it before: rows fetched one by one (the generic path)."""
    result = store.query(QUERY)
    assert isinstance(result, ox.QuerySolutions)
    names = [v.value for v in result.variables]
    return Answer("SELECT", names, [tuple(s[i] for i in range(len(names))) for s in result])


@pytest.mark.parametrize(
    "media",
    [
        "application/sparql-results+json",
        "application/sparql-results+xml",
        "text/csv",
        "text/tab-separated-values",
    ],
)
def test_engine_written_answers_equal_the_row_by_row_ones(media: str) -> None:
    store = _store()
    graph = SimpleNamespace(store=store, embedded=True, url="memory")
    answer = evaluate(graph, QUERY, EndpointLimits())  # type: ignore[arg-type]
    assert answer.tsv is not None and not answer.rows  # written by the engine
    assert answer.variables == ["p", "o", "unbound"]
    ours, theirs = serialize(answer, media), serialize(_rows_answer(store), media)
    if media.endswith("json"):
        assert json.loads(ours) == json.loads(theirs)
        assert len(json.loads(ours)["results"]["bindings"]) == 9
    else:  # both written by Oxigraph's serializers, rows in the query's order
        assert ours == theirs and ours.count(b"hei") == 1


def test_the_row_cap_stops_the_engine_mid_answer() -> None:
    store = ox.Store()
    store.extend(
        ox.Quad(ox.NamedNode(f"{EX}s{i}"), ox.NamedNode(EX + "p"), ox.Literal(i)) for i in range(20_000)
    )
    graph = SimpleNamespace(store=store, embedded=True, url="memory")
    with pytest.raises(ProtocolError) as refused:
        evaluate(graph, "SELECT * WHERE { ?s ?p ?o }", EndpointLimits(max_rows=19_999))  # type: ignore[arg-type]
    assert refused.value.status == 400 and "more than 19999 rows" in refused.value.message
    exact = evaluate(graph, "SELECT * WHERE { ?s ?p ?o }", EndpointLimits(max_rows=20_000))  # type: ignore[arg-type]
    assert exact.tsv is not None and exact.tsv.count(b"\n") == 20_001  # the header and every row


@pytest.mark.skipif(sys.platform != "linux", reason="per-thread priorities are Linux's")
def test_queries_run_below_the_managers_priority() -> None:
    ctx = WebContext(SimpleNamespace(graph=SimpleNamespace()), WebSettings())  # type: ignore[arg-type]
    endpoint = Endpoint(ctx)
    try:
        worker = endpoint.executor.submit(
            lambda: os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
        ).result(timeout=10)
    finally:
        endpoint.executor.shutdown()
    own = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    assert worker > own or own == 19


def test_the_switch_interval_is_short_while_serving_and_restored_after() -> None:
    before = sys.getswitchinterval()
    server = WebServer(create_app(WebContext(SimpleNamespace(), WebSettings()), modules=()), "127.0.0.1", 0)  # type: ignore[arg-type]
    server.start()
    try:
        assert sys.getswitchinterval() == pytest.approx(min(before, SWITCH_INTERVAL))
    finally:
        server.stop()
    assert sys.getswitchinterval() == pytest.approx(before)
