"""Smoke tests of the benchmarks on tiny inputs (no timing is asserted: the machine may be shared)."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks import __main__ as bench_main
from benchmarks import replay, scale
from benchmarks.bench_manager import Rig
from benchmarks.plans import allocate, build_plan
from mtrr_kg import vocab
from mtrr_kg.plan import read_rdf
from mtrr_kg.validation import validate_plan
from tests.conftest import EXAMPLES

# Each takes seconds (whole-program runs, child processes, large inputs): not in `make check`.
pytestmark = pytest.mark.long


@pytest.mark.parametrize(
    ("high", "low", "vehicles", "dispatched"),
    [
        (9, 14, ["NTNU", "PORTO2", "MAROB"], {"NTNU": 3, "PORTO2": 14, "MAROB": 3}),
        (12, 0, ["NTNU", "PORTO1", "PORTO2", "MAROB"], {"NTNU": 6, "PORTO1": 0, "PORTO2": 0, "MAROB": 6}),
        (3, 16, ["MAROB"], {"MAROB": 3}),
    ],
)
def test_plan_shape_has_the_tables_counts_and_conforms(
    high: int, low: int, vehicles: list[str], dispatched: dict[str, int]
) -> None:
    assert allocate(high, low, vehicles).dispatched() == dispatched
    plan, _ = build_plan("shape", high, low, vehicles)
    assert len(set(plan.subjects(None, vocab.HighLevelAction))) == high
    assert len(set(plan.subjects(None, vocab.LowLevelAction))) == low
    report = validate_plan(plan, read_rdf(EXAMPLES / "fleet.ttl"))
    assert report.conforms, report.text()


def test_every_table3_mission_dispatches_what_table5_needs() -> None:
    for row in replay.load_missions():
        d = allocate(row.high, row.low, row.vehicles).dispatched()
        first = sum(1 for n in d.values() if n)
        assert first + row.n_next <= sum(d.values()), row


def test_replay_of_one_mission_and_its_report(tmp_path: Path) -> None:
    rows = [replay.scaled(r, 0.05) for r in replay.load_missions() if r.mission in (8, 27)]
    run = replay.replay("memory:", tmp_path, rows, "memory")
    m8, m27 = run.missions
    assert m8.next_sent == rows[0].n_next
    assert m8.n_task == rows[0].n_status and m8.n_env == rows[0].n_sv
    assert set(m8.start) >= {"validate", "store_plan", "publish_first"}
    assert m27.n_task == 0 and m27.start
    text = replay.report([run], None, rows, tmp_path, quick=True, plots=False)
    assert "Spearman" in text and "18.50 %" in text


def test_scale_intake_and_large_start(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    run = scale.intake(5, 1.0, tmp_path / "a")
    assert run.committed == 5 and len(run.latencies_ms) == 5 and run.samples
    start = scale.start_large(40, tmp_path / "b")
    assert start.actions == 40 and "validate" in start.laps


def test_manager_rig_hands_over_every_task(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    try:
        mid, _, _ = rig.start()
        handovers = rig.run_out(mid)
        # 62 actions: 3 + 25 + 25 + 3 tasks dispatched, each vehicle's first one at the start.
        assert len(handovers) == 3 + 25 + 25 + 3 - 4
    finally:
        rig.close()


def test_runner_lists_and_refuses_unknown_names(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench_main.main(["--list"]) == 0
    assert "replay" in capsys.readouterr().out.split()
    with pytest.raises(SystemExit):
        bench_main.main(["no-such-benchmark"])


def test_console_benchmark_cpu_part_and_report() -> None:
    import argparse

    from benchmarks import bench_console

    cpu = bench_console.feed_cost(400, 100)
    assert cpu["hook_us"] > 0 and cpu["stream_us_per_client"] > 0
    out = {
        "latency": [
            {"vehicles": 4, "samples": 8, "on_map": 4, "p50_ms": 40.0, "p95_ms": 60.0, "max_ms": 70.0,
             "stream_p50_ms": 30.0, "stream_p95_ms": 50.0, "intake_p50_ms": 20.0, "intake_p95_ms": 45.0},
        ],
        "intake": {"runs": {"0 clients": [1000.0], "5 clients": [950.0]}, "median_0": 1000.0,
                   "median_5": 950.0, "slowdown": 0.05},
        "cpu": cpu,
    }  # fmt: skip
    text = bench_console._report(out, argparse.Namespace(flood=100, rounds=1))
    assert "| 4 | 8 | 4 | 40 | 60 | 70 | 30 / 50 | 20 / 45 |" in text and "+5.0 %" in text


def test_endpoint_benchmark_runs_and_reports(tmp_path: Path) -> None:
    from benchmarks import bench_endpoint

    out = tmp_path / "endpoint.md"
    bench_endpoint.main(
        ["--vectors", "2000", "--runs", "3", "--burst", "1000", "--analysts", "2", "--out", str(out)]
    )
    text = out.read_text()
    assert "analyst/where-is-everyone" in text and "analyst/vehicle-track-10min" in text
    assert "| 2 analysts, with admission control |" in text and "vs alone" in text
    assert "analysts' share" in text and "history's rate" in text and "writer's stop" in text
    assert "During the 3 bursts with admission control:" in text
    assert "bench_endpoint" in bench_main.modules()


def test_bench_inference_runs_full_and_incremental_rules_on_the_same_store(tmp_path: Path) -> None:
    from benchmarks import bench_inference

    r = bench_inference.run(4, 40, "memory", tmp_path)
    assert r["vehicles"] == 4 and r["evaluations"] == 1
    for key in ("full_eval_ms", "fast_eval_ms", "full_sparse_ms", "fast_sparse_ms", "full_rate", "fast_rate"):
        assert float(r[key]) > 0  # type: ignore[arg-type]


def test_bench_start_runs_a_start_in_a_tree_of_its_own() -> None:
    from benchmarks import bench_start

    result = bench_start.one(bench_start.ROOT, 12)
    laps = result["laps"]
    assert isinstance(laps, dict) and {"validate", "store_plan", "parse_vehicles"} <= laps.keys()
    assert float(result["ms"]) > 0  # type: ignore[arg-type]


def test_soak_latency_is_the_first_poll_that_holds_the_probe() -> None:
    from benchmarks.bench_soak import latencies, verdicts

    polls = [(10.000, 0), (10.010, 40), (10.020, 100), (10.030, 150)]
    # probe 50 sent at 10.005: first held at 10.020; probe 150 sent at 10.021: at 10.030; 200 never.
    assert latencies(polls, [(150, 10.021), (50, 10.005), (200, 10.025)]) == pytest.approx([15.0, 9.0])
    flat = [{"t": float(t), "backlog": 10.0, "rss_mib": 100.0 + t % 2, "stored": 0.0} for t in range(10)]
    ok = verdicts(flat, [5.0] * 99 + [120.0], n=100)
    assert ok["rss_flat"] and not ok["backlog_grows"] and ok["p99_ms"] == 120.0
    growing = [{**s, "backlog": 1000.0 * s["t"], "rss_mib": 100.0 * (1 + s["t"])} for s in flat]
    bad = verdicts(growing, [5.0], n=100)
    assert bad["backlog_grows"] and not bad["rss_flat"]


@pytest.mark.real
def test_soak_runs_through_a_real_serve_and_broker(tmp_path: Path) -> None:
    from benchmarks import bench_soak

    result = bench_soak.main(
        ["--vehicles", "5", "--seconds", "3", "--sample", "1", "--probe-every", "2", "--out", str(tmp_path)]
    )
    summary = result["summary"]
    assert summary["sent"] == 15 and summary["stored"] == 15
    assert summary["probes"] >= 5
    assert (tmp_path / "soak.png").stat().st_size > 10_000
    assert "| report latency p99 | ≤ 100 ms |" in (tmp_path / "soak.md").read_text()


@pytest.mark.real
@pytest.mark.slow
def test_bench_handover_times_every_hand_over_of_a_mission_through_mosquitto(tmp_path: Path) -> None:
    from benchmarks import bench_handover
    from tests.mosquitto import mosquitto_binary

    if mosquitto_binary() is None:
        pytest.skip("mosquitto is not installed")
    out = tmp_path / "handover.md"
    bench_handover.main(["--quick", "--gap-ms", "1", "--out", str(out)])
    rows = [line for line in out.read_text().splitlines() if line.startswith("| head |")]
    # The 62-action plan sends 56 tasks (a vehicle planning onboard gets its high-level actions, not
    # their steps): 52 hand-overs, each vehicle's first task being the start's (as bench_manager: 208
    # for 4 missions).
    assert len(rows) == 1 and "| 52 |" in rows[0]
