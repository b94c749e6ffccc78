"""``mtrr import qgc|neptus`` and ``mtrr export qgc|neptus``: plans from and to QGroundControl and
Neptus (docs/interchange.md). Thin over :mod:`mtrr_kg.interchange`.

Exit codes: 0 written; 2 the input could not be read or converted (malformed file, refused items,
unknown vehicle or mission: each named on stderr). Notes on what was converted or skipped go to
stderr as ``mtrr: note: …``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import click
from rdflib import Graph

from mtrr_kg import config
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.errors import InputError
from mtrr_kg.interchange import (
    ImportResult,
    export_neptus_mission,
    export_qgc_plan,
    import_plan,
    parse_vehicle_map,
)
from mtrr_kg.interchange.planread import stored_mission
from mtrr_kg.plan import read_rdf
from mtrr_kg.store.graph import open_graph_store


def _notes(notes: list[str] | tuple[str, ...]) -> None:
    for note in notes:
        click.echo(f"mtrr: note: {note}", err=True)


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` whole or not at all (a temporary file renamed over it)."""
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(data)
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None


def _emit_plan(result: ImportResult, out: Path | None) -> None:
    text = result.graph.serialize(format="turtle").encode("utf-8")
    if out is None:
        click.echo(text.decode("utf-8"), nl=False)
    else:
        write_atomically(out, text)
        click.echo(f"mission {result.mission_id}: plan written to {out}", err=True)
    _notes(result.notes)


def _fleet(path: Path | None) -> Graph | None:
    return read_rdf(path) if path is not None else None


_fleet_option = click.option(
    "--fleet",
    "fleet_path",
    type=click.Path(path_type=Path, dir_okay=False),
    envvar="MTRR_FLEET",
    help="Fleet description (Turtle) naming the vehicles' IRIs [MTRR_FLEET]; without it IRIs are minted.",
)
_mission_option = click.option("--mission", "mission_id", help="Mission id (default: the file name's stem).")
_out_option = click.option(
    "--out",
    type=click.Path(path_type=Path, dir_okay=False),
    help="Write the plan (Turtle) here; default stdout.",
)
_skip_option = click.option(
    "--skip-unsupported",
    is_flag=True,
    help="Leave out what cannot be imported (each listed) instead of refusing.",
)


@click.group("import")
def import_command() -> None:
    """Turn a QGroundControl or Neptus plan into a plan graph (Turtle) in our vocabulary."""


@import_command.command("qgc")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--vehicle", required=True, help="Codename of the vehicle that flies the plan.")
@_mission_option
@_out_option
@_fleet_option
@_skip_option
@handle_errors
def import_qgc(
    file: Path,
    vehicle: str,
    mission_id: str | None,
    out: Path | None,
    fleet_path: Path | None,
    skip_unsupported: bool,
) -> None:
    """Import a QGroundControl FILE.plan for one vehicle. Exit 2 when the file is malformed or holds
    items with no marine meaning (named with their item numbers; see --skip-unsupported)."""
    result = import_plan(
        file,
        vehicles=[vehicle],
        fleet=_fleet(fleet_path),
        mission_id=mission_id,
        skip_unsupported=skip_unsupported,
        format="qgc",
    )
    _emit_plan(result, out)


@import_command.command("neptus")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--vehicle",
    "vehicles",
    multiple=True,
    required=True,
    help="NEPTUS_ID=CODENAME: import the plans of Neptus vehicle NEPTUS_ID for CODENAME (repeatable).",
)
@click.option("--plan", "plans", multiple=True, help="Import only this Neptus plan id (repeatable).")
@click.option(
    "--rpm-per-mps", type=float, help="Propeller RPM per m/s of speed, to convert speeds given in RPM."
)
@_mission_option
@_out_option
@_fleet_option
@_skip_option
@handle_errors
def import_neptus(
    file: Path,
    vehicles: tuple[str, ...],
    plans: tuple[str, ...],
    rpm_per_mps: float | None,
    mission_id: str | None,
    out: Path | None,
    fleet_path: Path | None,
    skip_unsupported: bool,
) -> None:
    """Import the plans of a Neptus FILE.nmisz or FILE.nmis for the mapped vehicles. Exit 2 when the
    file is malformed or a plan branches, loops or holds maneuvers or units that cannot be converted
    (named with the plan and node id; see --skip-unsupported)."""
    result = import_plan(
        file,
        vehicles=parse_vehicle_map(vehicles),
        fleet=_fleet(fleet_path),
        mission_id=mission_id,
        plans=plans,
        rpm_per_mps=rpm_per_mps,
        skip_unsupported=skip_unsupported,
        format="neptus",
    )
    _emit_plan(result, out)


def _mission_graph(
    mission_id: str, plan_path: Path | None, fleet_path: Path | None, graph_url: str | None, data: Path | None
) -> Graph:
    """The mission's plan (from ``plan_path``, else from the graph store) merged with the fleet."""
    graph = Graph()
    if plan_path is not None:
        graph += read_rdf(plan_path)
    else:
        store = open_graph_store(config.graph_url(graph_url, data=config.data_dir(data)))
        try:
            graph += stored_mission(store, mission_id)
        finally:
            store.close()
    if fleet_path is not None:
        graph += read_rdf(fleet_path)
    return graph


def _source_options(func: click.decorators.FC) -> click.decorators.FC:
    func = click.option(
        "--data",
        envvar="MTRR_DATA",
        type=click.Path(file_okay=False, path_type=Path),
        help="Data folder of the default embedded store [MTRR_DATA]; default ./mtrr-data.",
    )(func)
    func = click.option(
        "--graph", "graph_url", envvar="MTRR_GRAPH", help="Graph store URL (docs/stores.md) [MTRR_GRAPH]."
    )(func)
    func = _fleet_option(func)
    func = click.option(
        "--plan",
        "plan_path",
        type=click.Path(path_type=Path, dir_okay=False),
        help="Read the mission's plan from this file (Turtle) instead of the graph store.",
    )(func)
    return func


@click.group("export")
def export_command() -> None:
    """Write a mission's plan as a QGroundControl or Neptus file."""


@export_command.command("qgc")
@click.argument("mission")
@click.argument("vehicle")
@click.option(
    "--out", type=click.Path(path_type=Path, dir_okay=False), required=True, help="The .plan to write."
)
@_source_options
@handle_errors
def export_qgc(
    mission: str,
    vehicle: str,
    out: Path,
    plan_path: Path | None,
    fleet_path: Path | None,
    graph_url: str | None,
    data: Path | None,
) -> None:
    """Write VEHICLE's low-level plan in MISSION as a QGroundControl .plan."""
    text, notes = export_qgc_plan(
        _mission_graph(mission, plan_path, fleet_path, graph_url, data), mission, vehicle
    )
    write_atomically(out, text.encode("utf-8"))
    click.echo(f"mission {mission}, vehicle {vehicle}: written to {out}", err=True)
    _notes(notes)


@export_command.command("neptus")
@click.argument("mission")
@click.option(
    "--out", type=click.Path(path_type=Path, dir_okay=False), required=True, help="The .nmisz to write."
)
@click.option(
    "--vehicle", "vehicles", multiple=True, help="CODENAME=NEPTUS_ID: the Neptus vehicle id of a codename."
)
@_source_options
@handle_errors
def export_neptus(
    mission: str,
    out: Path,
    vehicles: tuple[str, ...],
    plan_path: Path | None,
    fleet_path: Path | None,
    graph_url: str | None,
    data: Path | None,
) -> None:
    """Write MISSION as a Neptus .nmisz, one plan per vehicle (Goto, Loiter, RowsManeuver)."""
    ids = parse_vehicle_map(vehicles)  # CODENAME=NEPTUS_ID reads like NEPTUS_ID=CODENAME, reversed
    payload, notes = export_neptus_mission(
        _mission_graph(mission, plan_path, fleet_path, graph_url, data), mission, ids
    )
    write_atomically(out, payload)
    click.echo(f"mission {mission}: written to {out}", err=True)
    _notes(notes)


commands = (import_command, export_command)
