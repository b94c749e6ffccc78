"""A task of the manager's protocol → the MAVLink mission items that carry it out.

The mapping (docs/bridges.md, "Tasks → mission items"):

- ``GOTO_WAYPOINT``, ``TRANSIT``, ``FOLLOW_ROW``: one ``MAV_CMD_NAV_WAYPOINT`` per point of the
  target (a POINT is one, a LINESTRING's vertices in order, any other geometry its centroid);
- ``HOVER``: ``MAV_CMD_NAV_LOITER_TIME`` at the target for the configured hold time (no target: where
  the vehicle is, latitude/longitude 0 as ArduPilot reads it);
- ``SURVEY``: only for a vehicle described as planning onboard: a lawn-mower of
  ``MAV_CMD_NAV_WAYPOINT`` over the target polygon; else refused (the manager should have given
  the vehicle the low-level tasks);
- ``speed`` → a ``MAV_CMD_DO_CHANGE_SPEED`` item first (ground speed, m/s);
- ``depth`` → a negative altitude in ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` for an AUV (a surface
  vehicle stays at 0); ``altitude`` (above the seabed) without ``depth`` → the terrain frame
  ``MAV_FRAME_GLOBAL_TERRAIN_ALT_INT``.

:func:`items_for_task` raises :class:`TaskRefused` with the reason the bridge reports in FAILED.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2
from shapely import wkt as shapely_wkt
from shapely.errors import ShapelyError
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry

from mtrr_kg.model import Task
from mtrr_kg.sim.geo import LocalFrame, lawn_mower

#: Task types the bridge can carry out (SURVEY only with onboard planning).
MAPPED_TYPES = ("GOTO_WAYPOINT", "TRANSIT", "FOLLOW_ROW", "HOVER", "SURVEY")
MAX_ITEMS = 1000


class TaskRefused(Exception):
    """A task the bridge cannot turn into mission items; the message is the FAILED report's reason."""


@dataclass(frozen=True)
class MissionItem:
    """One mission item, before it has a sequence number. ``lat``/``lon`` in degrees."""

    command: int
    frame: int = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat: float = 0.0
    lon: float = 0.0
    z: float = 0.0

    @property
    def is_nav(self) -> bool:
        """A NAV command: one the vehicle *reaches* (MISSION_ITEM_REACHED), not a DO command."""
        return bool(self.command < mavlink2.MAV_CMD_NAV_LAST)

    def encode(
        self, mav: mavlink2.MAVLink, target_system: int, target_component: int, seq: int
    ) -> mavlink2.MAVLink_mission_item_int_message:
        """The MISSION_ITEM_INT carrying this item as item ``seq``."""
        return mav.mission_item_int_encode(
            target_system,
            target_component,
            seq,
            self.frame,
            self.command,
            0,
            1,
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            round(self.lat * 1e7),
            round(self.lon * 1e7),
            self.z,
            mavlink2.MAV_MISSION_TYPE_MISSION,
        )


def item_of_message(msg: Any) -> MissionItem:
    """The item a MISSION_ITEM_INT carries (the vehicle side)."""
    return MissionItem(
        command=int(msg.command),
        frame=int(msg.frame),
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        lat=msg.x / 1e7,
        lon=msg.y / 1e7,
        z=float(msg.z),
    )


def placeholder_home() -> MissionItem:
    """Item 0 for ArduPilot, which keeps it for the home position and does not execute it."""
    return MissionItem(mavlink2.MAV_CMD_NAV_WAYPOINT)


def _points(geom: BaseGeometry) -> list[tuple[float, float]]:
    """(lat, lon) points of a target geometry, in order."""
    if isinstance(geom, Point):
        return [(geom.y, geom.x)]
    if isinstance(geom, LineString):
        return [(y, x) for x, y in geom.coords]
    c = geom.centroid
    return [(c.y, c.x)]


def _geometry(task: Task) -> BaseGeometry | None:
    target = task.params.get("target")
    if target is None:
        return None
    try:
        geom: BaseGeometry = shapely_wkt.loads(str(target))
    except (ShapelyError, ValueError):
        raise TaskRefused(f"task {task.task}: target {str(target)[:80]!r} is not WKT") from None
    if geom.is_empty:
        raise TaskRefused(f"task {task.task}: the target geometry is empty")
    return geom


def _vertical(task: Task, kind: str) -> tuple[int, float]:
    """(frame, z) for the task's depth or altitude."""
    params: Mapping[str, Any] = task.params
    if kind == "USV":
        return mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0.0
    if params.get("depth") is not None:
        return mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -float(params["depth"])
    if params.get("altitude") is not None:
        return mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, float(params["altitude"])
    return mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0.0


def items_for_task(
    task: Task,
    *,
    kind: str,
    onboard_planning: bool,
    hover_seconds: float = 30.0,
    survey_spacing: float = 50.0,
) -> list[MissionItem]:
    """The mission items for ``task`` on a vehicle of class ``kind`` (``AUV`` or ``USV``).

    Raises:
        TaskRefused: a task type without a mapping, a SURVEY for a vehicle that does not plan
            onboard, a target that is not WKT or out of range, or a task needing a target without one.
    """
    if task.type not in MAPPED_TYPES:
        raise TaskRefused(
            f"task {task.task}: type {task.type} has no MAVLink mapping (mapped: {', '.join(MAPPED_TYPES)})"
        )
    if task.type == "SURVEY" and not onboard_planning:
        raise TaskRefused(
            f"task {task.task}: SURVEY needs a vehicle described with mtrr:OnboardPlanning; this one "
            "takes low-level tasks (GOTO_WAYPOINT, HOVER, FOLLOW_ROW)"
        )
    geom = _geometry(task)
    frame, z = _vertical(task, kind)
    items: list[MissionItem] = []
    speed = task.params.get("speed")
    if speed is not None:
        # param1 1 = ground speed; param3 -1 = leave the throttle alone.
        items.append(
            MissionItem(mavlink2.MAV_CMD_DO_CHANGE_SPEED, mavlink2.MAV_FRAME_MISSION, 1.0, float(speed), -1.0)
        )
    if geom is None:
        if task.type != "HOVER":
            raise TaskRefused(f"task {task.task}: {task.type} needs a target")
        items.append(MissionItem(mavlink2.MAV_CMD_NAV_LOITER_TIME, frame, float(hover_seconds), z=z))
        return items
    if task.type == "SURVEY":
        if not isinstance(geom, Polygon):
            raise TaskRefused(f"task {task.task}: a SURVEY target must be a POLYGON, not {geom.geom_type}")
        c = geom.centroid
        local = LocalFrame(c.y, c.x)
        points = [local.to_geo(e, n) for e, n in lawn_mower(local, geom, survey_spacing)]
    else:
        points = _points(geom)
    for lat, lon in points:
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise TaskRefused(f"task {task.task}: target point ({lon} {lat}) is not a longitude/latitude")
    if task.type == "HOVER":
        lat, lon = points[-1]
        items.append(
            MissionItem(mavlink2.MAV_CMD_NAV_LOITER_TIME, frame, float(hover_seconds), lat=lat, lon=lon, z=z)
        )
    else:
        items += [
            MissionItem(mavlink2.MAV_CMD_NAV_WAYPOINT, frame, lat=lat, lon=lon, z=z) for lat, lon in points
        ]
    if len(items) > MAX_ITEMS:
        raise TaskRefused(f"task {task.task}: {len(items)} mission items, more than {MAX_ITEMS}")
    return items
