"""QGroundControl ``.plan`` files (JSON, MAVLink mission items) in and out.

The file format is QGroundControl's "Plan File Format": ``fileType`` ``"Plan"``, ``version`` 1, a
``mission`` (``version`` 2) whose ``items`` are ``SimpleItem`` (one MAVLink ``MAV_CMD`` with seven
``params``) or ``ComplexItem`` (a survey: its polygon, and under ``TransectStyleComplexItem.Items``
the mission items QGroundControl generated for it), a ``geoFence`` and ``rallyPoints``.
The mapping is documented item by item in ``docs/interchange.md``.
"""

from __future__ import annotations

import itertools
import json
import math
from typing import Any

from mtrr_kg.errors import InputError
from mtrr_kg.interchange.common import Findings, ImportedPlan, Leg, Step, labelled
from mtrr_kg.interchange.geodesy import Position, bearing_deg
from mtrr_kg.interchange.provenance import provenance_of

__all__ = ["MAV_CMD", "read_qgc"]

#: The MAV_CMD names this importer knows, for its messages.
MAV_CMD = {
    16: "MAV_CMD_NAV_WAYPOINT",
    17: "MAV_CMD_NAV_LOITER_UNLIM",
    18: "MAV_CMD_NAV_LOITER_TURNS",
    19: "MAV_CMD_NAV_LOITER_TIME",
    20: "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    21: "MAV_CMD_NAV_LAND",
    22: "MAV_CMD_NAV_TAKEOFF",
    30: "MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT",
    31: "MAV_CMD_NAV_LOITER_TO_ALT",
    82: "MAV_CMD_NAV_SPLINE_WAYPOINT",
    84: "MAV_CMD_NAV_VTOL_TAKEOFF",
    85: "MAV_CMD_NAV_VTOL_LAND",
    93: "MAV_CMD_NAV_DELAY",
    112: "MAV_CMD_CONDITION_DELAY",
    177: "MAV_CMD_DO_JUMP",
    178: "MAV_CMD_DO_CHANGE_SPEED",
    183: "MAV_CMD_DO_SET_SERVO",
    189: "MAV_CMD_DO_LAND_START",
    195: "MAV_CMD_DO_SET_ROI_LOCATION",
    197: "MAV_CMD_DO_SET_ROI_NONE",
    201: "MAV_CMD_DO_SET_ROI",
    203: "MAV_CMD_DO_DIGICAM_CONTROL",
    205: "MAV_CMD_DO_MOUNT_CONTROL",
    206: "MAV_CMD_DO_SET_CAM_TRIGG_DIST",
    214: "MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL",
    530: "MAV_CMD_SET_CAMERA_MODE",
    1000: "MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW",
    2000: "MAV_CMD_IMAGE_START_CAPTURE",
    2001: "MAV_CMD_IMAGE_STOP_CAPTURE",
    2500: "MAV_CMD_VIDEO_START_CAPTURE",
    2501: "MAV_CMD_VIDEO_STOP_CAPTURE",
}
# Camera and gimbal commands: inside a survey they are QGroundControl's own triggering, dropped
# (the rows are recorded by the sonar the SURVEY task type requires); elsewhere they are refused.
_CAMERA = {203, 205, 206, 214, 530, 1000, 2000, 2001, 2500, 2501}
_NO_MARINE_MEANING = {
    18: "a loiter by turns has no duration (use MAV_CMD_NAV_LOITER_TIME)",
    21: "landing has no marine meaning",
    22: "take-off has no marine meaning",
    30: "an altitude change has no marine meaning",
    31: "a loiter to altitude has no marine meaning",
    84: "take-off has no marine meaning",
    85: "landing has no marine meaning",
    177: "a jump makes a loop or a branch; a plan is a sequence",
    189: "a landing sequence has no marine meaning",
}

#: MAV_TYPE values: the marine ones, and names for the messages.
MAV_TYPE_SUBMARINE, MAV_TYPE_SURFACE_BOAT, MAV_TYPE_GROUND_ROVER = 12, 11, 10
_MAV_TYPE = {
    0: "MAV_TYPE_GENERIC",
    1: "MAV_TYPE_FIXED_WING",
    2: "MAV_TYPE_QUADROTOR",
    3: "MAV_TYPE_COAXIAL",
    4: "MAV_TYPE_HELICOPTER",
    7: "MAV_TYPE_AIRSHIP",
    8: "MAV_TYPE_FREE_BALLOON",
    9: "MAV_TYPE_ROCKET",
    10: "MAV_TYPE_GROUND_ROVER",
    11: "MAV_TYPE_SURFACE_BOAT",
    12: "MAV_TYPE_SUBMARINE",
    13: "MAV_TYPE_HEXAROTOR",
    14: "MAV_TYPE_OCTOROTOR",
    15: "MAV_TYPE_TRICOPTER",
    16: "MAV_TYPE_FLAPPING_WING",
    17: "MAV_TYPE_KITE",
    19: "MAV_TYPE_VTOL_TAILSITTER_DUOROTOR",
    20: "MAV_TYPE_VTOL_TAILSITTER_QUADROTOR",
    21: "MAV_TYPE_VTOL_TILTROTOR",
    22: "MAV_TYPE_VTOL_FIXEDROTOR",
    23: "MAV_TYPE_VTOL_TAILSITTER",
    24: "MAV_TYPE_VTOL_TILTWING",
    25: "MAV_TYPE_VTOL_RESERVED5",
    28: "MAV_TYPE_PARAFOIL",
    29: "MAV_TYPE_DODECAROTOR",
    35: "MAV_TYPE_DECAROTOR",
}
_AERIAL = {1, 2, 3, 4, 7, 8, 9, 13, 14, 15, 16, 17, 19, 20, 21, 22, 23, 24, 25, 28, 29, 35}
#: MAV_FRAME values with a global position: relative to home, above mean sea level, above terrain.
_RELATIVE, _AMSL, _TERRAIN = {3, 6}, {0, 5}, {10, 11}
MISSION_FRAME = 2
#: A survey leg runs along its rows when its bearing is within this many degrees of the survey angle.
ROW_TOLERANCE_DEG = 20.0


def _load(data: bytes, label: str) -> dict[str, Any]:
    try:
        doc = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise InputError(f"{label}: not a QGroundControl plan: invalid UTF-8 at byte {exc.start}") from None
    except RecursionError:
        raise InputError(f"{label}: not a QGroundControl plan: the JSON is nested too deeply") from None
    except json.JSONDecodeError as exc:
        raise InputError(
            f"{label}: not a QGroundControl plan: JSON syntax error, "
            f"line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    if not isinstance(doc, dict):
        raise InputError(f"{label}: not a QGroundControl plan: the JSON is not an object")
    if doc.get("fileType") != "Plan":
        raise InputError(
            f'{label}: fileType is {doc.get("fileType")!r}, expected "Plan" (a QGroundControl plan)'
        )
    if doc.get("version") != 1:
        raise InputError(
            f"{label}: plan file version {doc.get('version')!r}, expected 1 (QGroundControl 3.x and later)"
        )
    mission = doc.get("mission")
    if mission is None:
        raise InputError(f"{label}: the plan has no mission (only {', '.join(sorted(doc)) or 'nothing'})")
    if not isinstance(mission, dict):
        raise InputError(f"{label}: mission is not an object")
    if mission.get("version") != 2:
        raise InputError(f"{label}: mission version {mission.get('version')!r}, expected 2")
    if "items" not in mission:
        raise InputError(f"{label}: the mission has no items")
    if not isinstance(mission["items"], list) or not mission["items"]:
        raise InputError(f"{label}: mission items must be a non-empty list")
    return doc


def _number(value: Any, where: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"{where}: {what} is {json.dumps(value)}, expected a number")
    return float(value)


def _code(value: Any) -> int | None:
    """An integer code (command, frame, vehicle type) as JSON gives it, else None (never a bool)."""
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _position(lat: Any, lon: Any, where: str) -> Position:
    la, lo = _number(lat, where, "latitude"), _number(lon, where, "longitude")
    if abs(la) > 90 or abs(lo) > 180:
        raise InputError(f"{where}: position {la}, {lo} is outside ±90° latitude / ±180° longitude")
    return Position(la, lo)


class _Reader:
    """One pass over a plan's items, with the state carried between them (speed, vehicle type)."""

    def __init__(self, label: str, submarine: bool, home: list[float] | None, findings: Findings) -> None:
        self.label = label
        self.submarine = submarine
        self.home = home
        self.findings = findings
        self.speed: float | None = None

    def _params(self, item: dict[str, Any], where: str) -> list[Any]:
        params = item.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise InputError(f"{where}: params must be a list of 7 values, not {json.dumps(params)[:60]}")
        return params

    def vertical(self, frame: Any, alt: Any, where: str) -> tuple[float | None, float | None] | None:
        """(depth, altitude above the seabed) of an item; None when refused (recorded)."""
        code = _code(frame)
        if code is None or code not in _RELATIVE | _AMSL | _TERRAIN:
            self.findings.unsupported(
                where, f"frame {frame!r} is not a global frame (3 relative, 0 AMSL, 10 terrain)"
            )
            return None
        frame = code
        if not self.submarine:
            return None, None  # a surface vessel: altitude has no meaning, ignored
        value = _number(alt, where, "altitude (params[6])")
        if frame in _TERRAIN:
            if value < 0:
                self.findings.unsupported(
                    where, f"altitude {value:g} m above the terrain is below the seabed"
                )
                return None
            return None, value
        if frame in _AMSL:
            if self.home is None:
                raise InputError(f"{where}: an altitude above mean sea level needs the plannedHomePosition")
            value -= self.home[2]  # the planned home is at the surface
        if value > 0:
            self.findings.unsupported(where, f"altitude +{value:g} m is above the surface, not a depth")
            return None
        return round(-value, 6) + 0.0, None

    def change_speed(self, params: list[Any], where: str) -> None:
        speed = _number(params[1], where, "speed (params[1])")
        if speed > 0:
            self.speed = speed
        elif speed == -2:  # MAVLink: back to the default speed
            self.speed = None

    def simple(self, item: dict[str, Any], where: str) -> Leg | None:
        command = item.get("command")
        if isinstance(command, bool) or not isinstance(command, int):
            raise InputError(f"{where}: command is {json.dumps(command)}, expected a MAV_CMD number")
        name = MAV_CMD.get(command, f"MAV_CMD {command}")
        where = f"{where} ({name})"
        params = self._params(item, where)
        key = where.split(" (")[0].replace(" ", "")
        if command == 178:
            self.change_speed(params, where)
            return None
        if command in (16, 17, 19):
            return self._waypoint(command, item, params, where, key)
        if command == 20:
            if self.home is None:
                raise InputError(f"{where}: a return to launch needs the plannedHomePosition")
            at = _position(self.home[0], self.home[1], f"{self.label}: plannedHomePosition")
            step = Step("GOTO_WAYPOINT", at, self.speed, 0.0 if self.submarine else None)
            return Leg("TRANSIT", (step,), where.split(" (")[0], key)
        self._unmapped(command, where)
        return None

    def _waypoint(
        self, command: int, item: dict[str, Any], params: list[Any], where: str, key: str
    ) -> Leg | None:
        """NAV_WAYPOINT (a transit; a hold there is not imported), NAV_LOITER_UNLIM or NAV_LOITER_TIME
        (a hover, the time in params[0])."""
        if command == 16 and params[0] not in (None, 0):
            self.findings.unsupported(where, f"a hold of {params[0]} s at a waypoint (use a loiter)")
            return None
        at = _position(params[4], params[5], where)
        vertical = self.vertical(item.get("frame"), params[6], where)
        if vertical is None:
            return None
        depth, altitude = vertical
        if command == 16:
            step = Step("GOTO_WAYPOINT", at, self.speed, depth, altitude)
            return Leg("TRANSIT", (step,), where.split(" (")[0], key)
        duration = None
        if command == 19:
            duration = _number(params[0], where, "loiter time (params[0])")
            if duration < 0:
                raise InputError(f"{where}: loiter time {duration:g} s is negative")
        step = Step("HOVER", at, self.speed, depth, altitude, duration)
        return Leg("HOVER", (step,), where.split(" (")[0], key)

    def _unmapped(self, command: int, where: str) -> None:
        """A finding for a command the importer does not map, saying why."""
        if command in _NO_MARINE_MEANING:
            self.findings.unsupported(where, _NO_MARINE_MEANING[command])
        elif command in _CAMERA:
            self.findings.unsupported(where, "a camera command outside a survey has no marine meaning")
        else:
            self.findings.unsupported(where, "not a command this importer maps (docs/interchange.md)")

    def survey(self, item: dict[str, Any], where: str) -> Leg | None:
        kind = item.get("complexItemType")
        if kind != "survey":
            self.findings.unsupported(where, f"complex item {kind!r}: only surveys are imported")
            return None
        polygon = item.get("polygon")
        if not isinstance(polygon, list) or len(polygon) < 3:
            raise InputError(f"{where}: a survey needs a polygon of at least 3 [lat, lon] points")
        ring = tuple(_position(*_pair(p, where), where) for p in polygon)
        transect = item.get("TransectStyleComplexItem")
        items = transect.get("Items") if isinstance(transect, dict) else None
        if not isinstance(items, list) or not items:
            raise InputError(
                f"{where}: the survey has no TransectStyleComplexItem.Items (the mission items "
                "QGroundControl generates for it): the file is incomplete; save it again in QGroundControl"
            )
        angle = _number(item.get("angle", 0), where, "angle")
        read = self._survey_points(items, where)
        if read is None:
            return None
        points, camera = read
        if not points:
            raise InputError(f"{where}: the survey's items hold no waypoint")
        if camera:
            self.findings.note(
                f"{where}: the survey's camera commands are dropped (the sonar records the rows)"
            )
        steps = [Step("GOTO_WAYPOINT", points[0][0], *points[0][1:])]
        for (prev, *_), (at, speed, depth, altitude) in itertools.pairwise(points):
            steps.append(
                Step("FOLLOW_ROW" if _along(prev, at, angle) else "GOTO_WAYPOINT", at, speed, depth, altitude)
            )
        return Leg(
            "SURVEY", tuple(steps), where.split(" (")[0], where.split(" (")[0].replace(" ", ""), area=ring
        )

    def _survey_points(
        self, items: list[Any], where: str
    ) -> tuple[list[tuple[Position, float | None, float | None, float | None]], bool] | None:
        """The survey's waypoints (position, speed, depth, altitude) and whether it held camera
        commands; None when an item cannot be imported (a finding says why)."""
        points: list[tuple[Position, float | None, float | None, float | None]] = []
        camera = False
        for n, sub in enumerate(items, start=1):
            sub_where = f"{where}, survey item {n}"
            if not isinstance(sub, dict) or sub.get("type") != "SimpleItem":
                raise InputError(f"{sub_where}: expected a SimpleItem")
            command = _code(sub.get("command"))
            if command is None:
                raise InputError(
                    f"{sub_where}: command is {json.dumps(sub.get('command'))}, expected a MAV_CMD number"
                )
            params = self._params(sub, sub_where)
            if command == 16:
                at = _position(params[4], params[5], sub_where)
                vertical = self.vertical(sub.get("frame"), params[6], sub_where)
                if vertical is None:
                    return None
                points.append((at, self.speed, *vertical))
            elif command == 178:
                self.change_speed(params, sub_where)
            elif command in _CAMERA:
                camera = True
            else:
                self.findings.unsupported(sub_where, f"{MAV_CMD.get(command, str(command))} inside a survey")
                return None
        return points, camera


def _along(a: Position, b: Position, angle: float) -> bool:
    if a == b:
        return False
    diff = abs((bearing_deg(a, b) - angle) % 180.0)
    return min(diff, 180.0 - diff) <= ROW_TOLERANCE_DEG


def _vehicle_kind(mission: dict[str, Any], label: str) -> bool:
    """True for a submarine, False for a surface vessel; InputError for anything else."""
    vtype = _code(mission.get("vehicleType"))
    raw = mission.get("vehicleType")
    name = _MAV_TYPE.get(vtype, f"MAV_TYPE {vtype}") if vtype is not None else json.dumps(raw)
    if vtype == MAV_TYPE_SUBMARINE:
        return True
    if vtype in (MAV_TYPE_SURFACE_BOAT, MAV_TYPE_GROUND_ROVER):
        return False
    if vtype in _AERIAL:
        raise InputError(
            f"{label}: vehicleType {vtype} ({name}) is an aerial vehicle: its altitudes and commands have no "
            "marine meaning",
            hint="plan marine vehicles as MAV_TYPE_SUBMARINE (12) or MAV_TYPE_SURFACE_BOAT (11)",
        )
    raise InputError(
        f"{label}: vehicleType {name} is not a marine vehicle "
        "(expected 12 submarine, 11 surface boat, 10 rover)"
    )


def _fence(doc: dict[str, Any], label: str, findings: Findings) -> tuple[Position, ...] | None:
    fence = doc.get("geoFence")
    if not isinstance(fence, dict):
        return None
    where = f"{label}: geoFence"
    polygons = fence.get("polygons", [])
    if fence.get("version") == 1:  # the old format: one inclusion polygon
        polygons = [{"polygon": fence.get("polygon", []), "inclusion": True}] if fence.get("polygon") else []
    inclusion = []
    if not isinstance(polygons, list):
        raise InputError(f"{where}: polygons must be a list")
    for n, poly in enumerate(polygons, start=1):
        if (
            not isinstance(poly, dict)
            or not isinstance(poly.get("polygon"), list)
            or len(poly["polygon"]) < 3
        ):
            raise InputError(f"{where} polygon {n}: expected an object with a polygon of at least 3 points")
        if poly.get("inclusion", True):
            inclusion.append(
                tuple(_position(*_pair(p, where), f"{where} polygon {n}") for p in poly["polygon"])
            )
        else:
            findings.unsupported(
                f"{where} polygon {n}", "an exclusion zone (a plan has only an operating area)"
            )
    circles = fence.get("circles") or []
    if not isinstance(circles, list):
        raise InputError(f"{where}: circles must be a list")
    for n, _circle in enumerate(circles, start=1):
        findings.unsupported(f"{where} circle {n}", "a circular fence (the operating area is a polygon)")
    if len(inclusion) > 1:
        findings.unsupported(where, f"{len(inclusion)} inclusion polygons; a mission has one operating area")
        return None
    return inclusion[0] if inclusion else None


def _pair(p: Any, where: str) -> tuple[Any, Any]:
    if not isinstance(p, list) or len(p) < 2:
        raise InputError(f"{where}: a point must be [lat, lon], not {json.dumps(p)[:40]}")
    return p[0], p[1]


def _check_structure(items: list[Any], label: str) -> None:
    """Malformed items first, so that a broken file is named as such whatever its vehicle type."""
    for n, item in enumerate(items, start=1):
        where = f"{label}: item {n}"
        if not isinstance(item, dict):
            raise InputError(f"{where} is not an object")
        if item.get("type") == "ComplexItem" and item.get("complexItemType") == "survey":
            transect = item.get("TransectStyleComplexItem")
            inner = transect.get("Items") if isinstance(transect, dict) else None
            if not isinstance(inner, list) or not inner:
                raise InputError(
                    f"{where}: the survey has no TransectStyleComplexItem.Items (the mission items "
                    "QGroundControl generates for it): the file is incomplete; save it again in "
                    "QGroundControl"
                )
        elif item.get("type") not in ("SimpleItem", "ComplexItem"):
            raise InputError(f"{where}: type {item.get('type')!r}, expected SimpleItem or ComplexItem")


def read_qgc(
    data: bytes,
    label: str,
    codename: str,
    *,
    mission_id: str,
    skip_unsupported: bool = False,
) -> ImportedPlan:
    """The plan of one QGroundControl ``.plan`` file (bytes) for vehicle ``codename``.

    Raises:
        InputError: naming ``label`` and the item: malformed files (not JSON, wrong fileType or
            versions, no mission, no items, a survey without its items, bad params), aerial vehicle
            types, and — unless ``skip_unsupported`` — every command with no marine meaning.
    """
    doc = _load(data, label)
    mission = doc["mission"]
    _check_structure(mission["items"], label)
    submarine = _vehicle_kind(mission, label)
    home_raw = mission.get("plannedHomePosition")
    home: list[float] | None = None
    reference = None
    if home_raw is not None:
        if not isinstance(home_raw, list) or len(home_raw) != 3:
            raise InputError(f"{label}: plannedHomePosition must be [lat, lon, alt]")
        reference = _position(home_raw[0], home_raw[1], f"{label}: plannedHomePosition")
        home = [
            reference.lat,
            reference.lon,
            _number(home_raw[2], f"{label}: plannedHomePosition", "altitude"),
        ]
    findings = Findings(label, skip_unsupported)
    reader = _Reader(label, submarine, home, findings)
    legs: list[Leg] = []
    for n, item in enumerate(mission["items"], start=1):
        where = f"item {n}"
        if not isinstance(item, dict):
            raise InputError(f"{label}: {where} is not an object")
        kind = item.get("type")
        try:
            leg = reader.simple(item, where) if kind == "SimpleItem" else reader.survey(item, where)
        except InputError as exc:
            raise labelled(label, exc) from None
        if leg is not None:
            legs.append(leg)
    try:
        area = _fence(doc, label, findings)
    except InputError as exc:
        raise labelled(label, exc) from None
    rally = doc.get("rallyPoints")
    points = rally.get("points") if isinstance(rally, dict) else None
    if isinstance(points, list) and points:
        findings.note(f"{len(points)} rally point(s) not imported: a plan has no safe-return points")
    tool = doc.get("groundStation") if isinstance(doc.get("groundStation"), str) else "QGroundControl"
    notes = findings.finish()
    if not submarine:
        notes.insert(
            0, "a surface vessel (vehicleType {}): altitudes are ignored".format(mission.get("vehicleType"))
        )
    return ImportedPlan(
        mission_id=mission_id,
        legs={codename: legs},
        provenance=provenance_of(data, label.rsplit("/", 1)[-1], str(tool)),
        reference=reference,
        area=area,
        notes=notes,
    )
