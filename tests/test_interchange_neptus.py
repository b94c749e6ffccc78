"""Neptus import, one fixture per mapping rule and per malformed case (tests/data/interchange/neptus)."""

from __future__ import annotations

import io
import math
import zipfile
from pathlib import Path

import pytest
from shapely.geometry import Point, Polygon

from mtrr_kg.errors import InputError
from mtrr_kg.interchange import import_plan
from mtrr_kg.interchange.geodesy import Position, distance_m
from mtrr_kg.validation import validate_plan
from tests.conftest import DATA
from tests.interchange_helpers import actions, fleet, fleet_iris

NEPTUS = DATA / "interchange" / "neptus"
HOME_LAT = 63 + 26 / 60 + 30 / 3600  # 63N26'30.0''
HOME_LON = 10 + 21 / 60 + 10 / 3600  # 10E21'10.0''


def load(name: str, vehicle: str = "SUB", **kw: object) -> list[dict[str, object]]:
    result = import_plan(NEPTUS / name, vehicles={"auv-1": vehicle}, fleet=fleet_iris(), **kw)  # type: ignore[arg-type]
    return actions(result.graph)


def refused(name: str, **kw: object) -> str:
    with pytest.raises(InputError) as info:
        import_plan(NEPTUS / name, vehicles={"auv-1": "SUB"}, fleet=fleet_iris(), **kw)  # type: ignore[arg-type]
    message = str(info.value)
    assert name in message
    return message


def point(row: dict[str, object]) -> Position:
    geom = row["geom"]
    assert isinstance(geom, Point)
    return Position(geom.y, geom.x)


def test_goto_is_a_transit_with_dms_coordinates_depth_and_speed() -> None:
    high, low = load("goto.nmis")
    assert (high["type"], low["type"], low["depth"], low["speed"]) == ("TRANSIT", "GOTO_WAYPOINT", 5.0, 1.5)
    assert math.isclose(point(low).lat, HOME_LAT, abs_tol=1e-12)
    assert math.isclose(point(low).lon, HOME_LON, abs_tol=1e-12)


def test_decimal_degrees_are_read_too() -> None:
    _, low = load("goto-decimal.nmis")
    assert math.isclose(point(low).lat, 63.4416666667) and math.isclose(point(low).lon, 10.3527777778)


def test_zunits_altitude_is_an_altitude_above_the_bottom() -> None:
    _, low = load("goto-altitude.nmis")
    assert (low["depth"], low["altitude"]) == (None, 3.0)


def test_offsets_displace_the_point_in_metres() -> None:
    _, low = load("goto-offsets.nmis")
    moved = point(low)
    assert moved.lat > HOME_LAT and moved.lon > HOME_LON
    assert math.isclose(distance_m(Position(HOME_LAT, HOME_LON), moved), math.hypot(100, 50), rel_tol=1e-6)


def test_loiter_is_a_hover_with_its_duration() -> None:
    high, low = load("loiter.nmis")
    assert (high["type"], low["type"], high["duration"], low["duration"]) == ("HOVER", "HOVER", 120.0, 120.0)


def test_station_keeping_is_a_hover_and_duration_zero_means_no_limit() -> None:
    high, low = load("stationkeeping.nmis")
    assert (high["type"], low["type"], low["duration"], low["depth"]) == ("HOVER", "HOVER", None, 0.0)


def test_rows_maneuver_is_a_survey_with_rows_as_follow_row() -> None:
    rows = load("rows.nmis")
    high = rows[0]
    assert high["type"] == "SURVEY" and isinstance(high["geom"], Polygon)
    steps = [r for r in rows if r["level"] == "low"]
    # width 40 / hstep 20: three rows of 100 m along bearing 90 (east), stepping to the right (south)
    assert [s["type"] for s in steps] == [
        "GOTO_WAYPOINT",
        "FOLLOW_ROW",
        "GOTO_WAYPOINT",
        "FOLLOW_ROW",
        "GOTO_WAYPOINT",
        "FOLLOW_ROW",
    ]
    p = [point(s) for s in steps]
    assert math.isclose(distance_m(p[0], p[1]), 100, rel_tol=1e-6) and math.isclose(
        distance_m(p[1], p[2]), 20, rel_tol=1e-6
    )
    assert p[1].lon > p[0].lon and p[2].lat < p[1].lat and p[3].lon < p[2].lon
    # the survey area is the 100 m x 40 m rectangle the rows cover
    assert all(high["geom"].buffer(1e-9).contains(s["geom"]) for s in steps)
    corners = list(high["geom"].exterior.coords)
    assert math.isclose(
        distance_m(Position(corners[0][1], corners[0][0]), Position(corners[3][1], corners[3][0])),
        40,
        rel_tol=1e-6,
    )


def test_rows_first_curve_left_steps_to_the_other_side() -> None:
    steps = [r for r in load("rows-left.nmis") if r["level"] == "low"]
    assert point(steps[2]).lat > point(steps[1]).lat


def test_sensor_activations_are_capabilities_validation_checks() -> None:
    result = import_plan(NEPTUS / "sensors.nmis", vehicles={"auv-1": "PLAIN"}, fleet=fleet_iris())
    high = actions(result.graph, "high")[0]
    assert high["needs"] == ["MultibeamSonar", "SideScanSonar"]  # CTD inactive; DVL has no capability
    assert any("DVL" in n for n in result.notes)
    report = validate_plan(result.graph, fleet())
    assert "this action needs the capability MultibeamSonar, which PLAIN lacks" in report.text()
    with_sensors = import_plan(NEPTUS / "sensors.nmis", vehicles={"auv-1": "SUB"}, fleet=fleet_iris()).graph
    assert validate_plan(with_sensors, fleet()).conforms


def test_the_maneuver_graph_is_followed_from_its_start_node() -> None:
    highs = actions(import_plan(NEPTUS / "sequence.nmis", vehicles={"auv-1": "SUB"}).graph, "high")
    assert [h["type"] for h in highs] == ["TRANSIT", "HOVER", "TRANSIT"]


def test_rpm_is_refused_unless_a_factor_is_given() -> None:
    assert "speed 1000 RPM cannot be converted without a vehicle model (--rpm-per-mps)" in refused("rpm.nmis")
    _, low = load("rpm.nmis", rpm_per_mps=800.0)
    assert low["speed"] == 1.25


def test_percent_speed_is_refused() -> None:
    assert "speed 50 % cannot be converted to m/s" in refused("percent.nmis")


def test_height_is_refused_as_no_depth() -> None:
    assert "plan p1, node Goto1 (Goto): z 100 m in HEIGHT" in refused("height.nmis")


@pytest.mark.parametrize(
    ("name", "fragment"),
    [
        ("branch.nmis", "plan p1: node Goto1 has 2 transitions (to Goto2, Goto3): a branch"),
        ("loop.nmis", "plan p1: the transitions loop back to node Goto1"),
        ("yoyo.nmis", "plan p1, node YoYo1 (YoYo): the YoYo maneuver has no equivalent action"),
    ],
)
def test_branches_loops_and_unsupported_maneuvers_are_named(name: str, fragment: str) -> None:
    assert fragment in refused(name)


def test_skip_unsupported_keeps_the_supported_maneuvers() -> None:
    rows = load("yoyo.nmis", skip_unsupported=True)
    assert [r["type"] for r in rows] == ["TRANSIT", "GOTO_WAYPOINT"]


def test_plans_of_a_vehicle_follow_each_other_and_plan_selects() -> None:
    result = import_plan(NEPTUS / "two-plans.nmis", vehicles={"auv-1": "SUB"}, fleet=fleet_iris())
    assert len(actions(result.graph, "high")) == 2
    assert any("plan other (vehicle auv-2) not imported" in n for n in result.notes)
    assert any("2 plans imported one after the other" in n for n in result.notes)
    only = import_plan(NEPTUS / "two-plans.nmis", vehicles={"auv-1": "SUB"}, plans=["second"])
    assert len(actions(only.graph, "high")) == 1


def test_unknown_plan_and_unmapped_vehicle_are_named() -> None:
    assert "no plan 'third' (plans: first, second, other)" in refused("two-plans.nmis", plans=["third"])
    with pytest.raises(InputError, match="no plan for vehicle 'auv-9'"):
        import_plan(NEPTUS / "goto.nmis", vehicles={"auv-9": "SUB"})


@pytest.mark.parametrize(
    ("name", "fragment"),
    [
        ("not-xml.nmis", "not well-formed XML, line 1"),
        ("entities.nmis", "declares a document type or entities, which are refused"),
        ("wrong-root.nmis", "the root element is <plan-def>, expected <mission-def>"),
        ("no-start.nmis", "plan p1: 0 start nodes"),
        ("bad-dms.nmis", "latitude \"63E26'30.0''\" has hemisphere E"),
        ("bad-minutes.nmis", "minutes and seconds must be below 60"),
        ("negative-depth.nmis", "depth -3 m is negative"),
        ("no-point.nmis", "the maneuver has no finalPoint/point"),
    ],
)
def test_malformed_files_are_input_errors_naming_what_is_wrong(name: str, fragment: str) -> None:
    assert fragment in refused(name)


def test_an_unknown_xml_encoding_is_an_input_error() -> None:
    """Found by tests/test_interchange_fuzz.py: expat raised LookupError."""
    data = b'<?xml version="1.0" encoding="TF-8"?>\n<mission-def/>\n'
    with pytest.raises(InputError, match=r"odd\.nmis: the XML declaration names an unknown encoding"):
        import_plan(data, "odd.nmis", vehicles={"auv-1": "SUB"})


def test_nmisz_archive_is_read_and_a_missing_member_is_named(tmp_path: Path) -> None:
    archive = tmp_path / "goto.nmisz"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("mission.nmis", (NEPTUS / "goto.nmis").read_bytes())
    assert [a["type"] for a in actions(import_plan(archive, vehicles={"auv-1": "SUB"}).graph)] == [
        "TRANSIT",
        "GOTO_WAYPOINT",
    ]
    empty = io.BytesIO()
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("other.xml", "<x/>")
    with pytest.raises(
        InputError, match=r"upload.nmisz: the archive has no mission.nmis \(it holds other.xml\)"
    ):
        import_plan(empty.getvalue(), "upload.nmisz", vehicles={"auv-1": "SUB"})
    with pytest.raises(InputError, match=r"not a readable \.nmisz archive"):
        import_plan(b"PK\x03\x04garbage", "bad.nmisz", vehicles={"auv-1": "SUB"})


def test_neptus_version_is_the_tool_named_in_provenance() -> None:
    from mtrr_kg import vocab as V

    g = import_plan(NEPTUS / "goto.nmis", vehicles={"auv-1": "SUB"}).graph
    assert {str(o) for o in g.objects(None, V.RDFS.label)} >= {"Neptus 4.3.0-test"}
