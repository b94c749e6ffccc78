"""One simulated vehicle: simple kinematics, a battery, a task queue, and the reports it would send.

A :class:`SimVehicle` knows nothing about transports: :meth:`receive_tasks` and :meth:`receive_control`
feed it, :meth:`advance` moves it on by some simulated seconds and returns the task status reports it
produces, and :meth:`state_vector` samples its state. :class:`mtrr_kg.sim.fleet.SimFleet` wires vehicles
to a transport and adds faults.

Kinematics: the vehicle heads straight for its current waypoint at the task's speed (else its cruise
speed), and changes depth at most ``VERTICAL_SPEED`` m/s toward the task depth (clamped to its max
depth; a USV stays at 0). Waypoints come from the task target (WKT): a POINT is one waypoint; a
polygon's centroid is one waypoint, except for SURVEY, which follows a lawn-mower pattern over the
polygon's bounding box (lanes ``SURVEY_SPACING_M`` apart, kept inside the polygon). A HOVER holds its
position for its ``duration`` parameter, else ``HOVER_SECONDS``, after reaching its target. A task
without a target completes where the vehicle is (a HOVER still holds).

Reports: RUNNING with progress 0 when a task starts, RUNNING at each 25 % of progress, COMPLETED with
progress 100 at the end. ABORT stops the vehicle and reports ABORTED for the current task; the queue is
emptied. A task already received (same mission and task IRI) is ignored: the link may repeat messages.

Battery: it drains with time and speed. At its reserve (``reserve``, default ``BATTERY_RESERVE`` %)
the vehicle gives up: its current task is reported FAILED, its queue is emptied, every task it is
sent afterwards fails at once, and it heads back to the frame's origin at the surface (the fleet
sends a critical ``BATTERY_RESERVE`` event saying so, just before the FAILED report).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import datetime

from shapely import wkt as shapely_wkt
from shapely.errors import ShapelyError
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from mtrr_kg.model import StateVector, Task, TaskStatus, TaskStatusReport, Vehicle
from mtrr_kg.sim.geo import LocalFrame, heading_deg, lawn_mower
from mtrr_kg.sim.plume import GaussianPlume

VERTICAL_SPEED = 0.5  # m/s
HOVER_SECONDS = 30.0
SURVEY_SPACING_M = 50.0
SEABED_DEPTH_M = 120.0  # flat seabed, for the altitude field
PROGRESS_STEP = 25.0

CRUISE_SPEED = {"AUV": 1.5, "USV": 2.5}
MAX_SPEED = {"AUV": 3.0, "USV": 6.0}
HOTEL_DRAIN = 0.01  # % of battery per second, whatever the speed
PROPULSION_DRAIN = 0.004  # % per second per (m/s)²
BATTERY_RESERVE = 10.0  # % kept to come home: below it the vehicle abandons its work


class TaskFailure(Exception):
    """A task target the vehicle cannot interpret (bad WKT); the vehicle reports the task FAILED."""


@dataclass
class _ActiveTask:
    task: Task
    waypoints: list[tuple[float, float]]  # local metres
    path_length: float
    travelled: float = 0.0
    hold_left: float = 0.0
    last_progress_report: float = -1.0
    fail_at: float | None = None  # progress (0..100) at which a fault makes the task fail


@dataclass
class SimVehicle:
    """A simulated AUV or USV at ``(lat, lon, depth)`` in the local ``frame``."""

    codename: str
    kind: str
    frame: LocalFrame
    east: float = 0.0
    north: float = 0.0
    depth: float = 0.0
    max_depth: float | None = None
    battery: float = 100.0
    heading: float = 0.0
    speed: float = 0.0
    queue: deque[Task] = field(default_factory=deque)
    current: _ActiveTask | None = None
    seen_tasks: set[tuple[str, str]] = field(default_factory=set)
    #: Every task received, in arrival order (mission, task IRI), duplicates excluded.
    received: list[tuple[str, str]] = field(default_factory=list)
    reserve: float = BATTERY_RESERVE
    #: At its battery reserve: it works no more and heads home at the surface.
    returning: bool = False
    #: Why it gave up, once, for the fleet to report (taken by :meth:`take_reserve_notice`).
    reserve_notice: str | None = None

    @classmethod
    def from_record(
        cls, vehicle: Vehicle, frame: LocalFrame, *, east: float = 0.0, north: float = 0.0
    ) -> SimVehicle:
        """A simulated vehicle for a fleet record (``kind`` "USV" keeps it at the surface)."""
        return cls(vehicle.codename, vehicle.kind, frame, east, north, 0.0, vehicle.max_depth)

    # --- position --------------------------------------------------------------------------------

    @property
    def lat(self) -> float:
        return self.frame.to_geo(self.east, self.north)[0]

    @property
    def lon(self) -> float:
        return self.frame.to_geo(self.east, self.north)[1]

    @property
    def is_surface(self) -> bool:
        return self.kind == "USV"

    @property
    def busy(self) -> bool:
        return self.current is not None or bool(self.queue)

    # --- inputs ----------------------------------------------------------------------------------

    def receive_tasks(self, tasks: Iterable[Task], *, full_plan: bool) -> list[Task]:
        """Queue new tasks (a full plan replaces what is still queued); returns those accepted."""
        accepted = []
        for task in sorted(tasks, key=lambda t: t.seq) if full_plan else tasks:
            key = (task.mission_id, task.task)
            if key in self.seen_tasks:
                continue
            self.seen_tasks.add(key)
            self.received.append(key)
            accepted.append(task)
        if full_plan:
            self.queue.clear()
        self.queue.extend(accepted)
        return accepted

    def abort(self, now: datetime, mission: str | None, msg_id: str) -> list[TaskStatusReport]:
        """Stop; report ABORTED for the current task of ``mission`` (any mission if None)."""
        reports = []
        cur = self.current
        if cur is not None and (mission is None or cur.task.mission_id == mission):
            reports.append(self._report(cur.task, TaskStatus.ABORTED, now, msg_id, self._progress(cur)))
            self.current = None
        self.queue = deque(t for t in self.queue if mission is not None and t.mission_id != mission)
        self.speed = 0.0
        return reports

    # --- simulation ------------------------------------------------------------------------------

    def advance(
        self, dt: float, now: datetime, next_msg_id: Iterable[str], *, fail_next: bool = False
    ) -> list[TaskStatusReport]:
        """Move on by ``dt`` simulated seconds; returns the status reports produced.

        ``next_msg_id`` yields fresh message ids. ``fail_next`` marks the task started in this call
        (if any) to fail half-way (fault injection).
        """
        ids = iter(next_msg_id)
        reports: list[TaskStatusReport] = []
        if self.returning:
            return self._return_home(dt, now, ids)
        if self.current is None and self.queue:
            task = self.queue.popleft()
            try:
                self.current = self._start(task)
            except TaskFailure:
                reports.append(self._report(task, TaskStatus.FAILED, now, next(ids), 0.0))
                return reports
            if fail_next:
                self.current.fail_at = 50.0
            reports.append(self._report(task, TaskStatus.RUNNING, now, next(ids), 0.0))
            self.current.last_progress_report = 0.0
        self._drain(dt)
        if self.battery <= self.reserve:
            return reports + self._give_up(now, ids)
        cur = self.current
        if cur is None:
            self.speed = 0.0
            return reports
        self._move(cur, dt)
        progress = self._progress(cur)
        if cur.fail_at is not None and progress >= cur.fail_at:
            reports.append(self._report(cur.task, TaskStatus.FAILED, now, next(ids), progress))
            self.current = None
            self.speed = 0.0
            return reports
        if self._finished(cur):
            reports.append(self._report(cur.task, TaskStatus.COMPLETED, now, next(ids), 100.0))
            self.current = None
            return reports
        step = math.floor(progress / PROGRESS_STEP) * PROGRESS_STEP
        if 0 < step < 100 and step > cur.last_progress_report:
            cur.last_progress_report = step
            reports.append(self._report(cur.task, TaskStatus.RUNNING, now, next(ids), step))
        return reports

    def take_reserve_notice(self) -> str | None:
        """Why the vehicle gave up at its battery reserve, once (then None)."""
        notice, self.reserve_notice = self.reserve_notice, None
        return notice

    def _give_up(self, now: datetime, ids: Iterable[str]) -> list[TaskStatusReport]:
        """At the reserve: the current task FAILED, the queue dropped, homeward from now on."""
        self.returning = True
        cur = self.current
        what = f"task {cur.task.task} FAILED, " if cur is not None else ""
        self.reserve_notice = (
            f"battery at {self.battery:.1f} %, its reserve of {self.reserve:g} %: {what}"
            "returning to the surface and home"
        )
        reports = []
        if cur is not None:
            progress = self._progress(cur)
            reports.append(self._report(cur.task, TaskStatus.FAILED, now, next(iter(ids)), progress))
            self.current = None
        return reports + self._return_home(0.0, now, ids)

    def _return_home(self, dt: float, now: datetime, ids: Iterable[str]) -> list[TaskStatusReport]:
        """Homeward at the surface; whatever is queued (or sent since) fails at once."""
        it = iter(ids)
        reports = [self._report(t, TaskStatus.FAILED, now, next(it), 0.0) for t in self.queue]
        self.queue.clear()
        self._drain(dt)
        self.depth = max(0.0, self.depth - VERTICAL_SPEED * dt)
        speed = min(CRUISE_SPEED.get(self.kind, 1.5), MAX_SPEED.get(self.kind, 3.0))
        dist = math.hypot(self.east, self.north)
        step = min(dist, speed * dt)
        if dist > 1e-9 and step > 0:
            self.heading = heading_deg(-self.east, -self.north)
            self.east -= self.east / dist * step
            self.north -= self.north / dist * step
        self.speed = step / dt if dt > 0 else 0.0
        return reports

    def state_vector(self, now: datetime, msg_id: str, plume: GaussianPlume | None) -> StateVector:
        """The vehicle's state now; salinity and temperature from ``plume`` when given."""
        lat, lon = self.frame.to_geo(self.east, self.north)
        return StateVector(
            vehicle=self.codename,
            time=now,
            lat=lat,
            lon=lon,
            depth=round(self.depth, 3),
            altitude=0.0 if self.is_surface else round(SEABED_DEPTH_M - self.depth, 3),
            speed=round(self.speed, 3),
            heading=round(self.heading, 2) % 360.0,
            msg_id=msg_id,
            battery=round(self.battery, 2),
            salinity=None if plume is None else round(plume.salinity(lat, lon, self.depth), 4),
            temperature=None if plume is None else round(plume.temperature(lat, lon, self.depth), 3),
        )

    # --- internals -------------------------------------------------------------------------------

    def _report(
        self, task: Task, status: TaskStatus, now: datetime, msg_id: str, progress: float
    ) -> TaskStatusReport:
        return TaskStatusReport(
            vehicle=self.codename,
            mission=task.mission_id,
            task=task.task,
            status=status,
            time=now,
            msg_id=msg_id,
            progress=round(min(max(progress, 0.0), 100.0), 1),
        )

    def _start(self, task: Task) -> _ActiveTask:
        waypoints = self._waypoints(task)
        length, here = 0.0, (self.east, self.north)
        for wp in waypoints:
            length += math.dist(here, wp)
            here = wp
        # A HOVER holds for its planned duration (mtrr:duration), else for the simulator's default.
        hold = float(task.params.get("duration", HOVER_SECONDS)) if task.type == "HOVER" else 0.0
        return _ActiveTask(task, waypoints, length, hold_left=hold)

    def _waypoints(self, task: Task) -> list[tuple[float, float]]:
        target = task.params.get("target")
        if target is None:
            return []
        try:
            geom: BaseGeometry = shapely_wkt.loads(str(target))
        except (ShapelyError, ValueError) as exc:
            raise TaskFailure(f"task {task.task}: target is not WKT: {exc}") from None
        if geom.is_empty:
            raise TaskFailure(f"task {task.task}: empty target geometry")
        if isinstance(geom, Point):
            return [self.frame.to_local(geom.y, geom.x)]
        if task.type == "SURVEY" and isinstance(geom, Polygon):
            return self._lawn_mower(geom)
        c = geom.centroid
        return [self.frame.to_local(c.y, c.x)]

    def _lawn_mower(self, polygon: Polygon) -> list[tuple[float, float]]:
        return lawn_mower(self.frame, polygon, SURVEY_SPACING_M)

    def _target_depth(self, task: Task) -> float:
        if self.is_surface:
            return 0.0
        depth = task.params.get("depth")
        if depth is None and task.params.get("altitude") is not None:
            depth = SEABED_DEPTH_M - float(task.params["altitude"])
        target = float(depth) if depth is not None else self.depth
        limit = self.max_depth if self.max_depth is not None else SEABED_DEPTH_M
        return min(max(target, 0.0), limit)

    def _move(self, cur: _ActiveTask, dt: float) -> None:
        goal_depth = self._target_depth(cur.task)
        dz = goal_depth - self.depth
        self.depth += max(-VERTICAL_SPEED * dt, min(VERTICAL_SPEED * dt, dz))
        cruise = float(cur.task.params.get("speed") or CRUISE_SPEED.get(self.kind, 1.5))
        cruise = min(cruise, MAX_SPEED.get(self.kind, 3.0))
        budget = cruise * dt
        moved = 0.0
        while cur.waypoints and budget > 0:
            wx, wy = cur.waypoints[0]
            de, dn = wx - self.east, wy - self.north
            dist = math.hypot(de, dn)
            if dist > 1e-9:
                self.heading = heading_deg(de, dn)
            if dist <= budget:
                self.east, self.north = wx, wy
                budget -= dist
                moved += dist
                cur.waypoints.pop(0)
            else:
                self.east += de / dist * budget
                self.north += dn / dist * budget
                moved += budget
                budget = 0.0
        cur.travelled += moved
        self.speed = moved / dt if dt > 0 else 0.0
        if not cur.waypoints and cur.hold_left > 0:
            cur.hold_left -= dt - (moved / cruise if cruise > 0 else 0.0)

    def _finished(self, cur: _ActiveTask) -> bool:
        """At the last waypoint, at the task depth, and done holding."""
        at_depth = abs(self._target_depth(cur.task) - self.depth) < 0.01
        return not cur.waypoints and cur.hold_left <= 0 and at_depth

    def _progress(self, cur: _ActiveTask) -> float:
        if cur.path_length > 0:
            return min(99.9 if not self._finished(cur) else 100.0, 100.0 * cur.travelled / cur.path_length)
        return 100.0 if self._finished(cur) else 0.0

    def _drain(self, dt: float) -> None:
        self.battery = max(0.0, self.battery - dt * (HOTEL_DRAIN + PROPULSION_DRAIN * self.speed**2))
