"""`mtrr import` and `mtrr export` on the command line: exit codes, messages, whole-file writes, and
export from a plan file or from the graph store."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

from click.testing import CliRunner, Result

from mtrr_kg import vocab
from mtrr_kg.cli import main
from mtrr_kg.plan import parse_mission, read_rdf
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.validation import validate_plan
from tests.conftest import DATA, EXAMPLES
from tests.interchange_helpers import actions, same_actions

QGC = DATA / "interchange" / "qgc"
NEPTUS = DATA / "interchange" / "neptus"
FLEET = str(EXAMPLES / "fleet.ttl")


def run(*args: str) -> Result:
    return CliRunner().invoke(main, list(args))


def test_import_qgc_writes_a_plan_the_example_fleet_validates(tmp_path: Path) -> None:
    out = tmp_path / "survey.ttl"
    result = run(
        "import", "qgc", str(QGC / "survey.plan"), "--vehicle", "NTNU", "--fleet", FLEET, "--out", str(out)
    )
    assert result.exit_code == 0, result.output
    assert "mission survey: plan written to" in result.output and "mtrr: note:" in result.output
    plan = read_rdf(out)
    assert parse_mission(plan).mission_id == "survey"
    assert validate_plan(plan, read_rdf(EXAMPLES / "fleet.ttl")).conforms


def test_import_without_out_prints_turtle_and_mission_sets_the_id() -> None:
    result = run(
        "import", "qgc", str(QGC / "waypoint-submarine.plan"), "--vehicle", "NTNU", "--mission", "m-7"
    )
    assert result.exit_code == 0 and '"m-7"' in result.output and "no fleet given" in result.output


def test_malformed_file_exits_2_naming_it_and_leaves_the_output_untouched(tmp_path: Path) -> None:
    out = tmp_path / "plan.ttl"
    out.write_text("previous plan\n")
    result = run("import", "qgc", str(QGC / "no-items.plan"), "--vehicle", "NTNU", "--out", str(out))
    assert result.exit_code == 2 and "no-items.plan: the mission has no items" in result.output
    assert "Traceback" not in result.output and out.read_text() == "previous plan\n"
    assert [p.name for p in tmp_path.iterdir()] == ["plan.ttl"]  # no temporary file left behind


def test_refused_items_exit_2_and_skip_unsupported_imports_the_rest(tmp_path: Path) -> None:
    refused = run("import", "qgc", str(QGC / "takeoff.plan"), "--vehicle", "NTNU")
    assert refused.exit_code == 2 and "item 1 (MAV_CMD_NAV_TAKEOFF)" in refused.output
    skipped = run("import", "qgc", str(QGC / "takeoff.plan"), "--vehicle", "NTNU", "--skip-unsupported")
    assert skipped.exit_code == 0 and "mtrr: note: skipped item 1 (MAV_CMD_NAV_TAKEOFF)" in skipped.output


def test_import_neptus_maps_vehicles_and_names_a_bad_mapping(tmp_path: Path) -> None:
    out = tmp_path / "rows.ttl"
    ok = run(
        "import",
        "neptus",
        str(NEPTUS / "rows.nmis"),
        "--vehicle",
        "auv-1=PORTO1",
        "--fleet",
        FLEET,
        "--out",
        str(out),
    )
    assert ok.exit_code == 0, ok.output
    assert validate_plan(read_rdf(out), read_rdf(EXAMPLES / "fleet.ttl")).conforms
    bad = run("import", "neptus", str(NEPTUS / "rows.nmis"), "--vehicle", "PORTO1")
    assert bad.exit_code == 2 and "--vehicle 'PORTO1': write NEPTUS_ID=CODENAME" in bad.output
    rpm = run(
        "import", "neptus", str(NEPTUS / "rpm.nmis"), "--vehicle", "auv-1=PORTO1", "--rpm-per-mps", "500"
    )
    assert rpm.exit_code == 0 and "mtrr:speed 2.0" in rpm.output


def test_export_qgc_from_a_plan_file_round_trips(tmp_path: Path) -> None:
    plan, exported = tmp_path / "survey.ttl", tmp_path / "out.plan"
    assert (
        run(
            "import",
            "qgc",
            str(QGC / "survey.plan"),
            "--vehicle",
            "NTNU",
            "--fleet",
            FLEET,
            "--out",
            str(plan),
        ).exit_code
        == 0
    )
    result = run("export", "qgc", "survey", "NTNU", "--plan", str(plan), "--out", str(exported))
    assert result.exit_code == 0, result.output
    doc = json.loads(exported.read_text())
    assert doc["fileType"] == "Plan" and doc["mission"]["vehicleType"] == 12
    again = tmp_path / "again.ttl"
    assert (
        run(
            "import",
            "qgc",
            str(exported),
            "--vehicle",
            "NTNU",
            "--fleet",
            FLEET,
            "--mission",
            "survey",
            "--out",
            str(again),
        ).exit_code
        == 0
    )
    assert same_actions(actions(read_rdf(plan)), actions(read_rdf(again)))


def test_export_names_an_unknown_vehicle_or_mission(tmp_path: Path) -> None:
    out = tmp_path / "x.plan"
    unknown = run(
        "export", "qgc", "trial", "NOPE", "--plan", str(EXAMPLES / "plan-trial.ttl"), "--out", str(out)
    )
    assert unknown.exit_code == 2 and "no vehicle 'NOPE'" in unknown.output and not out.exists()
    other = run(
        "export", "qgc", "other", "NTNU", "--plan", str(EXAMPLES / "plan-trial.ttl"), "--out", str(out)
    )
    assert other.exit_code == 2 and "the plan is mission 'trial', not 'other'" in other.output


def test_export_a_turtle_example_plan_to_both_formats(tmp_path: Path) -> None:
    """A plan written by hand (the trial's) exports: QGroundControl per vehicle, Neptus for all."""
    qgc = tmp_path / "porto1.plan"
    assert (
        run(
            "export",
            "qgc",
            "trial",
            "PORTO1",
            "--plan",
            str(EXAMPLES / "plan-trial.ttl"),
            "--fleet",
            FLEET,
            "--out",
            str(qgc),
        ).exit_code
        == 0
    )
    items = json.loads(qgc.read_text())["mission"]["items"]
    assert any(i["type"] == "ComplexItem" for i in items)
    nmisz = tmp_path / "trial.nmisz"
    result = run(
        "export",
        "neptus",
        "trial",
        "--plan",
        str(EXAMPLES / "plan-trial.ttl"),
        "--fleet",
        FLEET,
        "--out",
        str(nmisz),
    )
    assert result.exit_code == 0, result.output
    xml = zipfile.ZipFile(nmisz).read("mission.nmis").decode()
    assert xml.count("<plan ") == 4 and "<RowsManeuver" in xml and "<Loiter" in xml


def test_export_reads_the_mission_from_the_graph_store(tmp_path: Path) -> None:
    plan = read_rdf(EXAMPLES / "plan-fig4.ttl")
    mission_id = parse_mission(plan).mission_id
    fleet = read_rdf(EXAMPLES / "fleet.ttl")
    store = open_graph_store(f"oxigraph:{tmp_path / 'graph'}")
    store.add([(s, p, o, vocab.mission_graph(mission_id)) for s, p, o in plan])
    store.add([(s, p, o, vocab.FLEET_GRAPH) for s, p, o in fleet])
    store.close()
    vehicles = {str(c) for c in fleet.objects(None, vocab.codename)}
    assigned = {str(fleet.value(v, vocab.codename)) for v in plan.objects(None, vocab.assignedVehicle)}
    codename = sorted(assigned & vehicles)[0]
    out = tmp_path / "fig4.nmisz"
    result = run(
        "export", "neptus", mission_id, "--graph", f"oxigraph:{tmp_path / 'graph'}", "--out", str(out)
    )
    assert result.exit_code == 0, result.output
    assert f'vehicle="{codename}"' in zipfile.ZipFile(out).read("mission.nmis").decode()
    missing = run("export", "neptus", "nope", "--graph", f"oxigraph:{tmp_path / 'graph'}", "--out", str(out))
    assert missing.exit_code == 2 and "no mission 'nope' in the graph store" in missing.output
