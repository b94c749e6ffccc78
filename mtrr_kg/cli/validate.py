"""``mtrr validate PLAN [--fleet FLEET] [--format text|turtle|json]``: check a plan, explain why not.

Exit codes: 0 the plan conforms; 1 it does not (the problems are printed on stdout); 2 an input
could not be read (missing file, empty, not RDF, malformed Turtle: file, line and parser message on
stderr).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from mtrr_kg.cli.common import EXIT_FAILED, EXIT_OK, handle_errors
from mtrr_kg.plan import read_rdf
from mtrr_kg.validation import validate_plan


@click.command("validate")
@click.argument("plan", type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--fleet",
    "fleet_path",
    type=click.Path(path_type=Path, dir_okay=False),
    envvar="MTRR_FLEET",
    help="Fleet description (Turtle). Without it, the plan must describe its vehicles itself.",
)
@click.option(
    "--format",
    "output_format",
    type=click.Choice(["text", "turtle", "json"]),
    default="text",
    show_default=True,
    help="text: one line per problem; turtle: the SHACL validation report; json: the problems.",
)
@handle_errors
def command(plan: Path, fleet_path: Path | None, output_format: str) -> None:
    """Validate a mission PLAN against the shapes, the ontology and a fleet.

    Exit status: 0 conforms, 1 does not conform, 2 an input could not be read.
    """
    # Paths are checked by read_rdf rather than by click, so that a missing file gets the same
    # one-line message and exit code 2 as every other unreadable input.
    plan_graph = read_rdf(plan)
    fleet_graph = read_rdf(fleet_path) if fleet_path is not None else None
    report = validate_plan(plan_graph, fleet_graph)
    if output_format == "turtle":
        click.echo(report.to_turtle(), nl=False)
    elif output_format == "json":
        click.echo(report.to_json())
    else:
        click.echo(report.text())
    sys.exit(EXIT_OK if report.conforms else EXIT_FAILED)
