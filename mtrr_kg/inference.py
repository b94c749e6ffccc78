"""Reasoner-driven events: rules over the vehicles' current state and the mission graphs.

Each rule is a named query in ``queries/rules/`` evaluated per mission with bound parameters; where a
condition is geometric or compares with the manager's clock, the query returns the facts and a small
predicate here finishes the test (shapely for the operating area; seconds since the last report; the
duration expected from distance and speed). Rules read the ``mtrr:currentState`` pointer and the
mission's plan and task states, never the history of observations, so their cost per evaluation grows
with the number of vehicles, not of vectors (``benchmarks/bench_inference.py``).

State. An ongoing condition is one *open* event per (mission, vehicle, event class): it is raised
once, when the condition starts to hold, and cleared once (``mtrr:clearedAt``) when it stops, or when
its vehicle's plan or its mission ends. Open events live in the graph, so a restarted engine reads
them back (``queries/rules/open-events.rq``) and does not raise them again.

Graph layout of an inferred event, in the mission's named graph::

    <event> a mtrr:LowBattery ;                  # one class of vocab.INFERRED_EVENT_CLASSES
        mtrr:aboutVehicle <vehicle> ; mtrr:inMission <mission> ;
        mtrr:time "…"^^xsd:dateTime ; mtrr:severity "warning" ; mtrr:description "…" ;
        prov:wasDerivedFrom <state vector | status report | dispatch | area> ;
        mtrr:clearedAt "…"^^xsd:dateTime .        # once the condition ended

``<event>`` is ``data_iri("inferred", mission id, codename, class, raise time)``.
"""

from __future__ import annotations

import itertools
import math
import threading
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from functools import lru_cache
from typing import Literal as TypingLiteral

from rdflib import Literal, URIRef
from rdflib.term import Node
from shapely import wkt as shapely_wkt
from shapely.errors import ShapelyError
from shapely.geometry import Point
from shapely.geometry.base import BaseGeometry

from mtrr_kg import vocab
from mtrr_kg.event_listing import EventRow, events_from_graph, events_from_history
from mtrr_kg.fleet import VirtualVehicle
from mtrr_kg.model import Mission, Task
from mtrr_kg.queries import run_select
from mtrr_kg.rule_changes import ChangeTracker, Dirty, bound_rule, restricted
from mtrr_kg.store.base import GraphStore, Quad, Row

__all__ = [
    "EventChange",
    "EventRow",
    "InferenceConfig",
    "InferenceEngine",
    "InferredEvent",
    "MissionScope",
    "Severity",
    "events_from_graph",
    "events_from_history",
]

Severity = TypingLiteral["info", "warning", "critical"]

#: Severity of each event class (the operator's display orders by it).
SEVERITY: dict[str, Severity] = {
    "LowBattery": "warning",
    "OutOfOperatingArea": "critical",
    "DepthLimitExceeded": "critical",
    "LostContact": "critical",
    "TaskOverdue": "warning",
    "PlumeDetected": "info",
    "VehicleUnableToFulfill": "critical",
}

_EARTH_RADIUS_M = 6_371_000.0
_NO_BOX = (1.0, 0.0, 1.0, 0.0)  # south > north: an empty box, every position is returned


@dataclass(frozen=True)
class InferenceConfig:
    """Thresholds of the rules; per-vehicle values in the fleet graph take precedence where noted.

    Attributes:
        battery_threshold: percent; LowBattery below it (``mtrr:batteryThreshold`` per vehicle).
        contact_timeout: seconds without a state vector before LostContact (``mtrr:contactTimeout``).
        overdue_factor: a task is overdue past ``factor × expected + overdue_slack`` seconds.
        overdue_slack: seconds added to the expected duration (turns, dives, acoustic delays).
        default_speed: m/s, for tasks whose action gives no speed.
        salinity_background: PSU, the water outside any plume.
        salinity_anomaly: PSU; PlumeDetected when the salinity differs from the background by this much.
        settle: seconds after a vehicle's last arrival (or a change of a mission's task states) during
            which an incremental evaluation still reads it again: the graph writer may lag the intake
            (:mod:`mtrr_kg.rule_changes`).
        refresh: seconds between two evaluations that read every vehicle of a mission again whatever
            changed (bounds the staleness left by a graph that fell further behind than ``settle``).
    """

    battery_threshold: float = 20.0
    contact_timeout: float = 120.0
    overdue_factor: float = 2.0
    overdue_slack: float = 60.0
    default_speed: float = 1.0
    salinity_background: float = 33.0
    salinity_anomaly: float = 1.0
    settle: float = 5.0
    refresh: float = 60.0


@dataclass(frozen=True)
class MissionScope:
    """What the engine evaluates of one mission: its plan record and its vehicles' plan controllers
    (vehicle IRI → virtual vehicle). ``active`` is False once the mission is over: its open events are
    then cleared after a last pass of the report rules (a FAILED task that ended the mission).

    ``heard`` is vehicle IRI → when the last message from it *arrived*, on the evaluating clock (the
    manager's registry): LostContact measures silence from it, so a vehicle's own clock, ahead or
    behind, never delays or hastens the event. A vehicle absent from it has not been heard since the
    mission was first evaluated. None (a library caller without arrival times) falls back on the time
    of the vehicle's current state vector, never later than the evaluation's ``now``."""

    mission: Mission
    vehicles: Mapping[str, VirtualVehicle]
    active: bool = True
    heard: Mapping[str, datetime] | None = None


@dataclass(frozen=True)
class InferredEvent:
    """An inferred event as the engine holds it (and as ``mtrr events`` shows it)."""

    iri: str
    cls: str  # local name of the class, a key of vocab.INFERRED_EVENT_CLASSES
    mission_id: str
    vehicle_iri: str
    vehicle: str  # codename
    time: datetime
    severity: Severity
    description: str
    evidence: tuple[str, ...] = ()
    cleared: datetime | None = None

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.mission_id, self.vehicle_iri, self.cls)


@dataclass(frozen=True)
class EventChange:
    """One outcome of an evaluation: an event raised (``kind`` ``raised``) or cleared."""

    kind: TypingLiteral["raised", "cleared"]
    event: InferredEvent
    reason: str | None = None  # why a clearing happened, when not because the condition stopped


@dataclass(frozen=True)
class _Finding:
    description: str
    evidence: tuple[str, ...]


@dataclass
class _Timing:
    """Milliseconds spent by the last evaluation, per rule."""

    per_rule: dict[str, float] = field(default_factory=dict)
    total_ms: float = 0.0


class InferenceEngine:
    """Evaluates the rules over ``graph`` and keeps the open events; see the module docstring.

    Thread-safe: ``evaluate`` and ``load`` hold the engine's own lock (the manager runs the rules
    outside its lock, on a snapshot of its missions). ``evaluate`` raises
    :class:`~mtrr_kg.errors.StoreError` when the graph refuses a query or a write; the open-event state
    is then unchanged for the events not written, so the next evaluation retries them.
    """

    def __init__(
        self, graph: GraphStore, config: InferenceConfig | None = None, *, incremental: bool = True
    ) -> None:
        self.graph = graph
        self.config = config or InferenceConfig()
        #: Read again only what changed since the last evaluation (mtrr_kg.rule_changes); False reads
        #: every vehicle and mission at every evaluation (the path before incremental rules).
        self.incremental = incremental
        self._changes = ChangeTracker(settle=self.config.settle, refresh=self.config.refresh)
        # Inputs kept between evaluations, per (mission, vehicle) or mission: the findings of the
        # current-state rules, the last-contact rows, the open tasks, the report findings.
        self._point: dict[tuple[str, str], list[tuple[tuple[str, str, str], _Finding]]] = {}
        self._contact: dict[tuple[str, str], list[Row]] = {}
        self._tasks: dict[tuple[str, str], list[tuple[datetime, Row]]] = {}
        self._reports: dict[tuple[str, str], list[Row]] = {}
        self._fleet_size = 0  # vehicles of the mission being evaluated
        self.open: dict[tuple[str, str, str], InferredEvent] = {}
        self.timing = _Timing()
        self._loaded = False
        self._since: dict[str, datetime] = {}  # mission id → first evaluated (LostContact, no vector yet)
        self._finished: set[str] = set()  # ended missions already given their last pass
        self._lock = threading.RLock()
        self._expected: dict[tuple[str, str], float | None] = {}  # (mission, action) → seconds

    # ------------------------------------------------------------------ state
    def load(self) -> int:
        """Read the open events back from the graph (after a restart); returns how many."""
        with self._lock:
            return self._load()

    def _load(self) -> int:
        self.open.clear()
        for row in run_select(self.graph, "rules/open-events", fleetGraph=vocab.FLEET_GRAPH):
            cls = str(row["class"]).rsplit("#", 1)[-1]
            vehicle_iri = str(row["vehicle"])
            event = InferredEvent(
                iri=str(row["event"]),
                cls=cls,
                mission_id=str(row["missionId"]),
                vehicle_iri=vehicle_iri,
                vehicle=str(row.get("codename", vehicle_iri)),
                time=_datetime(row["time"]),
                severity=SEVERITY[cls],
                description=str(row.get("description", "")),
            )
            self.open[event.key] = event
        self._loaded = True
        return len(self.open)

    def open_events(self, mission_id: str) -> list[InferredEvent]:
        """The events of ``mission_id`` raised and not cleared, oldest first (``mission status``)."""
        with self._lock:
            mine = [e for e in self.open.values() if e.mission_id == mission_id]
        return sorted(mine, key=lambda e: (e.time, e.cls, e.vehicle))

    # ------------------------------------------------------------------ evaluation
    def evaluate(
        self, scopes: Iterable[MissionScope], now: datetime, changed: Iterable[str] = ()
    ) -> list[EventChange]:
        """Run every rule for each mission in ``scopes`` at time ``now`` (aware); write the events
        raised and the clearings to the graph; return them, raised and cleared, in a stable order.

        Open events of a mission not in ``scopes``, or of a vehicle whose plan is over, are cleared.
        A mission seen ended is never evaluated again, even from a stale scope that says it is active.

        Incremental (the default), the rules read again only the vehicles and missions that changed
        (:mod:`mtrr_kg.rule_changes`: from the scopes' arrival times, plus the vehicle IRIs in
        ``changed``) and reuse what they read before for the rest; the events and clearings are those
        a full evaluation gives (``tests/test_rule_changes.py``).
        """
        with self._lock:
            return self._evaluate(scopes, now, frozenset(changed))

    def _evaluate(
        self, scopes: Iterable[MissionScope], now: datetime, changed: frozenset[str] = frozenset()
    ) -> list[EventChange]:
        import time as _time

        if not self._loaded:
            self._load()
        started = _time.perf_counter()
        self.timing.per_rule.clear()
        holding: dict[tuple[str, str, str], _Finding] = {}
        evaluated: set[str] = set()
        codenames: dict[str, str] = {}
        live_vehicles: set[tuple[str, str]] = set()
        mission_iris: dict[str, str] = {}
        ended: list[str] = []
        for scope in scopes:
            mid = scope.mission.mission_id
            if mid in self._finished:
                continue
            evaluated.add(mid)
            mission_iris[mid] = scope.mission.iri
            self._since.setdefault(mid, now)
            for iri, vv in scope.vehicles.items():
                codenames[iri] = vv.codename
                if scope.active and not vv.finished:
                    live_vehicles.add((mid, iri))
            self._fleet_size = len(scope.vehicles)
            dirty = (
                self._changes.dirty(mid, scope.vehicles, scope.heard, now, changed)
                if self.incremental
                else None
            )
            for found, finding in self._report_rules(scope, dirty):
                holding[found] = finding
            if scope.active:
                for found, finding in self._state_rules(scope, now, dirty):
                    holding[found] = finding
            else:
                ended.append(mid)
        changes: list[EventChange] = []
        quads: list[Quad] = []
        for key in sorted(holding):
            mid, vehicle_iri, cls = key
            if key in self.open:
                continue
            if cls != "VehicleUnableToFulfill" and (mid, vehicle_iri) not in live_vehicles:
                continue  # a state condition of a vehicle whose plan is over is not news
            finding = holding[key]
            event = InferredEvent(
                iri=str(
                    vocab.data_iri(
                        "inferred", mid, codenames.get(vehicle_iri, vehicle_iri), cls, now.isoformat()
                    )
                ),
                cls=cls,
                mission_id=mid,
                vehicle_iri=vehicle_iri,
                vehicle=codenames.get(vehicle_iri, vehicle_iri),
                time=now,
                severity=SEVERITY[cls],
                description=finding.description,
                evidence=finding.evidence,
            )
            quads.extend(_event_quads(event, mission_iris[mid]))
            changes.append(EventChange("raised", event))
        for key, event in sorted(self.open.items()):
            mid, vehicle_iri, cls = key
            reason: str | None = None
            if mid not in evaluated:
                if mid in self._finished:
                    continue
                reason = "mission over"
            elif mid in ended:
                reason = "mission over"
            elif cls != "VehicleUnableToFulfill" and (mid, vehicle_iri) not in live_vehicles:
                reason = "vehicle plan over"
            elif key in holding:
                continue
            cleared = replace(event, cleared=now)
            quads.append(_clear_quad(cleared))
            changes.append(EventChange("cleared", cleared, reason))
        # Events raised in an ended mission's last pass clear at once (the mission is over).
        for change in list(changes):
            if change.kind == "raised" and change.event.mission_id in ended:
                cleared = replace(change.event, cleared=now)
                quads.append(_clear_quad(cleared))
                changes.append(EventChange("cleared", cleared, "mission over"))
        if quads:
            self.graph.add(quads)
        for change in changes:
            if change.kind == "raised":
                self.open[change.event.key] = change.event
            else:
                self.open.pop(change.event.key, None)
        self._finished.update(ended)
        for mid in ended:  # never evaluated again: what was kept for it is dead weight
            self._forget(mid)
        self.timing.total_ms = (_time.perf_counter() - started) * 1000.0
        return changes

    def _timed(self, name: str, rows: list[Row], started: float) -> list[Row]:
        import time as _time

        self.timing.per_rule[name] = self.timing.per_rule.get(name, 0.0) + (
            (_time.perf_counter() - started) * 1000.0
        )
        return rows

    def _forget(self, mid: str) -> None:
        self._changes.forget(mid)
        for cache in (self._point, self._contact, self._tasks, self._reports):
            for key in [k for k in cache if k[0] == mid]:
                del cache[key]

    def _inner_box(self, mid: str) -> tuple[float, float, float, float]:
        """(south, north, west, east) of a box inside the mission's operating area: the area itself
        when it is the only one and a rectangle (the usual case), else an empty box. Vehicles in the
        box are surely inside, so ``positions`` need not return them (one row per vehicle otherwise)."""
        rows = self._select("operating-area", missionGraph=vocab.mission_graph(mid))
        if len(rows) != 1:
            return _NO_BOX
        area = _geometry(str(rows[0]["wkt"]))
        if area is None or area.geom_type != "Polygon" or not area.equals(area.envelope):
            return _NO_BOX
        west, south, east, north = area.bounds
        return (south, north, west, east)

    def _select(self, name: str, only: frozenset[str] | None = None, **params: object) -> list[Row]:
        """Rows of rule ``name``; with ``only``, for those vehicles alone (``?vehicle`` restricted)."""
        import time as _time

        started = _time.perf_counter()
        if not self.incremental:  # the full path, as before incremental rules
            return self._timed(name, run_select(self.graph, f"rules/{name}", **params), started)
        if only is not None and not only:
            return self._timed(name, [], started)
        text = bound_rule(name, tuple(sorted(params.items())))
        if only is None:
            return self._timed(name, self.graph.select(text), started)
        if 2 * len(only) <= self._fleet_size:
            return self._timed(name, self.graph.select(restricted(text, "vehicle", only)), started)
        # Most of the mission changed: a VALUES join of that many IRIs costs the store more than the
        # plain rule (bench_inference), so run it whole and keep the rows of the changed vehicles.
        rows = self.graph.select(text)
        return self._timed(name, [r for r in rows if str(r.get("vehicle")) in only], started)

    def _report_rules(
        self, scope: MissionScope, dirty: Dirty | None = None
    ) -> Iterable[tuple[tuple[str, str, str], _Finding]]:
        mid = scope.mission.mission_id
        only = None if dirty is None else dirty.reports
        if only is None or only:
            for iri in scope.vehicles if only is None else only:
                self._reports[(mid, iri)] = []
            mgraph = vocab.mission_graph(mid)
            for row in self._select("unable-to-fulfil", only, missionGraph=mgraph):
                if (key := (mid, str(row["vehicle"]))) in self._reports:
                    self._reports[key].append(row)
        for vehicle_iri in scope.vehicles:
            rows = self._reports.get((mid, vehicle_iri))
            if not rows:
                continue
            causes = [
                f"task failed: {r['action']}" if "action" in r else f"critical event {r['eventType']}"
                for r in rows
            ]
            yield (
                (mid, vehicle_iri, "VehicleUnableToFulfill"),
                _Finding("; ".join(causes), tuple(str(r["report"]) for r in rows)),
            )

    def _state_rules(
        self, scope: MissionScope, now: datetime, dirty: Dirty | None = None
    ) -> Iterable[tuple[tuple[str, str, str], _Finding]]:
        mid = scope.mission.mission_id
        mine = scope.vehicles
        only = None if dirty is None else dirty.vehicles
        if only is None or only:
            for iri in mine if only is None else only:
                self._point[(mid, iri)] = []
                self._contact[(mid, iri)] = []
            for found in self._point_rules(scope, only):
                self._point[(mid, found[0][1])].append(found)
            mgraph = vocab.mission_graph(mid)
            for row in self._select("last-contact", only, missionGraph=mgraph, fleetGraph=vocab.FLEET_GRAPH):
                if str(row["vehicle"]) in mine:
                    self._contact[(mid, str(row["vehicle"]))].append(row)
        for iri in mine:
            yield from self._point.get((mid, iri), ())
        yield from self._clock_rules(scope, now, dirty)

    def _point_rules(
        self, scope: MissionScope, only: frozenset[str] | None
    ) -> Iterable[tuple[tuple[str, str, str], _Finding]]:
        """The rules over each vehicle's current state alone (read again when it changed)."""
        cfg = self.config
        mid = scope.mission.mission_id
        mgraph = vocab.mission_graph(mid)
        fleet = vocab.FLEET_GRAPH
        mine = scope.vehicles

        for row in self._select(
            "low-battery", only, missionGraph=mgraph, fleetGraph=fleet, threshold=cfg.battery_threshold
        ):
            if str(row["vehicle"]) in mine:
                yield (
                    (mid, str(row["vehicle"]), "LowBattery"),
                    _Finding(
                        f"battery {_num(row['battery']):.1f} % below {_num(row['limit']):.1f} %",
                        (str(row["sv"]),),
                    ),
                )
        for row in self._select("depth-limit", only, missionGraph=mgraph, fleetGraph=fleet):
            if str(row["vehicle"]) in mine:
                yield (
                    (mid, str(row["vehicle"]), "DepthLimitExceeded"),
                    _Finding(
                        f"depth {_num(row['depth']):.1f} m beyond the maximum {_num(row['max']):.1f} m",
                        (str(row["sv"]),),
                    ),
                )
        for row in self._select(
            "plume",
            only,
            missionGraph=mgraph,
            fleetGraph=fleet,
            background=cfg.salinity_background,
            anomaly=cfg.salinity_anomaly,
        ):
            if str(row["vehicle"]) in mine:
                yield (
                    (mid, str(row["vehicle"]), "PlumeDetected"),
                    _Finding(
                        f"salinity {_num(row['salinity']):.2f} PSU against a background of "
                        f"{cfg.salinity_background:.2f} PSU",
                        (str(row["sv"]),),
                    ),
                )
        south, north, west, east = self._inner_box(mid) if self.incremental else _NO_BOX
        for row in self._select(
            "positions",
            only,
            missionGraph=mgraph,
            fleetGraph=fleet,
            innerSouth=south,
            innerNorth=north,
            innerWest=west,
            innerEast=east,
        ):
            vehicle_iri = str(row["vehicle"])
            area = _geometry(str(row["wkt"]))
            if vehicle_iri not in mine or area is None:
                continue
            lat, lon = _num(row["lat"]), _num(row["lon"])
            if not area.covers(Point(lon, lat)):  # WKT order is (lon lat)
                yield (
                    (mid, vehicle_iri, "OutOfOperatingArea"),
                    _Finding(
                        f"position ({lat:.5f}, {lon:.5f}) outside the operating area",
                        (str(row["sv"]), str(row["area"])),
                    ),
                )

    def _clock_rules(
        self, scope: MissionScope, now: datetime, dirty: Dirty | None
    ) -> Iterable[tuple[tuple[str, str, str], _Finding]]:
        """The rules that compare with the clock: tested at every evaluation, on inputs read again
        only when their vehicle (last contact) or mission (open tasks) changed."""
        cfg = self.config
        mid = scope.mission.mission_id
        mine = scope.vehicles
        for row in (r for iri in mine for r in self._contact.get((mid, iri), ())):
            vehicle_iri = str(row["vehicle"])
            timeout = _num(row["timeout"]) if "timeout" in row else cfg.contact_timeout
            if scope.heard is not None:
                last = scope.heard.get(vehicle_iri)
            else:
                last = min(_datetime(row["time"]), now) if "time" in row else None
            since = last if last is not None else self._since[mid]
            silent = (now - since).total_seconds()
            if silent > timeout:
                what = (
                    "nothing heard since the mission started"
                    if last is None
                    else "nothing heard since " + last.astimezone(UTC).isoformat()
                )
                yield (
                    (mid, vehicle_iri, "LostContact"),
                    _Finding(
                        f"{what} ({silent:.0f} s, timeout {timeout:.0f} s)",
                        (str(row["sv"]),) if "sv" in row else (),
                    ),
                )
        only = None if dirty is None else dirty.tasks
        if only is None or only:
            for iri in mine if only is None else only:
                self._tasks[(mid, iri)] = []
            for row in self._select("open-tasks", only, missionGraph=vocab.mission_graph(mid)):
                if (key := (mid, str(row["vehicle"]))) in self._tasks:
                    self._tasks[key].append((_datetime(row["sent"]), row))
        latest: dict[str, tuple[datetime, Row]] = {}
        for sent, row in (r for iri in mine for r in self._tasks.get((mid, iri), ())):
            seen = latest.get(str(row["action"]))
            if seen is None or sent > seen[0]:
                latest[str(row["action"])] = (sent, row)
        for _sent, row in latest.values():
            vehicle_iri = str(row["vehicle"])
            vv = mine.get(vehicle_iri)
            if vv is None:
                continue
            action = str(row["action"])
            cached = (mid, action)
            if cached not in self._expected:  # plan-derived: the same every evaluation
                self._expected[cached] = _expected_seconds(vv, action, scope.mission, cfg.default_speed)
            expected = self._expected[cached]
            if expected is None:
                continue
            limit = cfg.overdue_factor * expected + cfg.overdue_slack
            elapsed = (now - _datetime(row["sent"])).total_seconds()
            if elapsed > limit:
                yield (
                    (mid, vehicle_iri, "TaskOverdue"),
                    _Finding(
                        f"task {row['action']} running {elapsed:.0f} s, expected {expected:.0f} s "
                        f"(limit {limit:.0f} s)",
                        (str(row["dispatch"]),),
                    ),
                )


# ---------------------------------------------------------------------- graph terms
def _event_quads(event: InferredEvent, mission_iri: str) -> list[Quad]:
    g = vocab.mission_graph(event.mission_id)
    s = URIRef(event.iri)
    quads: list[Quad] = [
        (s, vocab.RDF.type, vocab.INFERRED_EVENT_CLASSES[event.cls], g),
        (s, vocab.aboutVehicle, URIRef(event.vehicle_iri), g),
        (s, vocab.inMission, URIRef(mission_iri), g),
        (s, vocab.time, Literal(event.time.astimezone(UTC)), g),
        (s, vocab.severity, Literal(event.severity), g),
        (s, vocab.description, Literal(event.description), g),
    ]
    quads.extend((s, vocab.PROV.wasDerivedFrom, URIRef(e), g) for e in event.evidence)
    return quads


def _clear_quad(event: InferredEvent) -> Quad:
    assert event.cleared is not None
    return (
        URIRef(event.iri),
        vocab.clearedAt,
        Literal(event.cleared.astimezone(UTC)),
        vocab.mission_graph(event.mission_id),
    )


# ---------------------------------------------------------------------- small predicates
def _num(term: Node) -> float:
    if isinstance(term, Literal):
        return float(term.toPython())
    raise ValueError(f"not a number: {term!r}")


def _datetime(term: Node) -> datetime:
    if isinstance(term, Literal):
        value = term.toPython()
        if isinstance(value, datetime):
            return value if value.tzinfo is not None else value.replace(tzinfo=UTC)
    raise ValueError(f"not a dateTime: {term!r}")


@lru_cache(maxsize=8192)
def _geometry(text: str) -> BaseGeometry | None:
    # Cached: every evaluation meets the same area and targets again (shapely geometries are immutable).
    try:
        return shapely_wkt.loads(text)
    except (ShapelyError, ValueError):
        return None


def _metres(a: BaseGeometry, b: BaseGeometry) -> float:
    """Distance in metres between two geometries in (lon lat) degrees, on a local equirectangular
    projection: exact enough for the few kilometres of a mission area."""
    pa, pb = a.centroid, b.centroid
    lat0 = math.radians((pa.y + pb.y) / 2)
    dx = math.radians(pb.x - pa.x) * math.cos(lat0)
    dy = math.radians(pb.y - pa.y)
    return _EARTH_RADIUS_M * math.hypot(dx, dy)


def _path_metres(geom: BaseGeometry) -> float:
    """Length in metres of an area's boundary (a survey covers at least that), 0 for a point."""
    if geom.geom_type in ("Point", "MultiPoint"):
        return 0.0
    boundary = geom.boundary if geom.geom_type.endswith("Polygon") else geom
    coords = list(boundary.coords) if hasattr(boundary, "coords") else []
    total = 0.0
    for (x1, y1), (x2, y2) in itertools.pairwise(coords):
        total += _metres(Point(x1, y1), Point(x2, y2))
    return total


def _expected_seconds(
    vv: VirtualVehicle, action: str, mission: Mission, default_speed: float
) -> float | None:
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
    target = _geometry(target_text)
    start_text: object = None
    for previous in reversed(tasks[:index]):
        if isinstance(previous.params.get("target"), str):
            start_text = previous.params["target"]
            break
    if start_text is None:
        start_text = mission.reference_wkt
    start = _geometry(start_text) if isinstance(start_text, str) else None
    if target is None or start is None:
        return None
    speed = task.params.get("speed")
    v = float(speed) if isinstance(speed, (int, float)) and speed > 0 else default_speed
    return (_metres(start, target) + _path_metres(target)) / v
