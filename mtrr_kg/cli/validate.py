"""``mtrr validate PLAN [--fleet FLEET] [--format table|json|csv|turtle]``: check a plan, explain why not.

Exit codes: 0 the plan conforms; 1 it does not (the problems are printed on stdout); 2 an input
could not be read (missing file, empty, not RDF, malformed Turtle: file, line and parser message on
stderr), or no vehicle description is available (no ``--fleet`` and the plan describes none of the
vehicles it assigns: one message, not one problem per action).
"""

from __future__ import annotations

import csv
import io
import sys
from dataclasses import asdict, fields
from pathlib import Path

import click

from mtrr_kg.cli.common import EXIT_FAILED, EXIT_INPUT, EXIT_OK, fail, handle_errors
from mtrr_kg.cli.output import format_option
from mtrr_kg.plan import read_rdf, undescribed_vehicles
from mtrr_kg.validation import Problem, ValidationReport, validate_plan


def _csv(report: ValidationReport) -> str:
    names = [f.name for f in fields(Problem)]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=[*names, "text"], lineterminator="\n")
    writer.writeheader()
    for p in report.problems:
        writer.writerow({**{k: "" if v is None else v for k, v in asdict(p).items()}, "text": p.text()})
    return buffer.getvalue().rstrip("\n")


@click.command("validate")
@click.argument("plan", type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--fleet",
    "fleet_path",
    type=click.Path(path_type=Path, dir_okay=False),
    envvar="MTRR_FLEET",
    help="Fleet description (Turtle) [MTRR_FLEET]. Without it, the plan must describe its vehicles.",
)
@format_option(
    "table",
    "json",
    "csv",
    "turtle",
    help="table: one line per problem; json or csv: the problems; turtle: the SHACL validation report.",
)
@handle_errors
def command(plan: Path, fleet_path: Path | None, output_format: str) -> None:
    """Validate a mission PLAN against the shapes, the ontology and a fleet.

    Exit status: 0 conforms, 1 does not conform, 2 an input could not be read (or no fleet
    description: give --fleet).
    """
    # Paths are checked by read_rdf rather than by click, so that a missing file gets the same
    # one-line message and exit code 2 as every other unreadable input.
    plan_graph = read_rdf(plan)
    fleet_graph = read_rdf(fleet_path) if fleet_path is not None else None
    if fleet_graph is None:
        assigned, missing = undescribed_vehicles(plan_graph)
        if assigned and len(missing) == len(assigned):
            names = ", ".join(m.rsplit("/", 1)[-1] for m in missing)
            fail(
                f"{plan}: no description of its vehicles ({names}): give the fleet with --fleet "
                "FLEET.ttl (e.g. examples/fleet.ttl) or MTRR_FLEET",
                EXIT_INPUT,
            )
    report = validate_plan(plan_graph, fleet_graph)
    if output_format == "turtle":
        click.echo(report.to_turtle(), nl=False)
    elif output_format == "json":
        click.echo(report.to_json())
    elif output_format == "csv":
        click.echo(_csv(report))
    else:
        click.echo(report.text())
    sys.exit(EXIT_OK if report.conforms else EXIT_FAILED)
