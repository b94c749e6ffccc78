"""Small predicates the rules finish their tests with: numbers and times from terms, WKT geometry,
distances on a local projection, and the duration a task should take."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from datetime import UTC, datetime
from functools import lru_cache

from rdflib import Literal
from rdflib.term import Node
from shapely import wkt as shapely_wkt
from shapely.errors import ShapelyError
from shapely.geometry import Point
from shapely.geometry.base import BaseGeometry

from mtrr_kg.fleet import VirtualVehicle
from mtrr_kg.model import Mission, Task

EARTH_RADIUS_M = 6_371_000.0


def number(term: Node) -> float:
    if isinstance(term, Literal):
        return float(term.toPython())
    raise ValueError(f"not a number: {term!r}")


def date_time(term: Node) -> datetime:
    if isinstance(term, Literal):
        value = term.toPython()
        if isinstance(value, datetime):
            return value if value.tzinfo is not None else value.replace(tzinfo=UTC)
    raise ValueError(f"not a dateTime: {term!r}")


@lru_cache(maxsize=8192)
def geometry(text: str) -> BaseGeometry | None:
    # Cached: every evaluation meets the same area and targets again (shapely geometries are immutable).
    try:
        return shapely_wkt.loads(text)
    except (ShapelyError, ValueError):
        return None


def metres(a: BaseGeometry, b: BaseGeometry) -> float:
    """Distance in metres between two geometries in (lon lat) degrees, on a local equirectangular
    projection: exact enough for the few kilometres of a mission area."""
    pa, pb = a.centroid, b.centroid
    lat0 = math.radians((pa.y + pb.y) / 2)
    dx = math.radians(pb.x - pa.x) * math.cos(lat0)
    dy = math.radians(pb.y - pa.y)
    return EARTH_RADIUS_M * math.hypot(dx, dy)


def _pathmetres(geom: BaseGeometry) -> float:
    """Length in metres of an area's boundary (a survey covers at least that), 0 for a point."""
    if geom.geom_type in ("Point", "MultiPoint"):
        return 0.0
    boundary = geom.boundary if geom.geom_type.endswith("Polygon") else geom
    coords = list(boundary.coords) if hasattr(boundary, "coords") else []
    total = 0.0
    for (x1, y1), (x2, y2) in itertools.pairwise(coords):
        total += metres(Point(x1, y1), Point(x2, y2))
    return total


def expected_seconds(vv: VirtualVehicle, action: str, mission: Mission, default_speed: float) -> float | None:
    """Seconds a task should take: from the previous task's target (or the mission's reference point)
    to this task's target, plus an area target's boundary, at the task's speed. None when the task has
    no target or no start point is known (HOVER, RELAY: their duration is not a matter of distance)."""
    tasks: Sequence[Task] = vv.tasks
    index = next((i for i, t in enumerate(tasks) if t.task == action), None)
    if index is None:
        return None
    task = tasks[index]
    target_text = task.params.get("target")
    if not isinstance(target_text, str):
        return None
    target = geometry(target_text)
    start_text: object = None
    for previous in reversed(tasks[:index]):
        if isinstance(previous.params.get("target"), str):
            start_text = previous.params["target"]
            break
    if start_text is None:
        start_text = mission.reference_wkt
    start = geometry(start_text) if isinstance(start_text, str) else None
    if target is None or start is None:
        return None
    speed = task.params.get("speed")
    v = float(speed) if isinstance(speed, (int, float)) and speed > 0 else default_speed
    return (metres(start, target) + _pathmetres(target)) / v
