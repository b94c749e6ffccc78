"""Inference benchmark: what the event rules cost per evaluation, and what they leave of intake.

Run: ``python -m benchmarks.bench_inference [--quick] [--store memory|disk]`` (never part of
``make test``). Writes ``benchmarks/results/inference.md``. For 4, 100 and 1,000 vehicles in one
mission (each with two TRANSIT actions and a dispatched first task), state vectors go through the
real intake path (history commit per 500 vectors, then the batched writer moving the current-state
pointers) and the rules run after every writer flush (the worst case: ``mtrr serve`` runs them once a
second). Reported per fleet size:

- rule time per evaluation, the full path (every vehicle read: ``InferenceEngine(incremental=False)``,
  as before incremental rules) beside the incremental one (only what changed), in the same run;
- the same when only 1 % of the fleet reported between two evaluations (*sparse*);
- intake rate, vectors/s, without rules and with each kind of rules after each flush of 500 vectors.

The mission graph is written directly (not through ``start_mission``): SHACL validation of a
1,000-vehicle plan is not what is measured here.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from dataclasses import replace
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


class _Bench:
    """One fleet's store, history and writer, with a full and an incremental engine over it."""

    def __init__(self, n: int, store: str, workdir: Path) -> None:
        folder = Path(tempfile.mkdtemp(dir=workdir))
        self.graph = open_graph_store("memory:" if store == "memory" else f"oxigraph:{folder / 'graph'}")
        self.history = History(f"sqlite:///{folder / 'history.sqlite'}")
        self.mission, vehicles = setup(self.graph, self.history, n)
        self.iris = {v.codename: iri for iri, v in vehicles.items()}
        self.writer = GraphWriter(self.history, self.graph, vehicle_iris=self.iris, batch_size=CHUNK)
        self.vvs = build_virtual_vehicles(self.graph, MISSION, vehicles)
        with self.history.batch() as b:  # every first task dispatched: TaskOverdue has work to do
            for vv in self.vvs.values():
                task = vv.mark_dispatched()
                b.record_dispatch(MISSION, vv.vehicle.iri, task, T0)
                b.set_task_state(MISSION, task.task, TaskState.DISPATCHED, T0)
        self.writer.flush()
        self.fleet = list(vehicles.values())
        self.heard: dict[str, datetime] = {}  # arrival times, as the manager's registry gives them
        self.full = InferenceEngine(self.graph, incremental=False)  # the path before incremental rules
        self.fast = InferenceEngine(self.graph)
        self.engines = {"full": self.full, "fast": self.fast}

    def scope(self) -> MissionScope:
        return MissionScope(self.mission, self.vvs, heard=dict(self.heard))

    def evaluate_both(self, now: datetime, turn: int, cpu: dict[str, list[float]]) -> None:
        # Both engines after the same flush, in alternating order, timed in process CPU time: the
        # load of a shared machine changes from one second to the next and inflates wall time.
        scope = self.scope()
        for name in ("full", "fast") if turn % 2 == 0 else ("fast", "full"):
            c0 = time.process_time()
            self.engines[name].evaluate([scope], now)
            cpu[name].append((time.process_time() - c0) * 1000.0)

    def _store(self, chunk: list[StateVector]) -> None:
        self.history.append_state_vectors([(v, MISSION) for v in chunk])
        for v in chunk:
            self.heard[self.iris[v.vehicle]] = v.time
        while self.writer.pump(CHUNK):  # as the writer thread does: no forced checkpoint
            pass

    def intake(self, with_rules: bool, start: int, count: int) -> tuple[float, dict[str, list[float]]]:
        """Vectors through history and writer; returns the intake rate without the rules' time."""
        data = vectors(self.fleet, count, start)
        cpu: dict[str, list[float]] = {"full": [], "fast": []}
        spent = 0.0
        for turn, k in enumerate(range(0, len(data), CHUNK)):
            chunk = data[k : k + CHUNK]
            t = time.perf_counter()
            self._store(chunk)
            spent += time.perf_counter() - t
            if with_rules:
                self.evaluate_both(chunk[-1].time, turn, cpu)
        return len(data) / spent, cpu

    def sparse(self, start: int, changed: int, repeat: int) -> dict[str, list[float]]:
        """Evaluations a second apart, ``changed`` vehicles having reported in between."""
        cpu: dict[str, list[float]] = {"full": [], "fast": []}
        for r in range(repeat):
            now = T0 + timedelta(seconds=start + r)
            self._store([replace(v, time=now) for v in vectors(self.fleet[:changed], 1, start + r)])
            self.evaluate_both(now, r, cpu)
        return cpu

    def rule_shares(self, now: datetime) -> dict[str, float]:
        """Per cent of the full engine's time per rule, over a few more full evaluations."""
        shares: dict[str, float] = dict.fromkeys(self.full.timing.per_rule, 0.0)
        for _ in range(3):
            self.full.evaluate([self.scope()], now)
            for name, ms in self.full.timing.per_rule.items():
                shares[name] = shares.get(name, 0.0) + ms
        total_ms = sum(shares.values()) or 1.0
        return {k: 100.0 * v / total_ms for k, v in sorted(shares.items(), key=lambda kv: -kv[1])}

    def close(self) -> None:
        self.history.close()
        self.graph.close()


def run(n: int, total: int, store: str, workdir: Path) -> dict[str, object]:
    bench = _Bench(n, store, workdir)
    rounds = max(1, total // n)
    bench.intake(False, 0, 1)  # warm-up: first evaluations read everything
    bench.evaluate_both(T0 + timedelta(seconds=1), 0, {"full": [], "fast": []})
    plain_rate, cpu = bench.intake(True, 1, rounds)
    # Intake with the rules run after each flush, in this thread: its time plus the rules' CPU time.
    vec = rounds * n
    full_rate = vec / (vec / plain_rate + sum(cpu["full"]) / 1000.0)
    fast_rate = vec / (vec / plain_rate + sum(cpu["fast"]) / 1000.0)
    full_eval, fast_eval = cpu["full"], cpu["fast"]
    base = rounds + 20  # past every vector so far: nothing is in its settle time any more
    sparse_changed = max(1, n // 100)
    sp = bench.sparse(base, sparse_changed, 6)
    full_sparse, fast_sparse = sp["full"][1:], sp["fast"][1:]  # the first one reads the settled ones
    shares = bench.rule_shares(T0 + timedelta(seconds=base + 30))
    bench.close()
    return {
        "vehicles": n,
        "vectors": rounds * n,
        "full_eval_ms": statistics.median(full_eval),
        "fast_eval_ms": statistics.median(fast_eval),
        "full_sparse_ms": statistics.median(full_sparse),
        "fast_sparse_ms": statistics.median(fast_sparse),
        "sparse_changed": sparse_changed,
        "evaluations": len(full_eval),
        "plain_rate": plain_rate,
        "full_rate": full_rate,
        "fast_rate": fast_rate,
        "shares": shares,
        "events_open": len(bench.fast.open),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write ``benchmarks/results/inference.md``; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer vectors (a smoke run)")
    parser.add_argument("--store", choices=["memory", "disk"], default="disk")
    args = parser.parse_args(argv)
    total = 4_000 if args.quick else 10_000
    lines = [
        "# Inference: rule cost per evaluation, full against incremental",
        "",
        f"Store: {'pyoxigraph in memory' if args.store == 'memory' else 'pyoxigraph on disk'}; "
        f"about {total:,} state vectors per intake run, history commit + writer flush every {CHUNK} "
        "vectors, rules evaluated after each flush (serve evaluates once a second), every vehicle "
        "reporting once per simulated second: after each flush half the fleet (1,000 vehicles) or all "
        "of it has changed. *Sparse*: evaluations a simulated second apart with 1 % of the fleet "
        "(at least one vehicle) reporting in between. *Full* is the path before incremental rules "
        "(`InferenceEngine(incremental=False)`), *incremental* the default; both in the same run, on "
        "the same store, evaluated one after the other after each flush (alternating which goes first) "
        "and timed in process CPU time. Intake rates: vectors over the intake's own time, and over that "
        "time plus each engine's rule time (the rules run in the same thread after each flush). "
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores shared with "
        "other jobs (figures from a loaded machine: compare the ratios). Written by "
        "`python -m benchmarks.bench_inference`.",
        "",
        "| vehicles | evaluation after a flush: full → incremental (median) | sparse: full → incremental "
        "| intake without rules | with rules, full | with rules, incremental (ratio to without) "
        "| most expensive rules (full) |",
        "|---:|---:|---:|---:|---:|---:|---|",
    ]
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as tmp:
        for n in (4, 100, 1000):
            r = run(n, total, args.store, Path(tmp))
            shares = r["shares"]
            assert isinstance(shares, dict)
            top = ", ".join(f"{k} {v:.0f} %" for k, v in list(shares.items())[:3])
            plain = float(r["plain_rate"])  # type: ignore[arg-type]
            row = (
                f"| {n:,} | {r['full_eval_ms']:.1f} → {r['fast_eval_ms']:.1f} ms "
                f"| {r['full_sparse_ms']:.1f} → {r['fast_sparse_ms']:.1f} ms ({r['sparse_changed']} changed) "
                f"| {plain:,.0f}/s | {r['full_rate']:,.0f}/s "
                f"| {r['fast_rate']:,.0f}/s ({float(r['fast_rate']) / plain:.2f}) | {top} |"  # type: ignore[arg-type]
            )
            print(row, flush=True)
            lines.append(row)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"written {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
