"""A vehicle's plan written as a QGroundControl ``.plan`` (the inverse of :mod:`.qgc`'s reader).

The mapping is documented in ``docs/interchange.md`` (Export).
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from typing import Any

from shapely.geometry import MultiPoint, Polygon

from mtrr_kg.interchange.common import Leg, Step
from mtrr_kg.interchange.geodesy import Position, bearing_deg
from mtrr_kg.interchange.planread import VehiclePlan
from mtrr_kg.interchange.qgc import MAV_TYPE_SUBMARINE, MAV_TYPE_SURFACE_BOAT, MISSION_FRAME

__all__ = ["export_qgc"]


class _Writer:
    def __init__(self, submarine: bool) -> None:
        self.submarine = submarine
        self.jump = 0
        self.speed: float | None = None

    def _item(self, command: int, frame: int, params: list[Any]) -> dict[str, Any]:
        self.jump += 1
        item: dict[str, Any] = {
            "autoContinue": True,
            "command": command,
            "doJumpId": self.jump,
            "frame": frame,
            "params": params,
            "type": "SimpleItem",
        }
        if frame != MISSION_FRAME:
            item.update(
                {"AMSLAltAboveTerrain": None, "Altitude": params[6], "AltitudeMode": 1 if frame == 3 else 3}
            )
        return item

    def speed_items(self, speed: float | None) -> list[dict[str, Any]]:
        if speed == self.speed:
            return []
        self.speed = speed
        return [self._item(178, MISSION_FRAME, [1, speed if speed is not None else -2, -1, 0, 0, 0, 0])]

    def step(self, step: Step) -> list[dict[str, Any]]:
        frame, alt = 3, 0.0
        if self.submarine:
            if step.depth is not None:
                alt = -step.depth + 0.0
            elif step.altitude is not None:
                frame, alt = 10, step.altitude
        if step.task == "HOVER":
            command = 19 if step.duration is not None else 17
            first = step.duration if step.duration is not None else 0
        else:
            command, first = 16, 0
        return [
            *self.speed_items(step.speed),
            self._item(command, frame, [first, 0, 0, None, step.at.lat, step.at.lon, alt]),
        ]


def _survey_area(leg: Leg) -> tuple[Position, ...] | None:
    if leg.area is not None:
        return leg.area
    hull = MultiPoint([(s.at.lon, s.at.lat) for s in leg.steps]).convex_hull
    if not isinstance(hull, Polygon):
        return None
    return tuple(Position(lat=y, lon=x) for x, y in list(hull.exterior.coords)[:-1])


def _survey_angle(steps: Sequence[Step]) -> float:
    for prev, step in itertools.pairwise(steps):
        if step.task == "FOLLOW_ROW" and prev.at != step.at:
            return bearing_deg(prev.at, step.at)
    return 0.0


def export_qgc(plan: VehiclePlan) -> tuple[str, list[str]]:
    """A QGroundControl ``.plan`` (JSON text) of one vehicle's plan, and notes on what changed.

    Each leg's steps become mission items (GOTO_WAYPOINT and FOLLOW_ROW → MAV_CMD_NAV_WAYPOINT, HOVER →
    MAV_CMD_NAV_LOITER_TIME, or LOITER_UNLIM without a duration); speed changes become
    MAV_CMD_DO_CHANGE_SPEED; a SURVEY becomes a survey complex item over its polygon (or the convex
    hull of its steps) holding its steps as items, so :func:`read_qgc` gives the same actions back.
    """
    # The fleet says which kind; a plan without it is a submarine's when it asks for any depth.
    has_depth = any(s.depth is not None or s.altitude is not None for leg in plan.legs for s in leg.steps)
    submarine = plan.kind == "AUV" or (plan.kind is None and has_depth)
    writer = _Writer(submarine)
    notes: list[str] = []
    items: list[dict[str, Any]] = []
    for leg in plan.legs:
        area = _survey_area(leg) if leg.task == "SURVEY" else None
        if leg.task == "SURVEY" and area is not None:
            items.extend(writer.speed_items(leg.steps[0].speed))
            inner: list[dict[str, Any]] = []
            for step in leg.steps:
                inner.extend(writer.step(step))
            items.append(
                {
                    "TransectStyleComplexItem": {
                        "CameraCalc": {
                            "AdjustedFootprintFrontal": 25,
                            "AdjustedFootprintSide": 25,
                            "CameraName": "Manual (no camera specs)",
                            "DistanceToSurface": 0,
                            "DistanceToSurfaceRelative": True,
                            "version": 1,
                        },
                        "CameraShots": 0,
                        "CameraTriggerInTurnAround": False,
                        "FollowTerrain": False,
                        "HoverAndCapture": False,
                        "Items": inner,
                        "Refly90Degrees": False,
                        "TurnAroundDistance": 0,
                        "VisualTransectPoints": [[s.at.lat, s.at.lon] for s in leg.steps],
                        "version": 1,
                    },
                    "angle": _survey_angle(leg.steps),
                    "complexItemType": "survey",
                    "entryLocation": 0,
                    "flyAlternateTransects": False,
                    "polygon": [[p.lat, p.lon] for p in area],
                    "splitConcavePolygons": False,
                    "type": "ComplexItem",
                    "version": 5,
                }
            )
            continue
        if leg.task == "SURVEY":
            notes.append(f"{leg.origin}: a survey whose steps span no area is written as plain waypoints")
        for step in leg.steps:
            items.extend(writer.step(step))
    home = plan.reference or plan.legs[0].steps[0].at
    doc = {
        "fileType": "Plan",
        "geoFence": {
            "circles": [],
            "polygons": (
                [{"inclusion": True, "polygon": [[p.lat, p.lon] for p in plan.area], "version": 1}]
                if plan.area
                else []
            ),
            "version": 2,
        },
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 1,
            "firmwareType": 3,  # MAV_AUTOPILOT_ARDUPILOTMEGA: ArduSub and ArduRover
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 1,
            "items": items,
            "plannedHomePosition": [home.lat, home.lon, 0],
            "vehicleType": MAV_TYPE_SUBMARINE if submarine else MAV_TYPE_SURFACE_BOAT,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return json.dumps(doc, indent=4) + "\n", notes
