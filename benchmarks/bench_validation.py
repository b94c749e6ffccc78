"""Warm validation time of a plan shaped like the trial's largest: 62 actions, 4 vehicles.

Run with ``python -m benchmarks.bench_validation``. The fleet is ``examples/fleet.ttl``: NTNU (AUV,
onboard planner), PORTO1 and PORTO2 (AUVs without a planner: every high-level action decomposed),
MAROB (USV, planner). The plan conforms, so every constraint runs to completion.
"""

from __future__ import annotations

import statistics
import time

from rdflib import BNode, Graph, Literal, Namespace
from rdflib.namespace import RDF, XSD

from mtrr_kg import vocab as V
from mtrr_kg.plan import read_rdf
from mtrr_kg.resources import examples_dir
from mtrr_kg.validation import validate_plan

FLEET = Namespace("https://example.org/trondheim/fleet/")
AREA = "POLYGON((10.33 63.43, 10.40 63.43, 10.40 63.46, 10.33 63.46, 10.33 63.43))"


def _geometry(g: Graph, subject: object, prop: object, wkt: str) -> None:
    node = BNode()
    g.add((subject, prop, node))  # type: ignore[arg-type]
    g.add((node, RDF.type, V.GEO.Geometry))
    g.add((node, V.GEO.asWKT, Literal(wkt, datatype=V.GEO.wktLiteral)))


def build_plan(n_actions: int = 62) -> Graph:
    """A conforming plan of ``n_actions`` actions over the four example vehicles.

    Each AUV gets TRANSIT, SURVEY, TRANSIT at high level with low-level steps under them; MAROB
    alternates TRANSIT and HOVER; the counts are balanced to reach ``n_actions`` exactly.
    """
    m = Namespace("https://example.org/bench/mission/")
    g = Graph()
    mission, plan = m["mission"], m["plan"]
    g.add((mission, RDF.type, V.Mission))
    g.add((mission, V.missionId, Literal("bench")))
    g.add((mission, V.hasPlan, plan))
    _geometry(g, mission, V.referencePoint, "POINT(10.3524 63.4417)")
    _geometry(g, mission, V.operatingArea, AREA)
    g.add((plan, RDF.type, V.MissionPlan))
    auvs = ["NTNU", "PORTO1", "PORTO2"]
    for code in [*auvs, "MAROB"]:
        g.add((mission, V.assignedVehicle, FLEET[code]))
    per_auv = (n_actions - 11) // 3  # MAROB takes the remainder (11 for 62)
    counts = {code: per_auv for code in auvs}
    counts["MAROB"] = n_actions - 3 * per_auv

    def action(name: str, level: object, task: object, code: str, seq: int, lon: float) -> object:
        a = m[name]
        g.add((plan, V.hasAction, a))
        g.add((a, RDF.type, level))  # type: ignore[arg-type]
        g.add((a, V.taskType, task))  # type: ignore[arg-type]
        g.add((a, V.assignedTo, FLEET[code]))
        g.add((a, V.sequence, Literal(seq)))
        _geometry(g, a, V.target, f"POINT({lon:.4f} {63.44 + seq * 0.0005:.4f})")
        g.add((a, V.speed, Literal("1.5", datatype=XSD.decimal)))
        if code != "MAROB":
            g.add((a, V.depth, Literal("8.0", datatype=XSD.decimal)))
        return a

    for i, code in enumerate(auvs):
        lon = 10.35 + 0.01 * i
        highs = [
            action(f"{code}-h{k + 1}", V.HighLevelAction, task, code, k + 1, lon)
            for k, task in enumerate((V.TRANSIT, V.SURVEY, V.TRANSIT))
        ]
        for k in range(counts[code] - 3):
            parent = highs[0] if k == 0 else highs[2] if k == counts[code] - 4 else highs[1]
            task = V.FOLLOW_ROW if parent == highs[1] and k % 2 else V.GOTO_WAYPOINT
            low = action(f"{code}-l{k + 1}", V.LowLevelAction, task, code, k + 1, lon)
            g.add((low, V.parentAction, parent))  # type: ignore[arg-type]
    for k in range(counts["MAROB"]):
        action(f"MAROB-h{k + 1}", V.HighLevelAction, V.HOVER if k % 2 else V.TRANSIT, "MAROB", k + 1, 10.38)
    return g


def main() -> None:
    """Time validate_plan warm on the 62-action plan; print median and p95 over 50 runs."""
    fleet = read_rdf(examples_dir() / "fleet.ttl")
    plan = build_plan(62)
    first = time.perf_counter()
    report = validate_plan(plan, fleet)
    cold = time.perf_counter() - first
    if not report.conforms:
        raise SystemExit(f"benchmark plan does not conform:\n{report.text()}")
    for _ in range(5):  # warm-up: caches, allocator
        validate_plan(plan, fleet)
    runs = []
    for _ in range(50):
        start = time.perf_counter()
        validate_plan(plan, fleet)
        runs.append((time.perf_counter() - start) * 1000)
    runs.sort()
    p95 = runs[int(0.95 * len(runs)) - 1]
    actions = len(set(plan.objects(None, V.hasAction)))
    print(f"validate_plan: {actions} actions, 4 vehicles, {len(plan)} plan triples")
    print("| measure | ms |")
    print("|---|---|")
    print(f"| first call (loads shapes and ontology) | {cold * 1000:.1f} |")
    print(f"| warm median (50 runs) | {statistics.median(runs):.1f} |")
    print(f"| warm p95 | {p95:.1f} |")
    print(f"| warm min / max | {runs[0]:.1f} / {runs[-1]:.1f} |")


if __name__ == "__main__":
    main()
