"""QGroundControl import, one fixture per mapping rule and per malformed case (tests/data/interchange/qgc)."""

from __future__ import annotations

from typing import Any

import pytest
from shapely.geometry import Point, Polygon

from mtrr_kg import vocab as V
from mtrr_kg.errors import InputError
from mtrr_kg.interchange import import_plan
from mtrr_kg.plan import parse_mission
from mtrr_kg.validation import validate_plan
from tests.conftest import DATA
from tests.interchange_helpers import actions, fleet, fleet_iris

QGC = DATA / "interchange" / "qgc"


def load(name: str, vehicle: str = "SUB", **kw: object) -> list[dict[str, Any]]:
    result = import_plan(QGC / name, vehicles=[vehicle], fleet=fleet_iris(), **kw)  # type: ignore[arg-type]
    return actions(result.graph)


def refused(name: str, **kw: object) -> str:
    with pytest.raises(InputError) as info:
        import_plan(QGC / name, vehicles=["SUB"], fleet=fleet_iris(), **kw)  # type: ignore[arg-type]
    message = str(info.value)
    assert name in message
    return message


def test_waypoint_of_a_submarine_is_a_transit_with_a_goto_and_negative_altitude_is_depth() -> None:
    high, low = load("waypoint-submarine.plan")
    assert (high["level"], high["type"], low["level"], low["type"]) == (
        "high",
        "TRANSIT",
        "low",
        "GOTO_WAYPOINT",
    )
    assert low["depth"] == 5.0 and high["depth"] == 5.0 and low["altitude"] is None
    assert low["geom"].equals(Point(10.351, 63.441)) and low["parent"] is not None


def test_altitude_above_mean_sea_level_is_a_depth_below_the_planned_home() -> None:
    _, low = load("waypoint-amsl.plan")  # home at 10 m AMSL, item at 4 m AMSL
    assert low["depth"] == 6.0


def test_altitude_above_terrain_is_an_altitude_above_the_seabed() -> None:
    _, low = load("waypoint-terrain.plan")
    assert (low["depth"], low["altitude"]) == (None, 3.0)


def test_surface_vessel_altitude_is_ignored_and_noted() -> None:
    result = import_plan(QGC / "waypoint-boat.plan", vehicles=["BOAT"], fleet=fleet_iris())
    (_, low) = actions(result.graph)
    assert (low["depth"], low["altitude"]) == (None, None)
    assert any("surface vessel" in n for n in result.notes)


def test_loiter_time_is_a_hover_with_its_duration() -> None:
    high, low = load("loiter-time.plan")
    assert (high["type"], low["type"], high["duration"], low["duration"], low["depth"]) == (
        "HOVER",
        "HOVER",
        45.0,
        45.0,
        8.0,
    )


def test_unlimited_loiter_is_a_hover_without_duration() -> None:
    high, low = load("loiter-unlimited.plan")
    assert (high["type"], high["duration"], low["duration"]) == ("HOVER", None, None)


def test_change_speed_sets_the_speed_of_the_actions_after_it_until_reset() -> None:
    lows = [a for a in load("change-speed.plan") if a["level"] == "low"]
    assert [a["speed"] for a in lows] == [None, 1.5, 1.5, None]


def test_return_to_launch_is_a_transit_to_the_planned_home() -> None:
    rows = load("return-to-launch.plan")
    home = [a for a in rows if a["level"] == "high"][-1]
    assert home["type"] == "TRANSIT" and home["geom"].equals(Point(10.35, 63.44)) and home["depth"] == 0.0


def test_survey_is_a_survey_over_its_polygon_with_rows_and_crossings() -> None:
    rows = load("survey.plan")
    (high,) = [a for a in rows if a["level"] == "high"]
    assert high["type"] == "SURVEY" and isinstance(high["geom"], Polygon)
    assert high["geom"].equals(
        Polygon([(10.35, 63.441), (10.354, 63.441), (10.354, 63.443), (10.35, 63.443)])
    )
    steps = [a["type"] for a in rows if a["level"] == "low"]
    assert steps == [
        "GOTO_WAYPOINT",
        "FOLLOW_ROW",
        "GOTO_WAYPOINT",
        "FOLLOW_ROW",
        "GOTO_WAYPOINT",
        "FOLLOW_ROW",
    ]
    assert {a["depth"] for a in rows} == {6.0}


def test_survey_camera_commands_are_dropped_with_a_note() -> None:
    result = import_plan(QGC / "survey.plan", vehicles=["SUB"], fleet=fleet_iris())
    assert any("camera commands are dropped" in n for n in result.notes)


def test_inclusion_geofence_is_the_operating_area() -> None:
    result = import_plan(QGC / "geofence.plan", vehicles=["SUB"], fleet=fleet_iris())
    mission = parse_mission(result.graph)
    assert mission.area_wkt is not None and Polygon(
        [(10.33, 63.43), (10.40, 63.43), (10.40, 63.46), (10.33, 63.46)]
    ).equals(__import__("shapely").wkt.loads(mission.area_wkt))
    assert mission.reference_wkt == "POINT(10.35 63.44)"
    assert "1 rally point(s) not imported: a plan has no safe-return points" in result.notes


def test_commands_without_marine_meaning_are_refused_by_item_number() -> None:
    message = refused("takeoff.plan")
    assert "item 1 (MAV_CMD_NAV_TAKEOFF)" in message and "take-off" in message
    assert "item 3 (MAV_CMD_IMAGE_START_CAPTURE)" in message and "--skip-unsupported" in message


def test_skip_unsupported_imports_the_rest_and_lists_the_skipped_items() -> None:
    result = import_plan(QGC / "takeoff.plan", vehicles=["SUB"], fleet=fleet_iris(), skip_unsupported=True)
    assert [a["type"] for a in actions(result.graph)] == ["TRANSIT", "GOTO_WAYPOINT"]
    skipped = [n for n in result.notes if n.startswith("skipped")]
    assert len(skipped) == 2 and "item 1" in skipped[0]


@pytest.mark.parametrize(
    ("name", "fragment"),
    [
        ("aerial.plan", "vehicleType 2 (MAV_TYPE_QUADROTOR) is an aerial vehicle"),
        ("above-surface.plan", "item 1 (MAV_CMD_NAV_WAYPOINT): altitude +5 m is above the surface"),
        ("waypoint-hold.plan", "item 1 (MAV_CMD_NAV_WAYPOINT): a hold of 10 s"),
        ("jump.plan", "item 2 (MAV_CMD_DO_JUMP): a jump makes a loop"),
        ("exclusion-fence.plan", "geoFence polygon 2: an exclusion zone"),
    ],
)
def test_refusals_name_what_and_where(name: str, fragment: str) -> None:
    assert fragment in refused(name)


@pytest.mark.parametrize(
    ("name", "fragment"),
    [
        ("not-json.plan", "JSON syntax error, line 1"),
        ("wrong-filetype.plan", "fileType is 'GeoFence', expected \"Plan\""),
        ("wrong-version.plan", "plan file version 2, expected 1"),
        ("mission-version.plan", "mission version 1, expected 2"),
        ("no-mission.plan", "the plan has no mission"),
        ("no-items.plan", "the mission has no items"),
        ("empty-items.plan", "mission items must be a non-empty list"),
        ("survey-missing-items.plan", "item 1: the survey has no TransectStyleComplexItem.Items"),
        ("bad-params.plan", "item 1 (MAV_CMD_NAV_WAYPOINT): params must be a list of 7 values"),
        ("bad-latitude.plan", "outside ±90° latitude"),
        ("bad-item-type.plan", "item 1: type 'FancyItem', expected SimpleItem or ComplexItem"),
    ],
)
def test_malformed_files_are_input_errors_naming_what_is_wrong(name: str, fragment: str) -> None:
    assert fragment in refused(name)


def test_malformed_stays_malformed_with_skip_unsupported() -> None:
    assert "no TransectStyleComplexItem.Items" in refused("survey-missing-items.plan", skip_unsupported=True)


def test_import_records_provenance_with_prov() -> None:
    result = import_plan(QGC / "waypoint-submarine.plan", vehicles=["SUB"], fleet=fleet_iris())
    g = result.graph
    plan = next(g.subjects(V.RDF.type, V.MissionPlan))
    activity = g.value(plan, V.PROV.wasGeneratedBy)
    source = g.value(plan, V.PROV.wasDerivedFrom)
    assert (activity, V.RDF.type, V.PlanImport) in g and (activity, V.PROV.used, source) in g
    assert g.value(activity, V.PROV.endedAtTime) is not None
    import hashlib

    assert (
        str(g.value(source, V.sha256))
        == hashlib.sha256((QGC / "waypoint-submarine.plan").read_bytes()).hexdigest()
    )
    assert str(g.value(source, V.fileName)) == "waypoint-submarine.plan"
    tool = g.value(source, V.PROV.wasAttributedTo)
    assert str(g.value(tool, V.RDFS.label)) == "QGroundControl"


def test_imported_plans_conform_to_the_shapes() -> None:
    for name in ("waypoint-submarine.plan", "survey.plan", "change-speed.plan", "geofence.plan"):
        graph = import_plan(QGC / name, vehicles=["SUB"], fleet=fleet_iris()).graph
        report = validate_plan(graph, fleet())
        assert report.conforms, f"{name}: {report.text()}"


def test_loiter_of_an_auv_is_explained_by_validation_hover_is_for_surface_vehicles() -> None:
    graph = import_plan(QGC / "loiter-time.plan", vehicles=["SUB"], fleet=fleet_iris()).graph
    report = validate_plan(graph, fleet())
    assert not report.conforms and "HOVER needs a vehicle of class USV; SUB is not one" in report.text()


def test_unknown_vehicle_codename_is_named() -> None:
    with pytest.raises(InputError, match="vehicle 'NOPE' is not in the fleet"):
        import_plan(QGC / "waypoint-submarine.plan", vehicles=["NOPE"], fleet=fleet_iris())


def test_a_hover_duration_reaches_the_dispatched_task_params() -> None:
    """The hold time of an imported loiter is sent to the vehicle (task params ``duration``)."""
    from jsonschema import Draft202012Validator

    from mtrr_kg.fleet import build_virtual_vehicles
    from mtrr_kg.plan import parse_fleet
    from mtrr_kg.protocol import SCHEMAS, task_message
    from mtrr_kg.store.graph import open_graph_store

    graph = import_plan(QGC / "loiter-time.plan", vehicles=["BOAT"], fleet=fleet_iris(), mission_id="m").graph
    store = open_graph_store("memory:")
    store.add((s, p, o, V.mission_graph("m")) for s, p, o in graph)
    store.add((s, p, o, V.FLEET_GRAPH) for s, p, o in fleet())
    boat = fleet_iris()["BOAT"]
    (vv,) = build_virtual_vehicles(store, "m", {boat: parse_fleet(fleet())[boat]}).values()
    (task,) = vv.tasks
    assert (vv.level, task.type, task.params["duration"]) == ("high", "HOVER", 45.0)
    message = task_message(task)
    Draft202012Validator(SCHEMAS["task"]).validate(message)
    assert message["params"]["duration"] == 45.0


def _doc_with(change: str) -> bytes:
    import json

    doc = json.loads((QGC / "geofence.plan").read_text())
    if change == "vehicle-type-list":
        doc["mission"]["vehicleType"] = [12]
    elif change == "frame-list":
        doc["mission"]["items"][0]["frame"] = [3]
    elif change == "circles-number":
        doc["geoFence"]["circles"] = 5
    elif change == "polygons-object":
        doc["geoFence"]["polygons"] = {"polygon": []}
    return json.dumps(doc).encode()


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ("vehicle-type-list", "vehicleType [12] is not a marine vehicle"),
        ("frame-list", "frame [3] is not a global frame"),
        ("circles-number", "geoFence: circles must be a list"),
        ("polygons-object", "geoFence: polygons must be a list"),
    ],
)
def test_values_of_the_wrong_json_type_are_input_errors(change: str, fragment: str) -> None:
    """Regressions found by tests/test_interchange_fuzz.py (they raised TypeError)."""
    with pytest.raises(InputError) as info:
        import_plan(_doc_with(change), "odd.plan", vehicles=["SUB"])
    assert fragment in str(info.value) and "odd.plan" in str(info.value)


def test_load_plan_detects_the_format_from_name_or_content() -> None:
    """The console's entry point: bytes and a file name, or bytes alone."""
    from mtrr_kg.interchange import detect_format, load_plan

    qgc = (QGC / "waypoint-submarine.plan").read_bytes()
    neptus = (DATA / "interchange" / "neptus" / "goto.nmis").read_bytes()
    assert detect_format(qgc) == "qgc" and detect_format(neptus) == "neptus"
    assert detect_format(b"PK\x03\x04") == "neptus" and detect_format(b"", "x.nmisz") == "neptus"
    graph = load_plan(qgc, "upload", vehicles=["SUB"], fleet=fleet_iris())
    assert [a["type"] for a in actions(graph)] == ["TRANSIT", "GOTO_WAYPOINT"]
    graph = load_plan(neptus, None, vehicles=["auv-1=SUB"], fleet=fleet(), mission_id="m")
    assert parse_mission(graph).mission_id == "m"
    with pytest.raises(InputError, match="neither a QGroundControl plan"):
        load_plan(b"hello", "notes.txt", vehicles=["SUB"])


def test_deeply_nested_json_is_an_input_error() -> None:
    """json raises RecursionError, not JSONDecodeError, for very deep nesting."""
    with pytest.raises(
        InputError, match=r"deep\.plan: not a QGroundControl plan: the JSON is nested too deeply"
    ):
        import_plan(b"[" * 200_000, "deep.plan", vehicles=["SUB"])
