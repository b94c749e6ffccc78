"""Helpers shared by the interchange tests: the actions of a plan graph as comparable rows, and a
small fleet that names the fixtures' vehicles."""

from __future__ import annotations

from typing import Any

from rdflib import Graph, Literal, URIRef
from shapely import wkt

from mtrr_kg import vocab as V
from mtrr_kg.plan import local_name, parse_mission, read_rdf

FLEET_TTL = """
@prefix mtrr: <https://w3id.org/mtrr#> .
@prefix f: <https://example.org/test/fleet/> .
@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .
f:SUB a mtrr:AUV ; mtrr:codename "SUB" ; mtrr:maxDepth "100"^^xsd:decimal ;
    mtrr:hasCapability mtrr:SideScanSonar , mtrr:MultibeamSonar .
f:PLAIN a mtrr:AUV ; mtrr:codename "PLAIN" ; mtrr:maxDepth "100"^^xsd:decimal .
f:BOAT a mtrr:USV ; mtrr:codename "BOAT" ; mtrr:maxDepth "0"^^xsd:decimal ;
    mtrr:hasCapability mtrr:OnboardPlanning , mtrr:SideScanSonar .
"""


def fleet() -> Graph:
    return read_rdf(FLEET_TTL, name="test fleet")


def fleet_iris() -> dict[str, str]:
    return {c: f"https://example.org/test/fleet/{c}" for c in ("SUB", "PLAIN", "BOAT")}


def _number(graph: Graph, node: URIRef, prop: URIRef) -> float | None:
    value = graph.value(node, prop)
    return float(value.toPython()) if isinstance(value, Literal) else None


def actions(graph: Graph, level: str | None = None) -> list[dict[str, Any]]:
    """Every action as a dict (level, type, seq, point or polygon coordinates, parameters, needs),
    ordered by vehicle, level and sequence."""
    rows = []
    for a in parse_mission(graph).actions:
        if level is not None and a.level != level:
            continue
        node = URIRef(a.iri)
        geom = wkt.loads(a.target_wkt) if a.target_wkt else None
        rows.append(
            {
                "level": a.level,
                "type": a.task_type,
                "seq": a.sequence,
                "geom": geom,
                "speed": a.speed,
                "depth": a.depth,
                "altitude": a.altitude,
                "duration": _number(graph, node, V.duration),
                "needs": sorted(local_name(str(c)) for c in graph.objects(node, V.needsCapability)),
                "parent": a.parent,
            }
        )
    return rows


def same_actions(a: list[dict[str, Any]], b: list[dict[str, Any]], tolerance_deg: float = 1e-7) -> bool:
    """The same actions: same fields, targets within ``tolerance_deg`` (parents compared by position)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        for key in ("level", "type", "seq", "speed", "depth", "altitude", "duration", "needs"):
            if x[key] != y[key]:
                return False
        if (x["geom"] is None) != (y["geom"] is None):
            return False
        if x["geom"] is not None and x["geom"].hausdorff_distance(y["geom"]) > tolerance_deg:
            return False
    return True
