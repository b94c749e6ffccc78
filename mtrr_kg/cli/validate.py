"""``mtrr validate PLAN [--fleet FLEET] [--format table|json|csv|turtle]``: check a plan, explain why not.

Exit codes: 0 the plan conforms; 1 it does not (the problems are printed on stdout); 2 an input
could not be read (missing file, empty, not RDF, malformed Turtle: file, line and parser message on
stderr), or no vehicle description is available (no ``--fleet`` and the plan describes none of the
vehicles it assigns: one message, not one problem per action).

``--registry`` validates against the fleet registry of a running ``mtrr serve`` instead of a file:
the descriptions are fetched over the broker (``fleet_list``, then ``fleet_show`` per vehicle).
Each input is also held to the limits (bytes, triples, actions, list length: ``MTRR_MAX_*``,
docs/operations.md), and refused when it asks for what reading a plan never does (a JSON-LD remote
context, an RDF/XML entity).
"""

from __future__ import annotations

import csv
import io
import sys
from dataclasses import asdict, fields
from pathlib import Path

import click
from rdflib import Graph

from mtrr_kg.cli.common import EXIT_FAILED, EXIT_INPUT, EXIT_OK, fail, handle_errors, reply_exit_code
from mtrr_kg.cli.options import broker_options
from mtrr_kg.cli.output import format_option
from mtrr_kg.limits import Limits, check_plan_work
from mtrr_kg.plan import read_rdf, undescribed_vehicles
from mtrr_kg.validation import Problem, ValidationReport, validate_plan


def registry_fleet(broker: str, username: str | None, timeout: float) -> Graph:
    """The vehicle descriptions of a running manager's fleet registry, as one graph (exit 2 when it
    holds none, 1 when the manager refuses)."""
    import os

    from mtrr_kg.config import BrokerSettings
    from mtrr_kg.operator import OperatorClient
    from mtrr_kg.transport.mqtt import MqttTransport

    transport = MqttTransport(
        BrokerSettings.from_env(broker, username),
        client_id=f"mtrr-validate-{os.getpid()}",
        clean_start=True,
        session_expiry=0,
    )
    transport.connect(timeout=timeout)
    try:
        client = OperatorClient(transport, timeout=timeout)
        listed = client.request("fleet_list", None)
        if not listed.ok:
            fail(str(listed.error), reply_exit_code(listed))
        codenames = [str(v["codename"]) for v in listed.result.get("vehicles", [])]
        if not codenames:
            fail(
                f"the fleet registry of the manager on {broker} holds no vehicle (mtrr fleet load FLEET.ttl)",
                2,
            )
        fleet = Graph()
        for codename in codenames:
            shown = client.request("fleet_show", None, vehicle=codename)
            if not shown.ok:
                fail(str(shown.error), reply_exit_code(shown))
            fleet += read_rdf(str(shown.result.get("description", "")), name=f"the registry's {codename}")
        return fleet
    finally:
        transport.close()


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
@click.option(
    "--registry",
    is_flag=True,
    help="Validate against the fleet registry of a running `mtrr serve` (over --broker) instead of --fleet.",
)
@broker_options
@click.option(
    "--timeout", default=10.0, show_default=True, help="With --registry: seconds to wait for the manager."
)
@format_option(
    "table",
    "json",
    "csv",
    "turtle",
    help="table: one line per problem; json or csv: the problems; turtle: the SHACL validation report.",
)
@click.option(
    "--allow-remote-context",
    is_flag=True,
    help="Let a JSON-LD input fetch its remote @context (refused otherwise: reading a plan never "
    "reaches the network). Only for files you trust.",
)
@handle_errors
def command(
    plan: Path,
    fleet_path: Path | None,
    registry: bool,
    broker: str,
    username: str | None,
    timeout: float,
    output_format: str,
    allow_remote_context: bool,
) -> None:
    """Validate a mission PLAN against the shapes, the ontology and a fleet.

    Exit status: 0 conforms, 1 does not conform, 2 an input could not be read (or no fleet
    description: give --fleet), or is over a limit.
    """
    # Paths are checked by read_rdf rather than by click, so that a missing file gets the same
    # one-line message and exit code 2 as every other unreadable input.
    if registry and fleet_path is not None:
        raise click.UsageError("--fleet and --registry exclude each other")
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
    if registry:
        fleet_graph = registry_fleet(broker, username, timeout)
    if fleet_graph is None:
        assigned, missing = undescribed_vehicles(plan_graph)
        if assigned and len(missing) == len(assigned):
            names = ", ".join(m.rsplit("/", 1)[-1] for m in missing)
            fail(
                f"{plan}: no description of its vehicles ({names}): give the fleet with --fleet "
                "FLEET.ttl (e.g. examples/fleet.ttl) or MTRR_FLEET, or use a running manager's "
                "registry with --registry",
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
