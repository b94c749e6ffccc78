"""benchmarks/bench_broker.py on tiny inputs (no timing asserted): every consumer takes every vector."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conftest import unavailable
from tests.mosquitto import mosquitto_binary
from tests.servers import find_oxigraph


@pytest.mark.real
def test_broker_benchmark_stores_every_vector_and_reports(tmp_path: Path) -> None:
    if mosquitto_binary() is None or find_oxigraph() is None:
        unavailable("mosquitto or the oxigraph server is not installed")
    from benchmarks.bench_broker import main

    out = main(["--vectors", "300", "--seed-vectors", "40", "--fleets", "10", "--out", str(tmp_path)])
    runs = {(r["kind"], r["qos"]): r for r in out["results"]}
    assert set(runs) == {(k, q) for k in ("bare", "ours", "seed") for q in (0, 1)}
    for r in runs.values():
        assert r["received"] == r["offered"], r  # nothing lost on a quiet loopback, QoS 0 included
        assert r["per_s"] > 0 and r["publisher"]["sent"] == r["offered"]
    saved = json.loads((tmp_path / "broker.json").read_text())
    assert len(saved["results"]) == 6
    table = (tmp_path / "broker.md").read_text()
    assert "| 10 | 1 |" in table and "graph lag s" in table
