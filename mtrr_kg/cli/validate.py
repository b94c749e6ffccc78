"""``mtrr validate PLAN [--fleet FLEET] [--format text|turtle|json]``: check a plan, explain why not.

Exit codes: 0 the plan conforms; 1 it does not (the problems are printed on stdout); 2 an input
could not be read (missing file, empty, not RDF, malformed Turtle: file, line and parser message on
stderr), or is over a limit (bytes, triples, actions, list length: ``MTRR_MAX_*``, docs/operations.md),
or asks for what reading a plan never does (a JSON-LD remote context, an RDF/XML entity).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from mtrr_kg.cli.common import EXIT_FAILED, EXIT_OK, handle_errors
from mtrr_kg.limits import Limits, check_plan_work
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
@click.option(
    "--allow-remote-context",
    is_flag=True,
    help="Let a JSON-LD input fetch its remote @context (refused otherwise: reading a plan never "
    "reaches the network). Only for files you trust.",
)
@handle_errors
def command(plan: Path, fleet_path: Path | None, output_format: str, allow_remote_context: bool) -> None:
    """Validate a mission PLAN against the shapes, the ontology and a fleet.

    Exit status: 0 conforms, 1 does not conform, 2 an input could not be read or is over a limit.
    """
    # Paths are checked by read_rdf rather than by click, so that a missing file gets the same
    # one-line message and exit code 2 as every other unreadable input.
    limits = Limits.from_env()
    graphs = []
    for path in (plan, fleet_path):
        if path is None:
            continue
        graph = read_rdf(
            path,
            max_triples=limits.max_plan_triples,
            max_list_items=limits.max_list_items,
            allow_remote_context=allow_remote_context,
        )
        check_plan_work(graph, str(path), limits)
        graphs.append(graph)
    plan_graph, fleet_graph = graphs[0], graphs[1] if len(graphs) > 1 else None
    report = validate_plan(plan_graph, fleet_graph)
    if output_format == "turtle":
        click.echo(report.to_turtle(), nl=False)
    elif output_format == "json":
        click.echo(report.to_json())
    else:
        click.echo(report.text())
    sys.exit(EXIT_OK if report.conforms else EXIT_FAILED)
