"""Property tests: degree-minute-second coordinates parse back to what was written, and a plan
survives import → export → import in both formats (same actions)."""

from __future__ import annotations

import json
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from mtrr_kg.interchange import export_neptus_mission, export_qgc_plan, import_plan
from mtrr_kg.interchange.geodesy import format_dms, parse_angle
from tests.conftest import DATA
from tests.interchange_helpers import actions, fleet_iris, same_actions

QGC = DATA / "interchange" / "qgc"
NEPTUS = DATA / "interchange" / "neptus"

latitudes = st.floats(min_value=-90, max_value=90, allow_nan=False, allow_infinity=False)
longitudes = st.floats(min_value=-180, max_value=180, allow_nan=False, allow_infinity=False)


@given(latitudes)
def test_latitude_dms_round_trip(value: float) -> None:
    text = format_dms(value, "lat")
    assert text[-2:] == "''" and ("N" in text or "S" in text)
    assert math.isclose(parse_angle(text, "lat"), value, abs_tol=1e-9)


@given(longitudes)
def test_longitude_dms_round_trip(value: float) -> None:
    assert math.isclose(parse_angle(format_dms(value, "lon"), "lon"), value, abs_tol=1e-9)


@given(
    st.integers(0, 89),
    st.integers(0, 59),
    st.floats(0, 59.999, allow_nan=False),
    st.sampled_from("NS"),
)
def test_dms_text_is_degrees_plus_minutes_and_seconds(
    deg: int, minutes: int, seconds: float, hem: str
) -> None:
    value = parse_angle(f"{deg}{hem}{minutes}'{seconds!r}''", "lat")
    expected = deg + minutes / 60 + seconds / 3600
    assert math.isclose(value, expected if hem == "N" else -expected, abs_tol=1e-12)


@given(st.text(max_size=30))
def test_any_text_parses_or_is_a_value_error(text: str) -> None:
    try:
        value = parse_angle(text, "lon")
    except ValueError as exc:
        assert "longitude" in str(exc)
    else:
        assert -180 <= value <= 180


def _qgc_doc(
    points: list[tuple[float, float, float]], speeds: list[float | None], loiter: float | None
) -> bytes:
    items = []
    for (lat, lon, depth), speed in zip(points, speeds, strict=True):
        if speed is not None:
            items.append(
                {"type": "SimpleItem", "command": 178, "frame": 2, "params": [1, speed, -1, 0, 0, 0, 0]}
            )
        items.append(
            {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, lat, lon, -depth]}
        )
    if loiter is not None:
        lat, lon, depth = points[-1]
        items.append(
            {"type": "SimpleItem", "command": 19, "frame": 3, "params": [loiter, 0, 0, 0, lat, lon, -depth]}
        )
    doc = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "vehicleType": 12,
            "items": items,
            "plannedHomePosition": [points[0][0], points[0][1], 0],
        },
    }
    return json.dumps(doc).encode()


waypoints = st.lists(
    st.tuples(
        st.floats(-80, 80, allow_nan=False),
        st.floats(-179, 179, allow_nan=False),
        st.floats(0, 90, allow_nan=False),
    ),
    min_size=1,
    max_size=6,
)


@settings(max_examples=40, deadline=None)
@given(
    waypoints,
    st.lists(st.one_of(st.none(), st.floats(0.1, 5, allow_nan=False)), min_size=6, max_size=6),
    st.one_of(st.none(), st.floats(0, 3600, allow_nan=False)),
)
def test_qgc_round_trip_gives_the_same_actions(
    points: list[tuple[float, float, float]], speeds: list[float | None], loiter: float | None
) -> None:
    data = _qgc_doc(points, speeds[: len(points)], loiter)
    first = import_plan(data, "gen.plan", vehicles=["SUB"], fleet=fleet_iris(), mission_id="m")
    text, _ = export_qgc_plan(first.graph, "m", "SUB")
    second = import_plan(text.encode(), "again.plan", vehicles=["SUB"], fleet=fleet_iris(), mission_id="m")
    assert same_actions(actions(first.graph), actions(second.graph))


def test_qgc_survey_round_trip_gives_the_same_actions() -> None:
    first = import_plan(QGC / "survey.plan", vehicles=["SUB"], fleet=fleet_iris(), mission_id="m")
    text, _ = export_qgc_plan(first.graph, "m", "SUB")
    assert json.loads(text)["mission"]["items"][0]["complexItemType"] == "survey"
    second = import_plan(text.encode(), "again.plan", vehicles=["SUB"], fleet=fleet_iris(), mission_id="m")
    assert same_actions(actions(first.graph), actions(second.graph))


_ROWS = """<?xml version="1.0"?>
<mission-def><header><id>m</id></header><definitions/><body>
<plan id="p" vehicle="auv-1"><graph>
<node start="true"><id>Rows1</id><maneuver><RowsManeuver kind="automatic">
<basePoint type="pointType"><point><coordinate>
<latitude>{lat}</latitude><longitude>{lon}</longitude></coordinate><z>{depth!r}</z><zunits>DEPTH</zunits></point></basePoint>
<width>{width!r}</width><length>{length!r}</length><hstep>{hstep!r}</hstep><bearing>{bearing!r}</bearing>
<firstCurveRight>{right}</firstCurveRight><speed unit="m/s">{speed!r}</speed></RowsManeuver></maneuver>
{actions}</node>
<node><id>Loiter1</id><maneuver><Loiter kind="automatic"><basePoint type="pointType"><point><coordinate>
<latitude>{lat}</latitude><longitude>{lon}</longitude></coordinate><z>0.0</z><zunits>DEPTH</zunits></point></basePoint>
<duration>{duration!r}</duration></Loiter></maneuver></node>
<edge><source>Rows1</source><target>Loiter1</target></edge>
</graph></plan></body></mission-def>
"""
_SIDESCAN = (
    "<actions><start-actions><messages><SetEntityParameters><name>Sidescan</name><params><EntityParameter>"
    "<name>Active</name><value>true</value></EntityParameter></params></SetEntityParameters></messages>"
    "</start-actions></actions>"
)


@settings(max_examples=30, deadline=None)
@given(
    lat=st.floats(-70, 70, allow_nan=False),
    lon=st.floats(-179, 179, allow_nan=False),
    depth=st.floats(0, 50, allow_nan=False),
    rows=st.integers(1, 6),
    hstep=st.floats(5, 50, allow_nan=False),
    length=st.floats(10, 300, allow_nan=False),
    bearing=st.floats(0, 359.9, allow_nan=False),
    right=st.booleans(),
    speed=st.floats(0.2, 3, allow_nan=False),
    duration=st.floats(0, 600, allow_nan=False),
    sidescan=st.booleans(),
)
def test_neptus_round_trip_gives_the_same_actions(
    lat: float,
    lon: float,
    depth: float,
    rows: int,
    hstep: float,
    length: float,
    bearing: float,
    right: bool,
    speed: float,
    duration: float,
    sidescan: bool,
) -> None:
    xml = _ROWS.format(
        lat=format_dms(lat, "lat"),
        lon=format_dms(lon, "lon"),
        depth=depth,
        width=(rows - 1) * hstep,
        length=length,
        hstep=hstep,
        bearing=bearing,
        right=str(right).lower(),
        speed=speed,
        duration=duration,
        actions=_SIDESCAN if sidescan else "",
    )
    first = import_plan(
        xml.encode(), "gen.nmis", vehicles={"auv-1": "SUB"}, fleet=fleet_iris(), mission_id="m"
    )
    payload, notes = export_neptus_mission(first.graph, "m", {"SUB": "auv-1"})
    assert not [n for n in notes if "not a regular rows pattern" in n]
    second = import_plan(
        payload, "again.nmisz", vehicles={"auv-1": "SUB"}, fleet=fleet_iris(), mission_id="m"
    )
    # metres on the local plane: 1e-7 degrees is about a centimetre
    assert same_actions(actions(first.graph), actions(second.graph), tolerance_deg=1e-7)
