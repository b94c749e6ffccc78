"""Inference benchmark: what the event rules cost per evaluation, and what they leave of intake.

Run: ``python -m benchmarks.bench_inference [--quick] [--store memory|disk]`` (never part of
``make test``). Writes ``benchmarks/results/inference.md``. For 4, 100 and 1,000 vehicles in one
mission (each with two TRANSIT actions and a dispatched first task), state vectors go through the
real intake path (history commit per 500 vectors, then the batched writer moving the current-state
pointers) and the rules run after every writer flush (the worst case: ``mtrr serve`` runs them once a
second). Reported per fleet size:

- rule time per evaluation (median and max, with the share of each rule);
- intake rate, vectors/s, without rules and with the rules after each flush of 500 vectors.

The mission graph is written directly (not through ``start_mission``): SHACL validation of a
1,000-vehicle plan is not what is measured here.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

from rdflib import Literal, URIRef

from mtrr_kg import vocab
from mtrr_kg.fleet import build_virtual_vehicles
from mtrr_kg.inference import InferenceEngine, MissionScope
from mtrr_kg.model import Action, Mission, MissionState, StateVector, TaskState, Vehicle
from mtrr_kg.store.base import GraphStore, Quad
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter

RESULTS = Path(__file__).resolve().parent / "results" / "inference.md"
T0 = datetime(2026, 3, 1, 8, 0, tzinfo=UTC)
MISSION = "bench-infer"
CHUNK = 500
AREA = "POLYGON((10.30 63.40, 10.45 63.40, 10.45 63.48, 10.30 63.48, 10.30 63.40))"
F = "https://example.org/bench/fleet/"
P = "https://example.org/bench/plan/"


def _lit(value: object) -> Literal:
    return Literal(value)


def setup(graph: GraphStore, history: History, n: int) -> tuple[Mission, dict[str, Vehicle]]:
    """Fleet of ``n`` AUVs and one mission with all of them, stored in graph and history."""
    mg = vocab.mission_graph(MISSION)
    mission_iri = URIRef(P + "mission")
    plan_iri = URIRef(P + "plan")
    quads: list[Quad] = [
        (mission_iri, vocab.RDF.type, vocab.Mission, mg),
        (mission_iri, vocab.missionId, _lit(MISSION), mg),
        (mission_iri, vocab.hasPlan, plan_iri, mg),
        (mission_iri, vocab.operatingArea, URIRef(P + "area"), mg),
        (URIRef(P + "area"), vocab.GEO.asWKT, Literal(AREA, datatype=vocab.GEO.wktLiteral), mg),
        (mission_iri, vocab.referencePoint, URIRef(P + "ref"), mg),
        (
            URIRef(P + "ref"),
            vocab.GEO.asWKT,
            Literal("POINT(10.35 63.44)", datatype=vocab.GEO.wktLiteral),
            mg,
        ),
        (plan_iri, vocab.RDF.type, vocab.MissionPlan, mg),
    ]
    vehicles: dict[str, Vehicle] = {}
    for i in range(n):
        code = f"V{i:04d}"
        v = URIRef(F + code)
        vehicles[str(v)] = Vehicle(str(v), code, "AUV")
        fg = vocab.FLEET_GRAPH
        quads += [
            (v, vocab.RDF.type, vocab.AUV, fg),
            (v, vocab.RDF.type, vocab.PlanningVehicle, fg),
            (v, vocab.codename, _lit(code), fg),
            (v, vocab.maxDepth, Literal("100", datatype=vocab.XSD.decimal), fg),
            (v, vocab.hasCapability, vocab.OnboardPlanning, fg),
            (mission_iri, vocab.assignedVehicle, v, mg),
        ]
        for seq in (1, 2):
            a = URIRef(f"{P}{code}-t{seq}")
            target = URIRef(f"{P}{code}-t{seq}-target")
            quads += [
                (plan_iri, vocab.hasAction, a, mg),
                (a, vocab.RDF.type, vocab.HighLevelAction, mg),
                (a, vocab.taskType, vocab.TRANSIT, mg),
                (a, vocab.assignedTo, v, mg),
                (a, vocab.sequence, _lit(seq), mg),
                (a, vocab.speed, Literal("1.5", datatype=vocab.XSD.decimal), mg),
                (a, vocab.target, target, mg),
                (
                    target,
                    vocab.GEO.asWKT,
                    Literal(f"POINT(10.3{seq} 63.44)", datatype=vocab.GEO.wktLiteral),
                    mg,
                ),
            ]
    graph.add(quads)
    actions = tuple(
        Action(
            f"{P}{v.codename}-t{seq}",
            "high",
            "TRANSIT",
            iri,
            seq,
            target_wkt=f"POINT(10.3{seq} 63.44)",
            speed=1.5,
        )
        for iri, v in vehicles.items()
        for seq in (1, 2)
    )
    mission = Mission(
        str(mission_iri), MISSION, str(plan_iri), tuple(vehicles), actions, "POINT(10.35 63.44)", AREA
    )
    history.record_mission(mission, vehicles, mode="task", plan_text="", state=MissionState.ACTIVE, time=T0)
    return mission, vehicles


def vectors(vehicles: list[Vehicle], rounds: int, start: int = 0) -> list[StateVector]:
    out = []
    for r in range(start, start + rounds):
        for i, v in enumerate(vehicles):
            out.append(
                StateVector(
                    vehicle=v.codename,
                    time=T0 + timedelta(seconds=r, microseconds=i),
                    lat=63.44 + 0.0001 * (r % 50),
                    lon=10.35 + 0.0001 * (i % 50),
                    depth=10.0 + (i % 7),
                    altitude=20.0,
                    speed=1.5,
                    heading=90.0,
                    msg_id=f"{v.codename}-{r}",
                    battery=90.0 - 0.01 * r,
                    salinity=33.0,
                )
            )
    return out


def run(n: int, total: int, store: str, workdir: Path) -> dict[str, object]:
    folder = Path(tempfile.mkdtemp(dir=workdir))
    graph = open_graph_store("memory:" if store == "memory" else f"oxigraph:{folder / 'graph'}")
    history = History(f"sqlite:///{folder / 'history.sqlite'}")
    mission, vehicles = setup(graph, history, n)
    iris = {v.codename: iri for iri, v in vehicles.items()}
    writer = GraphWriter(history, graph, vehicle_iris=iris, batch_size=CHUNK)
    vvs = build_virtual_vehicles(graph, MISSION, vehicles)
    with history.batch() as b:  # every first task dispatched: TaskOverdue has work to do
        for vv in vvs.values():
            task = vv.mark_dispatched()
            b.record_dispatch(MISSION, vv.vehicle.iri, task, T0)
            b.set_task_state(MISSION, task.task, TaskState.DISPATCHED, T0)
    writer.flush()
    engine = InferenceEngine(graph)
    scope = MissionScope(mission, vvs)
    rounds = max(1, total // n)
    fleet = list(vehicles.values())

    def intake(with_rules: bool, start: int) -> tuple[float, list[float]]:
        data = vectors(fleet, rounds, start)
        per_eval: list[float] = []
        t = time.perf_counter()
        for k in range(0, len(data), CHUNK):
            history.append_state_vectors([(v, MISSION) for v in data[k : k + CHUNK]])
            while writer.pump(CHUNK):  # as the writer thread does: no forced checkpoint
                pass
            if with_rules:
                engine.evaluate([scope], data[min(k + CHUNK, len(data)) - 1].time)
                per_eval.append(engine.timing.total_ms)
        return len(data) / (time.perf_counter() - t), per_eval

    plain_rate, _ = intake(False, 0)
    rules_rate, per_eval = intake(True, rounds)
    shares: dict[str, float] = dict.fromkeys(engine.timing.per_rule, 0.0)
    for _ in range(5):  # a few more evaluations for the per-rule split
        engine.evaluate([scope], T0 + timedelta(seconds=2 * rounds))
        for name, ms in engine.timing.per_rule.items():
            shares[name] = shares.get(name, 0.0) + ms
    total_ms = sum(shares.values()) or 1.0
    history.close()
    graph.close()
    return {
        "vehicles": n,
        "vectors": rounds * n,
        "eval_median_ms": statistics.median(per_eval),
        "eval_max_ms": max(per_eval),
        "evaluations": len(per_eval),
        "plain_rate": plain_rate,
        "rules_rate": rules_rate,
        "shares": {k: 100.0 * v / total_ms for k, v in sorted(shares.items(), key=lambda kv: -kv[1])},
        "events_open": len(engine.open),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write ``benchmarks/results/inference.md``; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer vectors (a smoke run)")
    parser.add_argument("--store", choices=["memory", "disk"], default="disk")
    args = parser.parse_args(argv)
    total = 4_000 if args.quick else 20_000
    lines = [
        "# Inference: rule cost per evaluation",
        "",
        f"Store: {'pyoxigraph in memory' if args.store == 'memory' else 'pyoxigraph on disk'}; "
        f"about {total:,} state vectors per run, history commit + writer flush every {CHUNK} vectors, "
        "rules evaluated after each flush (serve evaluates once a second). Written by "
        "`python -m benchmarks.bench_inference`.",
        "",
        "| vehicles | vectors | rule time per evaluation, median (max) | intake without rules | "
        "intake with rules after every flush | most expensive rules |",
        "|---:|---:|---:|---:|---:|---|",
    ]
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as tmp:
        for n in (4, 100, 1000):
            r = run(n, total, args.store, Path(tmp))
            shares = r["shares"]
            assert isinstance(shares, dict)
            top = ", ".join(f"{k} {v:.0f} %" for k, v in list(shares.items())[:3])
            row = (
                f"| {n:,} | {r['vectors']:,} | {r['eval_median_ms']:.1f} ms ({r['eval_max_ms']:.1f} ms) | "
                f"{r['plain_rate']:,.0f}/s | {r['rules_rate']:,.0f}/s | {top} |"
            )
            print(row, flush=True)
            lines.append(row)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"written {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
