"""Geometry checks SHACL cannot express: WKT parses, area is a polygon, targets inside the area.

WKT parsing and "target inside the operating area" use shapely (SHACL has no geometry functions).
"""

from __future__ import annotations

from typing import Any

import shapely
import shapely.errors
from rdflib import Graph, URIRef
from rdflib.term import Node

from mtrr_kg import vocab as V
from mtrr_kg.validation.report import Result, code_check


def _wkt_of(data: Graph, node: Node, prop: URIRef) -> tuple[Node, str] | None:
    geometry = data.value(node, prop)
    if geometry is None:
        return None
    wkt = data.value(geometry, V.GEO.asWKT)
    return None if wkt is None else (geometry, str(wkt))


def _parse_wkt(text: str) -> Any:
    # GeoSPARQL lets a WKT literal start with a CRS IRI: "<http://…/CRS84> POINT(…)". Only the default
    # CRS (CRS84, lon lat) is meaningful here; the IRI is stripped so that shapely reads the rest.
    body = text.strip()
    if body.startswith("<"):
        body = body[body.find(">") + 1 :]
    return shapely.from_wkt(body)


def geometry_checks(data: Graph) -> list[Result]:
    """Findings on the WKT geometries: unparsable WKT, an operating area that is not a polygon, a reference
    point that is not a point, an action target outside its mission's operating area; also a plan with
    no ``mtrr:Mission`` at all."""
    results: list[Result] = []
    missions = list(data.subjects(V.RDF.type, V.Mission))
    if not missions:
        results.append(
            code_check("PlanHasMission", URIRef("urn:mtrr:plan"), "the plan holds no mtrr:Mission node")
        )
    parsed: dict[Node, Any] = {}
    for geometry, wkt in data.subject_objects(V.GEO.asWKT):
        owner = next(iter(data.subjects(None, geometry)), geometry)
        try:
            parsed[geometry] = _parse_wkt(str(wkt))
        except (shapely.errors.GEOSException, ValueError, TypeError) as exc:
            results.append(
                code_check(
                    "WktParses",
                    owner,
                    f"the WKT {str(wkt)!r} does not parse: {str(exc).splitlines()[0]}",
                    path=V.GEO.asWKT,
                    value=wkt,
                )
            )
    for mission in missions:
        area = _wkt_of(data, mission, V.operatingArea)
        area_shape = parsed.get(area[0]) if area else None
        if area and area_shape is not None and area_shape.geom_type not in ("Polygon", "MultiPolygon"):
            results.append(_geo(mission, f"the operating area is a {area_shape.geom_type}, not a polygon"))
            area_shape = None
        point = _wkt_of(data, mission, V.referencePoint)
        point_shape = parsed.get(point[0]) if point else None
        if point and point_shape is not None and point_shape.geom_type != "Point":
            results.append(_geo(mission, f"the reference point is a {point_shape.geom_type}, not a point"))
        if area_shape is None:
            continue
        for plan in data.objects(mission, V.hasPlan):
            for action in data.objects(plan, V.hasAction):
                target = _wkt_of(data, action, V.target)
                target_shape = parsed.get(target[0]) if target else None
                # covers(): a target on the boundary is inside; the area is closed.
                if target and target_shape is not None and not area_shape.covers(target_shape):
                    results.append(
                        code_check(
                            "TargetInOperatingArea",
                            action,
                            f"its target {target[1]} lies outside the mission's operating area",
                            path=V.target,
                        )
                    )
    return results


def _geo(mission: Node, message: str) -> Result:
    return code_check("WktParses", mission, message)
