"""The inference engine: evaluates the rules per mission and keeps the open events.

See :mod:`mtrr_kg.inference` for the rules, the open-event state and the graph layout.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import Literal

from shapely.geometry import Point

from mtrr_kg import vocab
from mtrr_kg.inference.events import (
    SEVERITY,
    EventChange,
    Finding,
    InferenceConfig,
    InferredEvent,
    MissionScope,
    clear_quad,
    event_quads,
)
from mtrr_kg.inference.measures import date_time, expected_seconds, geometry, number
from mtrr_kg.queries import run_select
from mtrr_kg.rule_changes import ChangeTracker, Dirty, bound_rule, restricted
from mtrr_kg.store.base import GraphStore, Quad, Row

_NO_BOX = (1.0, 0.0, 1.0, 0.0)  # south > north: an empty box, every position is returned


@dataclass
class _Timing:
    """Milliseconds spent by the last evaluation, per rule."""

    per_rule: dict[str, float] = field(default_factory=dict)
    total_ms: float = 0.0


@dataclass
class _Pass:
    """What one evaluation saw: conditions holding, missions evaluated (and ended), vehicles still
    running a plan, codenames and mission IRIs."""

    holding: dict[tuple[str, str, str], Finding] = field(default_factory=dict)
    evaluated: set[str] = field(default_factory=set)
    codenames: dict[str, str] = field(default_factory=dict)
    live_vehicles: set[tuple[str, str]] = field(default_factory=set)
    mission_iris: dict[str, str] = field(default_factory=dict)
    ended: list[str] = field(default_factory=list)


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
        self._point: dict[tuple[str, str], list[tuple[tuple[str, str, str], Finding]]] = {}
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
                time=date_time(row["time"]),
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
        seen = _Pass()
        for scope in scopes:
            self._run_rules(seen, scope, now, changed)
        changes: list[EventChange] = []
        quads: list[Quad] = []
        self._raise(seen, now, changes, quads)
        self._clear(seen, now, changes, quads)
        if quads:
            self.graph.add(quads)
        for change in changes:
            if change.kind == "raised":
                self.open[change.event.key] = change.event
            else:
                self.open.pop(change.event.key, None)
        self._finished.update(seen.ended)
        for mid in seen.ended:  # never evaluated again: what was kept for it is dead weight
            self._forget(mid)
        self.timing.total_ms = (_time.perf_counter() - started) * 1000.0
        return changes

    def _run_rules(self, seen: _Pass, scope: MissionScope, now: datetime, changed: frozenset[str]) -> None:
        """Run the rules of one mission (none once it was seen ended) and note what they found."""
        mid = scope.mission.mission_id
        if mid in self._finished:
            return
        seen.evaluated.add(mid)
        seen.mission_iris[mid] = scope.mission.iri
        self._since.setdefault(mid, now)
        for iri, vv in scope.vehicles.items():
            seen.codenames[iri] = vv.codename
            if scope.active and not vv.finished:
                seen.live_vehicles.add((mid, iri))
        self._fleet_size = len(scope.vehicles)
        dirty = (
            self._changes.dirty(mid, scope.vehicles, scope.heard, now, changed) if self.incremental else None
        )
        for found, finding in self._report_rules(scope, dirty):
            seen.holding[found] = finding
        if scope.active:
            for found, finding in self._state_rules(scope, now, dirty):
                seen.holding[found] = finding
        else:
            seen.ended.append(mid)

    def _raise(self, seen: _Pass, now: datetime, changes: list[EventChange], quads: list[Quad]) -> None:
        """An event for each condition found holding that is not open yet and is news."""
        for key in sorted(seen.holding):
            mid, vehicle_iri, cls = key
            if key in self.open:
                continue
            if cls != "VehicleUnableToFulfill" and (mid, vehicle_iri) not in seen.live_vehicles:
                continue  # a state condition of a vehicle whose plan is over is not news
            finding = seen.holding[key]
            codename = seen.codenames.get(vehicle_iri, vehicle_iri)
            event = InferredEvent(
                iri=str(vocab.data_iri("inferred", mid, codename, cls, now.isoformat())),
                cls=cls,
                mission_id=mid,
                vehicle_iri=vehicle_iri,
                vehicle=codename,
                time=now,
                severity=SEVERITY[cls],
                description=finding.description,
                evidence=finding.evidence,
            )
            quads.extend(event_quads(event, seen.mission_iris[mid]))
            changes.append(EventChange("raised", event))

    def _clear(self, seen: _Pass, now: datetime, changes: list[EventChange], quads: list[Quad]) -> None:
        """A clearing for each open event whose condition stopped or whose plan or mission is over;
        events raised in an ended mission's last pass clear at once (the mission is over)."""
        for key, event in sorted(self.open.items()):
            reason = self._clearing_reason(seen, key)
            if reason is False:
                continue
            cleared = replace(event, cleared=now)
            quads.append(clear_quad(cleared))
            changes.append(EventChange("cleared", cleared, reason))
        for change in list(changes):
            if change.kind == "raised" and change.event.mission_id in seen.ended:
                cleared = replace(change.event, cleared=now)
                quads.append(clear_quad(cleared))
                changes.append(EventChange("cleared", cleared, "mission over"))

    def _clearing_reason(self, seen: _Pass, key: tuple[str, str, str]) -> str | Literal[False] | None:
        """Why open event ``key`` clears (None: its condition stopped), or False when it stays open."""
        mid, vehicle_iri, cls = key
        if mid not in seen.evaluated:
            return False if mid in self._finished else "mission over"
        if mid in seen.ended:
            return "mission over"
        if cls != "VehicleUnableToFulfill" and (mid, vehicle_iri) not in seen.live_vehicles:
            return "vehicle plan over"
        if key in seen.holding:
            return False
        return None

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
        area = geometry(str(rows[0]["wkt"]))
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
    ) -> Iterable[tuple[tuple[str, str, str], Finding]]:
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
                Finding("; ".join(causes), tuple(str(r["report"]) for r in rows)),
            )

    def _state_rules(
        self, scope: MissionScope, now: datetime, dirty: Dirty | None = None
    ) -> Iterable[tuple[tuple[str, str, str], Finding]]:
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
    ) -> Iterable[tuple[tuple[str, str, str], Finding]]:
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
                    Finding(
                        f"battery {number(row['battery']):.1f} % below {number(row['limit']):.1f} %",
                        (str(row["sv"]),),
                    ),
                )
        for row in self._select("depth-limit", only, missionGraph=mgraph, fleetGraph=fleet):
            if str(row["vehicle"]) in mine:
                yield (
                    (mid, str(row["vehicle"]), "DepthLimitExceeded"),
                    Finding(
                        f"depth {number(row['depth']):.1f} m beyond the maximum {number(row['max']):.1f} m",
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
                    Finding(
                        f"salinity {number(row['salinity']):.2f} PSU against a background of "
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
            area = geometry(str(row["wkt"]))
            if vehicle_iri not in mine or area is None:
                continue
            lat, lon = number(row["lat"]), number(row["lon"])
            if not area.covers(Point(lon, lat)):  # WKT order is (lon lat)
                yield (
                    (mid, vehicle_iri, "OutOfOperatingArea"),
                    Finding(
                        f"position ({lat:.5f}, {lon:.5f}) outside the operating area",
                        (str(row["sv"]), str(row["area"])),
                    ),
                )

    def _clock_rules(
        self, scope: MissionScope, now: datetime, dirty: Dirty | None
    ) -> Iterable[tuple[tuple[str, str, str], Finding]]:
        """The rules that compare with the clock: tested at every evaluation, on inputs read again
        only when their vehicle (last contact) or mission (open tasks) changed."""
        yield from self._lost_contact(scope, now)
        yield from self._overdue(scope, now, dirty)

    def _lost_contact(
        self, scope: MissionScope, now: datetime
    ) -> Iterable[tuple[tuple[str, str, str], Finding]]:
        """LostContact: silence since the last arrival (or state vector, or mission start) beyond the
        vehicle's timeout."""
        cfg = self.config
        mid = scope.mission.mission_id
        mine = scope.vehicles
        for row in (r for iri in mine for r in self._contact.get((mid, iri), ())):
            vehicle_iri = str(row["vehicle"])
            timeout = number(row["timeout"]) if "timeout" in row else cfg.contact_timeout
            if scope.heard is not None:
                last = scope.heard.get(vehicle_iri)
            else:
                last = min(date_time(row["time"]), now) if "time" in row else None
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
                    Finding(
                        f"{what} ({silent:.0f} s, timeout {timeout:.0f} s)",
                        (str(row["sv"]),) if "sv" in row else (),
                    ),
                )

    def _overdue(
        self, scope: MissionScope, now: datetime, dirty: Dirty | None
    ) -> Iterable[tuple[tuple[str, str, str], Finding]]:
        """TaskOverdue: the latest dispatch of each open action running past ``factor × expected +
        slack`` seconds."""
        cfg = self.config
        mid = scope.mission.mission_id
        mine = scope.vehicles
        only = None if dirty is None else dirty.tasks
        if only is None or only:
            for iri in mine if only is None else only:
                self._tasks[(mid, iri)] = []
            for row in self._select("open-tasks", only, missionGraph=vocab.mission_graph(mid)):
                if (key := (mid, str(row["vehicle"]))) in self._tasks:
                    self._tasks[key].append((date_time(row["sent"]), row))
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
                self._expected[cached] = expected_seconds(vv, action, scope.mission, cfg.default_speed)
            expected = self._expected[cached]
            if expected is None:
                continue
            limit = cfg.overdue_factor * expected + cfg.overdue_slack
            elapsed = (now - date_time(row["sent"])).total_seconds()
            if elapsed > limit:
                yield (
                    (mid, vehicle_iri, "TaskOverdue"),
                    Finding(
                        f"task {row['action']} running {elapsed:.0f} s, expected {expected:.0f} s "
                        f"(limit {limit:.0f} s)",
                        (str(row["dispatch"]),),
                    ),
                )
