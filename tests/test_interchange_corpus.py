"""Every real plan file of ``../shared/external`` (QGroundControl, MAVSDK and Neptus samples) either
imports to a plan that conforms to the shapes with a fleet this test builds for it, or is refused with
a clear message naming the file — never a traceback. Skips when the folder is absent.

The folder is ``$MTRR_EXTERNAL`` when set, else ``<repo>/../shared/external``, else
``/work/shared/external``. The files are test data only and never copied into the repository.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import pytest
from click.testing import CliRunner
from rdflib import Graph, Literal, URIRef

from mtrr_kg import vocab as V
from mtrr_kg.cli import main
from mtrr_kg.errors import InputError
from mtrr_kg.interchange import import_plan
from mtrr_kg.interchange.safexml import parse_xml
from mtrr_kg.plan import read_rdf
from mtrr_kg.validation import validate_plan
from tests.conftest import REPO


def _external() -> Path | None:
    for candidate in (
        os.environ.get("MTRR_EXTERNAL"),
        REPO.parent / "shared" / "external",
        "/work/shared/external",
    ):
        if candidate and Path(candidate).is_dir():
            return Path(candidate)
    return None


EXTERNAL = _external()
FILES = sorted(
    p for p in (EXTERNAL.rglob("*") if EXTERNAL else []) if p.suffix.lower() in (".plan", ".nmisz", ".nmis")
)
pytestmark = pytest.mark.skipif(EXTERNAL is None, reason="no external plan corpus (../shared/external)")

#: Option sets each file is imported with: as given, and the most permissive.
VARIANTS = {"default": {}, "permissive": {"rpm_per_mps": 1000.0, "skip_unsupported": True}}

#: The verdict docs/interchange.md states per corpus file (default options): "imports" or a fragment
#: of the refusal. A file not listed is checked by the general rule only.
VERDICTS = {
    "qgc/ArduPilotSITL-ArduSub.plan": "imports",
    "qgc/simple_square.plan": "vehicleType 2 (MAV_TYPE_QUADROTOR) is an aerial vehicle",
    "mavsdk/qgroundcontrol_sample.plan": "vehicleType 2 (MAV_TYPE_QUADROTOR) is an aerial vehicle",
    "mavsdk/qgroundcontrol_sample_with_survey_missing_items.plan": (
        "item 2: the survey has no TransectStyleComplexItem.Items"
    ),
    "mavsdk/qgroundcontrol_sample_without_mission.plan": "the plan has no mission",
    "neptus/noptilus.nmisz": "speed 900 RPM cannot be converted",
    "neptus/apdl-noptilus.nmisz": "the Unconstrained maneuver has no equivalent action",
    "neptus/Agdenes.nmisz": "in HEIGHT (above the WGS 84 ellipsoid)",
}


def _name(path: Path) -> str:
    assert EXTERNAL is not None
    return path.relative_to(EXTERNAL).as_posix()


def _neptus_vehicles(path: Path) -> dict[str, str]:
    data = path.read_bytes()
    if data.startswith(b"PK"):
        with zipfile.ZipFile(path) as z:
            data = z.read("mission.nmis")
    root, _ = parse_xml(data, str(path))
    ids = sorted({p.get("vehicle") or "" for p in root.iter("plan")})
    return {i: f"V{n}" for n, i in enumerate(ids, start=1)}


def _vehicles(path: Path) -> list[str] | dict[str, str]:
    return ["V1"] if path.suffix == ".plan" else _neptus_vehicles(path)


def _fleet_for(plan: Graph) -> Graph:
    """A fleet whose vehicles have what the plan asks of them: the capabilities of each action's task
    type and its own needs, the vehicle class its task types require, depth enough."""
    ontology = read_rdf(REPO / "ontology" / "mtrr.ttl")
    fleet = Graph()
    for vehicle in set(plan.objects(None, V.assignedVehicle)):
        assert isinstance(vehicle, URIRef)
        mine = list(plan.subjects(V.assignedTo, vehicle))
        caps = {c for a in mine for c in plan.objects(a, V.needsCapability)}
        classes = set()
        for a in mine:
            task_type = plan.value(a, V.taskType)
            caps |= set(ontology.objects(task_type, V.requiresCapability))
            classes |= set(ontology.objects(task_type, V.requiresVehicleClass))
        depths = [
            float(d.toPython()) for a in mine for d in plan.objects(a, V.depth) if isinstance(d, Literal)
        ]
        fleet.add((vehicle, V.RDF.type, V.USV if V.USV in classes else V.AUV))
        fleet.add((vehicle, V.codename, Literal(str(vehicle).rsplit("/", 1)[-1])))
        fleet.add((vehicle, V.maxDepth, Literal(str(max(depths, default=0.0)), datatype=V.XSD.decimal)))
        for cap in caps:
            fleet.add((vehicle, V.hasCapability, cap))
    return fleet


def test_the_corpus_is_there() -> None:
    assert len(FILES) >= 8, FILES


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_corpus_file_imports_to_a_conforming_plan_or_is_refused_clearly(path: Path, variant: str) -> None:
    try:
        result = import_plan(path, vehicles=_vehicles(path), **VARIANTS[variant])  # type: ignore[arg-type]
    except InputError as exc:
        assert str(path) in str(exc), str(exc)
        verdict = VERDICTS.get(_name(path))
        if variant == "default" and verdict is not None:
            assert verdict != "imports" and verdict in str(exc), str(exc)
        return
    if variant == "default" and _name(path) in VERDICTS:
        assert VERDICTS[_name(path)] == "imports", (
            f"{_name(path)} imported; docs say: {VERDICTS[_name(path)]}"
        )
    report = validate_plan(result.graph, _fleet_for(result.graph))
    assert report.conforms, report.text()


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_corpus_file_through_the_cli_exits_0_or_2_without_a_traceback(path: Path, tmp_path: Path) -> None:
    vehicles = _vehicles(path)
    if isinstance(vehicles, list):
        args = ["import", "qgc", str(path), "--vehicle", vehicles[0]]
    else:
        args = [
            "import",
            "neptus",
            str(path),
            *[a for k, v in vehicles.items() for a in ("--vehicle", f"{k}={v}")],
        ]
    out = tmp_path / "plan.ttl"
    result = CliRunner().invoke(main, [*args, "--out", str(out)])
    assert result.exit_code in (0, 2), result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    if result.exit_code == 2:
        assert "mtrr: error:" in result.output and str(path) in result.output
        assert not out.exists()  # never a partial write
    else:
        assert read_rdf(out)
