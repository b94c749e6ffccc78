"""benchmarks/bench_broker.py on tiny inputs (no timing asserted): every consumer takes every vector."""

from __future__ import annotations

import json
import time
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


def test_a_subscriber_waits_longer_for_the_first_message_than_between_messages() -> None:
    from benchmarks.bench_broker import _wait_count

    # The publisher makes its vectors after the subscriber is ready: nothing for longer than the
    # idle time between messages is not the end of the run (it was counted as 0 received).
    start = time.monotonic()
    seen: list[int] = []

    def late() -> int:
        seen.append(0 if time.monotonic() - start < 0.4 else 5)
        return seen[-1]

    _wait_count(late, 5, idle=0.1, first=30.0)
    assert seen[-1] == 5, "gave up before the first message"
    start = time.monotonic()
    _wait_count(lambda: 1, 5, idle=0.1, first=30.0)  # started, then silent: over after ``idle``
    assert time.monotonic() - start < 30.0, "waited for a first message that had come"
