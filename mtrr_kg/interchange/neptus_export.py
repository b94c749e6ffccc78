"""Plans written as a Neptus mission (``.nmisz``), one plan per vehicle (the inverse of
:mod:`.neptus`'s reader). The mapping is documented in ``docs/interchange.md`` (Export).
"""

from __future__ import annotations

import io
import itertools
import math
import zipfile
from collections.abc import Mapping, Sequence
from xml.etree import ElementTree as ET

from mtrr_kg.interchange.common import Leg, Step
from mtrr_kg.interchange.geodesy import distance_m, format_dms, offsets
from mtrr_kg.interchange.neptus import MISSION_MEMBER, rows_steps
from mtrr_kg.interchange.planread import VehiclePlan

__all__ = ["export_neptus"]

#: Capability → the Neptus entity switched on for it.
CAPABILITY_ENTITY = {
    "SideScanSonar": "Sidescan",
    "MultibeamSonar": "Multibeam",
    "CTDSensor": "CTD",
    "Camera": "Camera",
}


def _rows_of(leg: Leg) -> dict[str, float | bool] | None:
    """The rows maneuver parameters that lay out exactly ``leg``'s steps, or None.

    Measured on the base point's tangent plane, the frame :func:`rows_steps` lays the rows out in,
    so that writing the parameters and reading them back gives the same points."""
    steps = leg.steps
    if len(steps) < 2 or steps[1].task != "FOLLOW_ROW" or steps[0].task != "GOTO_WAYPOINT":
        return None
    first = steps[0]
    local = [offsets(first.at, s.at) for s in steps]
    length = math.hypot(*local[1])
    if length <= 0:
        return None
    bearing = math.degrees(math.atan2(local[1][1], local[1][0])) % 360.0
    rows = sum(1 for s in steps if s.task == "FOLLOW_ROW")
    hstep, right = 1.0, True
    if rows > 1:
        across = (local[2][0] - local[1][0], local[2][1] - local[1][1])
        hstep = math.hypot(*across)
        if hstep <= 0:
            return None
        cross = (math.degrees(math.atan2(across[1], across[0])) - bearing) % 360.0
        right = cross < 180.0
    width = (rows - 1) * hstep
    if leg.area is not None and len(leg.area) == 4:
        # Neptus' width need not be a multiple of hstep: keep the area's when it lays out the same rows.
        area_width = math.hypot(*offsets(first.at, leg.area[3]))
        if math.floor(area_width / hstep + 1e-9) + 1 == rows:
            width = area_width
    rebuilt, _ = rows_steps(first.at, width, length, hstep, bearing, first_curve_right=right)
    if len(rebuilt) != len(steps) or any(
        r.task != s.task or distance_m(r.at, s.at) > 0.5 for r, s in zip(rebuilt, steps, strict=True)
    ):
        return None
    if any((s.speed, s.depth, s.altitude) != (first.speed, first.depth, first.altitude) for s in steps):
        return None
    return {"width": width, "length": length, "hstep": hstep, "bearing": bearing, "right": right}


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrs: str) -> ET.Element:
    elem = ET.SubElement(parent, tag, attrs)
    if text is not None:
        elem.text = text
    return elem


def _num(value: float) -> str:
    return repr(float(value))


def _write_point(parent: ET.Element, tag: str, step: Step, name: str) -> None:
    holder = _sub(parent, tag, type="pointType")
    point = _sub(holder, "point")
    _sub(point, "id", name)
    _sub(point, "name", name)
    coord = _sub(point, "coordinate")
    _sub(coord, "latitude", format_dms(step.at.lat, "lat"))
    _sub(coord, "longitude", format_dms(step.at.lon, "lon"))
    _sub(coord, "height", "0.0")
    if step.depth is not None:
        z, units = step.depth, "DEPTH"
    elif step.altitude is not None:
        z, units = step.altitude, "ALTITUDE"
    else:
        z, units = 0.0, "NONE"
    _sub(point, "z", _num(z))
    _sub(point, "zunits", units)
    _sub(holder, "radiusTolerance", "0")


def _node(graph: ET.Element, node_id: str, start: bool) -> tuple[ET.Element, ET.Element]:
    node = _sub(graph, "node", start="true" if start else "false", xPos="0", yPos="0")
    _sub(node, "id", node_id)
    maneuver = _sub(node, "maneuver")
    _sub(maneuver, "minTime", "0")
    _sub(maneuver, "maxTime", "10000")
    return node, maneuver


def _sensors(node: ET.Element, needs: frozenset[str]) -> None:
    if not needs:
        return
    messages = _sub(_sub(_sub(node, "actions"), "start-actions"), "messages")
    for capability in sorted(needs):
        message = _sub(
            messages, "SetEntityParameters", imcv="5.4.3", src="0", dst="65535", src_ent="0", dst_ent="255"
        )
        _sub(message, "name", CAPABILITY_ENTITY.get(capability, capability))
        param = _sub(_sub(message, "params"), "EntityParameter")
        _sub(param, "name", "Active")
        _sub(param, "value", "true")


def _speed_elem(man: ET.Element, speed: float | None) -> None:
    if speed is not None:
        _sub(man, "speed", _num(speed), unit="m/s", type="float")


def export_neptus(
    plans: Sequence[VehiclePlan], neptus_ids: Mapping[str, str] | None = None
) -> tuple[bytes, list[str]]:
    """A ``.nmisz`` (zip bytes) with one Neptus plan per vehicle, and notes on what changed.

    TRANSIT and its steps → Goto, HOVER → Loiter (its duration; none → 0, until the next command),
    SURVEY → RowsManeuver when its steps are a regular rows pattern, else one Goto per step (noted).
    ``neptus_ids`` maps codenames to Neptus vehicle ids (default: the codename).
    """
    ids = dict(neptus_ids or {})
    notes: list[str] = []
    root = ET.Element("mission-def")
    root.append(ET.Comment(" Written by mtrr-kg (Neptus mission format) "))
    header = _sub(root, "header")
    mission_id = plans[0].mission_id if plans else "mission"
    _sub(header, "id", mission_id)
    _sub(header, "name", mission_id)
    _sub(header, "type", "Survey")
    _sub(header, "description", "Exported by mtrr-kg")
    definitions = _sub(root, "definitions")
    vehicles = _sub(definitions, "vehicles")
    for plan in plans:
        vehicle = _sub(vehicles, "vehicle")
        _sub(vehicle, "id", ids.get(plan.codename, plan.codename))
        _sub(vehicle, "name", plan.codename)
    home = next((p.reference for p in plans if p.reference is not None), None) or plans[0].legs[0].steps[0].at
    ref = _sub(_sub(definitions, "home-reference"), "origin")
    _sub(ref, "latitude", format_dms(home.lat, "lat"))
    _sub(ref, "longitude", format_dms(home.lon, "lon"))
    _sub(ref, "depth", "0.0")
    body = _sub(root, "body")
    for plan in plans:
        neptus_plan = _sub(
            body,
            "plan",
            id=f"{plan.mission_id}-{plan.codename}",
            vehicle=ids.get(plan.codename, plan.codename),
        )
        graph = _sub(neptus_plan, "graph")
        node_ids: list[str] = []
        for n_leg, leg in enumerate(plan.legs, start=1):
            rows = _rows_of(leg) if leg.task == "SURVEY" else None
            if leg.task == "SURVEY" and rows is None:
                notes.append(
                    f"{plan.codename} {leg.origin}: not a regular rows pattern, written as one Goto per step"
                )
            if rows is not None:
                node_id = f"RowsManeuver{n_leg}"
                node, man_holder = _node(graph, node_id, not node_ids)
                man = _sub(man_holder, "RowsManeuver", kind="automatic")
                _write_point(man, "basePoint", leg.steps[0], f"p{n_leg}")
                for tag in ("width", "length", "hstep", "bearing"):
                    _sub(man, tag, _num(float(rows[tag])))
                _sub(man, "firstCurveRight", "true" if rows["right"] else "false")
                _speed_elem(man, leg.steps[0].speed)
                _sensors(node, leg.needs)
                node_ids.append(node_id)
                continue
            for n_step, step in enumerate(leg.steps, start=1):
                suffix = f"{n_leg}" if len(leg.steps) == 1 else f"{n_leg}_{n_step}"
                if step.task == "HOVER":
                    node_id = f"Loiter{suffix}"
                    node, man_holder = _node(graph, node_id, not node_ids)
                    man = _sub(man_holder, "Loiter", kind="automatic")
                    _write_point(man, "basePoint", step, f"p{suffix}")
                    _sub(man, "duration", _num(step.duration or 0.0))
                    trajectory = _sub(man, "trajectory")
                    _sub(trajectory, "radius", "20.0", type="float")
                    _sub(trajectory, "type", "Circular")
                    _sub(trajectory, "direction", "Clockwise")
                else:
                    node_id = f"Goto{suffix}"
                    node, man_holder = _node(graph, node_id, not node_ids)
                    man = _sub(man_holder, "Goto", kind="automatic")
                    _write_point(man, "finalPoint", step, f"p{suffix}")
                _speed_elem(man, step.speed)
                _sensors(node, leg.needs)
                node_ids.append(node_id)
        for n_edge, (source, target) in enumerate(itertools.pairwise(node_ids), start=1):
            edge = _sub(graph, "edge")
            _sub(edge, "id", f"e{n_edge}")
            _sub(edge, "source", source)
            _sub(edge, "target", target)
            _sub(edge, "guard", "ManeuverIsDone")
        if any(s.speed is None for leg in plan.legs for s in leg.steps):
            notes.append(f"{plan.codename}: maneuvers without a speed keep Neptus' default")
    ET.indent(root)
    xml = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(MISSION_MEMBER, xml)
    return buffer.getvalue(), notes
