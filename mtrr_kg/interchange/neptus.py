"""Neptus mission files (``.nmisz``: a zip holding ``mission.nmis``; ``.nmis``: the XML) in and out.

A Neptus mission holds IMC plans, one vehicle each, as a graph of maneuver nodes joined by
transitions. Each plan of a mapped vehicle is followed from its start node; a plan that branches
or loops is refused (a plan here is a sequence per vehicle). The mapping is documented item by item
in ``docs/interchange.md``.
"""

from __future__ import annotations

import io
import math
import re
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from xml.etree import ElementTree as ET

from mtrr_kg.errors import InputError
from mtrr_kg.interchange.common import Findings, ImportedPlan, Leg, Step, labelled
from mtrr_kg.interchange.geodesy import Position, displace, parse_angle
from mtrr_kg.interchange.provenance import provenance_of
from mtrr_kg.interchange.safexml import parse_xml

__all__ = ["ENTITY_CAPABILITIES", "MISSION_MEMBER", "read_neptus", "rows_steps"]

#: The member of a ``.nmisz`` that holds the mission.
MISSION_MEMBER = "mission.nmis"
#: Largest ``mission.nmis`` read from a zip (the corpus' largest is 61 kB): a zip bomb is refused.
MAX_MEMBER_BYTES = 8 * 1024 * 1024
#: Neptus entity names (``SetEntityParameters``) → the capability an active one requires.
ENTITY_CAPABILITIES = {
    "sidescan": "SideScanSonar",
    "multibeam": "MultibeamSonar",
    "ctd": "CTDSensor",
    "camera": "Camera",
}
_CAPABILITY_ENTITY = {
    "SideScanSonar": "Sidescan",
    "MultibeamSonar": "Multibeam",
    "CTDSensor": "CTD",
    "Camera": "Camera",
}
#: Rows of one survey beyond this many are refused (a typo in hstep, not a plan).
MAX_ROWS = 1000
_TIMES = ("minTime", "maxTime")


def _text(elem: ET.Element | None, tag: str) -> str | None:
    if elem is None:
        return None
    child = elem.find(tag)
    return None if child is None or child.text is None else child.text.strip()


def _float(text: str | None, where: str, what: str, default: float | None = None) -> float:
    if text is None:
        if default is not None:
            return default
        raise InputError(f"{where}: {what} is missing")
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{where}: {what} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: {what} {text!r} is not a finite number")
    return value


def _mission_xml(data: bytes, label: str) -> bytes:
    if not data.startswith(b"PK"):
        return data  # a plain .nmis
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            try:
                info = archive.getinfo(MISSION_MEMBER)
            except KeyError:
                names = ", ".join(archive.namelist()[:10]) or "nothing"
                raise InputError(f"{label}: the archive has no {MISSION_MEMBER} (it holds {names})") from None
            if info.file_size > MAX_MEMBER_BYTES:
                raise InputError(
                    f"{label}: {MISSION_MEMBER} is {info.file_size} bytes, over {MAX_MEMBER_BYTES}"
                )
            with archive.open(info) as member:
                xml = member.read(MAX_MEMBER_BYTES + 1)
    # zipfile raises NotImplementedError for a compression method it lacks (e.g. an archive written
    # with a newer method): that is an unreadable file, not unfinished code of ours.
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, EOFError) as exc:
        raise InputError(f"{label}: not a readable .nmisz archive: {exc}") from None
    if len(xml) > MAX_MEMBER_BYTES:
        raise InputError(f"{label}: {MISSION_MEMBER} is larger than {MAX_MEMBER_BYTES} bytes")
    return xml


@dataclass
class _Options:
    rpm_per_mps: float | None
    findings: Findings


def _position(point: ET.Element, where: str) -> Position:
    coord = point.find("coordinate")
    if coord is None:
        raise InputError(f"{where}: the point has no coordinate")
    lat_text, lon_text = _text(coord, "latitude"), _text(coord, "longitude")
    if lat_text is None or lon_text is None:
        raise InputError(f"{where}: the coordinate needs a latitude and a longitude")
    try:
        at = Position(parse_angle(lat_text, "lat"), parse_angle(lon_text, "lon"))
    except ValueError as exc:
        raise InputError(f"{where}: {exc}") from None
    north = _float(_text(coord, "offset-north"), where, "offset-north", 0.0)
    east = _float(_text(coord, "offset-east"), where, "offset-east", 0.0)
    distance = _float(_text(coord, "offset-distance"), where, "offset-distance", 0.0)
    if distance:
        azimuth = math.radians(_float(_text(coord, "azimuth"), where, "azimuth", 0.0))
        zenith = _float(_text(coord, "zenith"), where, "zenith", 90.0)
        horizontal = distance * math.sin(math.radians(zenith))
        north += horizontal * math.cos(azimuth)
        east += horizontal * math.sin(azimuth)
    if _float(_text(coord, "offset-down"), where, "offset-down", 0.0):
        raise InputError(f"{where}: offset-down is not supported (give the depth in z)")
    if not north and not east:
        return at
    moved = displace(at, north, east)
    if abs(moved.lat) > 90 or not math.isfinite(moved.lon):
        raise InputError(f"{where}: offsets of {north:g} m north, {east:g} m east reach beyond the poles")
    return Position(moved.lat, (moved.lon + 180.0) % 360.0 - 180.0)


def _point(
    maneuver: ET.Element, holder: str, where: str, opts: _Options
) -> tuple[Position, float | None, float | None] | None:
    point = maneuver.find(f"{holder}/point")
    if point is None:
        raise InputError(f"{where}: the maneuver has no {holder}/point")
    at = _position(point, where)
    z = _float(_text(point, "z"), where, "z", 0.0)
    units = (_text(point, "zunits") or "NONE").upper()
    if units == "DEPTH":
        if z < 0:
            raise InputError(f"{where}: depth {z:g} m is negative")
        return at, z, None
    if units == "ALTITUDE":
        if z < 0:
            raise InputError(f"{where}: altitude {z:g} m above the bottom is negative")
        return at, None, z
    if units == "NONE":
        return at, None, None
    if units == "HEIGHT":
        opts.findings.unsupported(
            where,
            f"z {z:g} m in HEIGHT (above the WGS 84 ellipsoid) is no depth without a geoid model; "
            "plan marine vehicles by DEPTH or ALTITUDE",
        )
        return None
    raise InputError(f"{where}: zunits {units!r}, expected DEPTH, ALTITUDE, HEIGHT or NONE")


def _speed(maneuver: ET.Element, where: str, opts: _Options) -> tuple[bool, float | None]:
    """(ok, speed in m/s); ok False when the unit cannot be converted (recorded)."""
    elem = maneuver.find("speed")
    if elem is None or elem.text is None:
        return True, None
    value = _float(elem.text.strip(), where, "speed")
    unit = (elem.get("unit") or "m/s").strip()
    if unit == "m/s":
        speed = value
    elif unit.upper() == "RPM" and opts.rpm_per_mps:
        speed = value / opts.rpm_per_mps
    elif unit.upper() == "RPM":
        opts.findings.unsupported(
            where, f"speed {value:g} RPM cannot be converted without a vehicle model (--rpm-per-mps)"
        )
        return False, None
    else:
        opts.findings.unsupported(where, f"speed {value:g} {unit} cannot be converted to m/s")
        return False, None
    if speed <= 0:
        raise InputError(f"{where}: speed {value:g} {unit} is not above 0")
    return True, round(speed, 9)


def _needs(node: ET.Element, where: str, ignored: set[str]) -> frozenset[str]:
    needs: set[str] = set()
    for message in node.findall("actions/start-actions/messages/SetEntityParameters"):
        name = (_text(message, "name") or "").strip()
        active = [
            (_text(p, "value") or "").lower()
            for p in message.findall("params/EntityParameter")
            if (_text(p, "name") or "").lower() == "active"
        ]
        if "true" not in active:
            continue
        capability = ENTITY_CAPABILITIES.get(name.lower())
        if capability is None:
            ignored.add(name)
        else:
            needs.add(capability)
    return frozenset(needs)


def rows_steps(
    base: Position,
    width: float,
    length: float,
    hstep: float,
    bearing: float,
    *,
    first_curve_right: bool = True,
    depth: float | None = None,
    altitude: float | None = None,
    speed: float | None = None,
) -> tuple[list[Step], tuple[Position, ...]]:
    """The steps of a Neptus rows maneuver and its area (as Neptus' ``calcRowsPoints`` lays them out,
    with no curve offset, cross angle or alternation): rows of ``length`` m along ``bearing``,
    ``hstep`` m apart, across ``width`` m to the right (or left) of the base point."""
    rows = math.floor(width / hstep + 1e-9) + 1
    side = 1.0 if first_curve_right else -1.0
    b = math.radians(bearing)

    def at(x: float, y: float) -> Position:
        return displace(
            base, x * math.cos(b) - side * y * math.sin(b), x * math.sin(b) + side * y * math.cos(b)
        )

    steps = [Step("GOTO_WAYPOINT", at(0.0, 0.0), speed, depth, altitude)]
    for row in range(rows):
        x = length if row % 2 == 0 else 0.0
        y = row * hstep
        steps.append(Step("FOLLOW_ROW", at(x, y), speed, depth, altitude))
        if row + 1 < rows:
            steps.append(Step("GOTO_WAYPOINT", at(x, y + hstep), speed, depth, altitude))
    area = (at(0, 0), at(length, 0), at(length, width), at(0, width))
    return steps, area


def _maneuver_leg(
    node: ET.Element, plan_id: str, node_id: str, opts: _Options, ignored: set[str]
) -> Leg | None:
    where = f"plan {plan_id}, node {node_id}"
    key = f"{plan_id}.{node_id}"
    holder = node.find("maneuver")
    maneuvers = [] if holder is None else [c for c in holder if c.tag not in _TIMES]
    if len(maneuvers) != 1:
        raise InputError(f"{where}: expected one maneuver, found {len(maneuvers)}")
    man = maneuvers[0]
    kind = man.tag
    where = f"{where} ({kind})"
    if kind not in ("Goto", "Loiter", "StationKeeping", "RowsManeuver"):
        opts.findings.unsupported(where, f"the {kind} maneuver has no equivalent action")
        return None
    ok, speed = _speed(man, where, opts)
    point = _point(man, "finalPoint" if kind == "Goto" else "basePoint", where, opts)
    if not ok or point is None:
        return None
    at, depth, altitude = point
    needs = _needs(node, where, ignored)
    origin = where.split(" (")[0]
    if kind == "Goto":
        return Leg("TRANSIT", (Step("GOTO_WAYPOINT", at, speed, depth, altitude),), origin, key, needs=needs)
    if kind in ("Loiter", "StationKeeping"):
        duration = _float(_text(man, "duration"), where, "duration", 0.0)
        if duration < 0:
            raise InputError(f"{where}: duration {duration:g} s is negative")
        # IMC: a duration of 0 holds until the next command.
        step = Step("HOVER", at, speed, depth, altitude, duration or None)
        return Leg("HOVER", (step,), origin, key, needs=needs)
    return _rows_leg(man, where, opts, point, speed, origin, key, needs)


def _rows_leg(
    man: ET.Element,
    where: str,
    opts: _Options,
    point: tuple[Position, float | None, float | None],
    speed: float | None,
    origin: str,
    key: str,
    needs: frozenset[str],
) -> Leg | None:
    """A RowsManeuver as a SURVEY leg (None, with a finding, for what it cannot express)."""
    at, depth, altitude = point
    width = _float(_text(man, "width"), where, "width")
    length = _float(_text(man, "length"), where, "length")
    hstep = _float(_text(man, "hstep"), where, "hstep")
    bearing = _float(_text(man, "bearing"), where, "bearing", 0.0)
    if width < 0 or length <= 0 or hstep <= 0:
        raise InputError(
            f"{where}: width must be >= 0, length and hstep > 0 (given {width:g}, {length:g}, {hstep:g})"
        )
    if width / hstep + 1 > MAX_ROWS:
        raise InputError(f"{where}: {width:g} m wide at {hstep:g} m steps is over {MAX_ROWS} rows")
    for tag, default in (("crossAngle", 0.0), ("curvOff", 0.0), ("curveOffset", 0.0)):
        if _float(_text(man, tag), where, tag, default) != default:
            opts.findings.unsupported(where, f"{tag} other than {default:g} is not supported")
            return None
    alternation = _text(man, "alternationPercentage")
    if alternation is not None and _float(alternation, where, "alternationPercentage") not in (1.0, 100.0):
        opts.findings.unsupported(where, "rows of alternating spacing are not supported")
        return None
    right = (_text(man, "firstCurveRight") or "true").lower() != "false"
    steps, area = rows_steps(
        at,
        width,
        length,
        hstep,
        bearing,
        first_curve_right=right,
        depth=depth,
        altitude=altitude,
        speed=speed,
    )
    if any(abs(p.lat) > 90 or not math.isfinite(p.lon) for p in (*[st.at for st in steps], *area)):
        raise InputError(f"{where}: the rows reach beyond the poles ({width:g} m by {length:g} m)")
    return Leg("SURVEY", tuple(steps), origin, key, area=area, needs=needs)


def _sequence(plan: ET.Element, plan_id: str) -> tuple[list[ET.Element], list[str]] | str:
    """The plan's nodes from its start node in order, and the ids left unreached; or why not (a sentence)."""
    graph = plan.find("graph")
    if graph is None:
        raise InputError(f"plan {plan_id}: no maneuver graph")
    nodes = _nodes(graph, plan_id)
    starts = [i for i, n in nodes.items() if (n.get("start") or "").lower() == "true"]
    if len(starts) != 1:
        raise InputError(
            f"plan {plan_id}: {len(starts)} start nodes ({', '.join(starts) or 'none'}), expected one"
        )
    edges = _edges(graph, plan_id, nodes)
    order, seen, current = [], set(), starts[0]
    while True:
        if current in seen:
            return f"the transitions loop back to node {current}: a plan is a sequence"
        seen.add(current)
        order.append(nodes[current])
        out = edges.get(current, [])
        if len(out) > 1:
            targets = ", ".join(out)
            return f"node {current} has {len(out)} transitions (to {targets}): a branch; a plan is a sequence"
        if not out:
            break
        current = out[0]
    return order, [i for i in nodes if i not in seen]


def _nodes(graph: ET.Element, plan_id: str) -> dict[str, ET.Element]:
    """The maneuver graph's nodes by id (each with an id of its own; at least one)."""
    nodes: dict[str, ET.Element] = {}
    for node in graph.findall("node"):
        node_id = _text(node, "id")
        if not node_id:
            raise InputError(f"plan {plan_id}: a node without an id")
        if node_id in nodes:
            raise InputError(f"plan {plan_id}: node id {node_id!r} is used twice")
        nodes[node_id] = node
    if not nodes:
        raise InputError(f"plan {plan_id}: the plan has no maneuver")
    return nodes


def _edges(graph: ET.Element, plan_id: str, nodes: dict[str, ET.Element]) -> dict[str, list[str]]:
    """The transitions, source id → target ids in file order (between known nodes only)."""
    edges: dict[str, list[str]] = {}
    for edge in graph.findall("edge"):
        source, target = _text(edge, "source"), _text(edge, "target")
        if source not in nodes or target not in nodes:
            raise InputError(
                f"plan {plan_id}: transition {_text(edge, 'id')} joins unknown nodes {source} → {target}"
            )
        edges.setdefault(source, []).append(target)
    return edges


def read_neptus(
    data: bytes,
    label: str,
    vehicles: Mapping[str, str],
    *,
    mission_id: str,
    plans: Sequence[str] = (),
    rpm_per_mps: float | None = None,
    skip_unsupported: bool = False,
) -> ImportedPlan:
    """The plan of a Neptus mission (``.nmisz`` or ``.nmis`` bytes) for the vehicles mapped in
    ``vehicles`` (Neptus vehicle id → codename); with ``plans``, only the plans of those ids.

    Each plan of a mapped vehicle becomes that vehicle's legs, plans in file order.

    Raises:
        InputError: naming ``label``, the plan and the node: malformed files, a mapped vehicle
            with no plan, unknown plan ids, and — unless ``skip_unsupported`` — branches, loops,
            unsupported maneuvers and speeds or heights that cannot be converted.
    """
    if not vehicles:
        raise InputError(
            f"{label}: map at least one Neptus vehicle to a codename (--vehicle NEPTUS_ID=CODENAME)"
        )
    if rpm_per_mps is not None and not rpm_per_mps > 0:
        raise InputError(f"--rpm-per-mps {rpm_per_mps:g}: expected a factor above 0")
    root, comments = parse_xml(_mission_xml(data, label), label)
    if root.tag != "mission-def":
        raise InputError(
            f"{label}: the root element is <{root.tag}>, expected <mission-def> (a Neptus mission)"
        )
    findings = Findings(label, skip_unsupported)
    opts = _Options(rpm_per_mps, findings)
    version = next((m.group(1) for c in comments if (m := re.search(r"Neptus version (\S+)", c))), None)
    tool = f"Neptus {version}" if version else "Neptus"
    reference = None
    origin = root.find("definitions/home-reference/origin")
    if origin is not None:
        try:
            reference = Position(
                parse_angle(_text(origin, "latitude") or "", "lat"),
                parse_angle(_text(origin, "longitude") or "", "lon"),
            )
        except ValueError as exc:
            raise InputError(f"{label}: home-reference: {exc}") from None
    all_plans = root.findall("body/plan")
    ids = [p.get("id") or "" for p in all_plans]
    for wanted in plans:
        if wanted not in ids:
            raise InputError(f"{label}: no plan {wanted!r} (plans: {', '.join(ids) or 'none'})")
    legs: dict[str, list[Leg]] = {codename: [] for codename in vehicles.values()}
    taken: dict[str, list[str]] = {neptus_id: [] for neptus_id in vehicles}
    ignored: set[str] = set()
    try:
        ignored = _read_plans(all_plans, vehicles, plans, opts, legs, taken, label)
    except InputError as exc:
        raise labelled(label, exc) from None
    _check_taken(all_plans, taken, findings, label)
    if ignored:
        findings.note(
            "switched-on entities with no capability in the ontology, not checked: "
            + ", ".join(sorted(ignored))
        )
    return ImportedPlan(
        mission_id=mission_id,
        legs=legs,
        provenance=provenance_of(data, label.rsplit("/", 1)[-1], tool),
        reference=reference,
        notes=findings.finish(),
    )


def _read_plans(
    all_plans: list[ET.Element],
    vehicles: Mapping[str, str],
    plans: Sequence[str],
    opts: _Options,
    legs: dict[str, list[Leg]],
    taken: dict[str, list[str]],
    label: str,
) -> set[str]:
    """Read the selected plans into ``legs`` (codename → legs) and ``taken`` (Neptus id → plan ids);
    returns the names of switched-on entities that map to no capability."""
    findings = opts.findings
    ignored: set[str] = set()
    for plan in all_plans:
        plan_id, neptus_id = plan.get("id") or "", plan.get("vehicle") or ""
        if plans and plan_id not in plans:
            continue
        if neptus_id not in vehicles:
            if plans:
                raise InputError(
                    f"{label}: plan {plan_id} is for vehicle {neptus_id!r}, which no --vehicle maps"
                )
            findings.note(
                f"plan {plan_id} (vehicle {neptus_id}) not imported: no --vehicle {neptus_id}=CODENAME"
            )
            continue
        sequence = _sequence(plan, plan_id)
        if isinstance(sequence, str):
            findings.unsupported(f"plan {plan_id}", sequence)
            continue
        nodes, unreached = sequence
        if unreached:
            findings.note(
                f"plan {plan_id}: nodes not reached from the start node are ignored: {', '.join(unreached)}"
            )
        plan_legs = []
        for node in nodes:
            leg = _maneuver_leg(node, plan_id, _text(node, "id") or "", opts, ignored)
            if leg is not None:
                plan_legs.append(leg)
        legs[vehicles[neptus_id]].extend(plan_legs)
        taken[neptus_id].append(plan_id)
    return ignored


def _check_taken(
    all_plans: list[ET.Element], taken: dict[str, list[str]], findings: Findings, label: str
) -> None:
    for neptus_id, plan_ids in taken.items():
        if not plan_ids and not any(p.get("vehicle") == neptus_id for p in all_plans):
            known = sorted({p.get("vehicle") or "" for p in all_plans})
            raise InputError(
                f"{label}: no plan for vehicle {neptus_id!r} (plans are for: {', '.join(known) or 'none'})"
            )
        if len(plan_ids) > 1:
            findings.note(
                f"vehicle {neptus_id}: {len(plan_ids)} plans imported one after the other, in file order "
                f"({', '.join(plan_ids)}); --plan ID takes only the named ones"
            )
