"""``mtrr mission start|status|abort|pause|resume|reassign|edit``: drive a running ``mtrr serve``
over the broker."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import click

from mtrr_kg.cli.common import handle_errors, reply_exit_code
from mtrr_kg.cli.options import broker_options
from mtrr_kg.cli.output import format_option
from mtrr_kg.cli.status_view import mission_lines
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import InputError
from mtrr_kg.protocol import Reply

# Imported where they are used: `mtrr mission status` needs neither RDF nor the plan converters.


def _send(
    broker: str, username: str | None, timeout: float, command: str, mission: str | None, **args: Any
) -> Reply:
    from mtrr_kg.operator import OperatorClient
    from mtrr_kg.transport.mqtt import MqttTransport

    settings = BrokerSettings.from_env(broker, username)
    transport = MqttTransport(
        settings, client_id=f"mtrr-operator-{os.getpid()}", clean_start=True, session_expiry=0
    )
    transport.connect(timeout=timeout)
    try:
        # With a broker user, commands go to mtrr/operator/{user}/commands: the broker ACL lets only
        # that user write there, so the manager knows (and audits) who sent them.
        client = OperatorClient(transport, timeout=timeout, operator=settings.username or None)
        return client.request(command, mission, **args)
    finally:
        transport.close()


def _read(path: str) -> str:
    """The file's Turtle text, parsed here first so that unreadable input exits 2 before any traffic."""
    from mtrr_kg.plan import read_rdf

    read_rdf(Path(path))
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None


def _show(reply: Reply, as_json: bool) -> None:
    if as_json:
        click.echo(json.dumps({"ok": reply.ok, "error": reply.error, "result": reply.result}, indent=2))
    elif reply.ok:
        result = dict(reply.result)
        if "explanation" in result:
            click.echo(result["explanation"])
        if result.get("missions") == []:
            click.echo("no missions")
        for m in result.get("missions", [result] if "state" in result else []):
            for line in mission_lines(m):
                click.echo(line)
    if not reply.ok:
        if not as_json:
            click.echo(f"mtrr: error: {reply.error}", err=True)
        raise SystemExit(reply_exit_code(reply))


_timeout = click.option(
    "--timeout", default=10.0, show_default=True, help="Seconds to wait for the manager's reply."
)
_json = format_option("table", "json", json_flag=True, help="table: lines for people; json: the whole reply.")


@click.group("mission")
def command() -> None:
    """Start, inspect, abort, pause, resume, reassign and edit missions on a running `mtrr serve`."""


@command.command("start")
@click.argument("plan", type=click.Path(dir_okay=False))
@click.option(
    "--fleet", type=click.Path(dir_okay=False), help="Fleet description (Turtle) of the plan's vehicles."
)
@click.option(
    "--vehicle",
    "vehicles",
    multiple=True,
    help="For a QGroundControl .plan: the vehicle's codename; for a Neptus .nmisz/.nmis: "
    "NEPTUS_ID=CODENAME (repeatable). The file is converted (docs/interchange.md), then validated.",
)
@click.option(
    "--mission", "mission_id", help="With --vehicle: the mission id (default: the file name's stem)."
)
@click.option(
    "--rpm-per-mps", type=float, help="With --vehicle: converts Neptus speeds in RPM (RPM per m/s)."
)
@click.option(
    "--skip-unsupported", is_flag=True, help="With --vehicle: leave out (and list) what cannot be converted."
)
@click.option(
    "--mode",
    type=click.Choice(["task", "full"]),
    default="task",
    show_default=True,
    help="task: one task at a time, the next on COMPLETED; full: each vehicle's whole plan at once.",
)
@broker_options
@_timeout
@_json
@handle_errors
def start(
    plan: str,
    fleet: str | None,
    vehicles: tuple[str, ...],
    mission_id: str | None,
    rpm_per_mps: float | None,
    skip_unsupported: bool,
    mode: str,
    broker: str,
    username: str | None,
    timeout: float,
    output_format: str,
) -> None:
    """Validate PLAN (Turtle, or a QGroundControl .plan / Neptus .nmisz with --vehicle) and start it.
    Exit 0 started, 1 refused (reasons printed), 2 unreadable input."""
    from mtrr_kg.interchange import fleet_codenames, import_plan, is_foreign_plan
    from mtrr_kg.plan import read_rdf

    if is_foreign_plan(plan):
        if not vehicles:
            raise click.UsageError("a QGroundControl or Neptus plan needs --vehicle (docs/interchange.md)")
        # Vehicle IRIs come from --fleet, else from the running manager's registry.
        known = (
            fleet_codenames(read_rdf(Path(fleet)))
            if fleet
            else {
                str(row["codename"]): str(row["iri"])
                for row in _send(broker, username, timeout, "fleet_list", None).result.get("vehicles", [])
            }
        )
        result = import_plan(
            Path(plan),
            vehicles=list(vehicles),
            fleet=known,
            mission_id=mission_id,
            rpm_per_mps=rpm_per_mps,
            skip_unsupported=skip_unsupported,
        )
        for note in result.notes:
            click.echo(f"mtrr: note: {note}", err=True)
        text = result.graph.serialize(format="turtle")
    elif vehicles or mission_id or rpm_per_mps is not None or skip_unsupported:
        raise click.UsageError(
            "--vehicle, --mission, --rpm-per-mps and --skip-unsupported go with a QGroundControl (.plan) "
            "or Neptus (.nmisz, .nmis) plan"
        )
    else:
        text = _read(plan)
    args: dict[str, Any] = {"plan": text, "mode": mode}
    if fleet:
        args["fleet"] = _read(fleet)
    reply = _send(broker, username, timeout, "start", None, **args)
    _show(reply, output_format == "json")


@command.command("status")
@click.argument("mission", required=False)
@broker_options
@_timeout
@_json
@handle_errors
def status(
    mission: str | None, broker: str, username: str | None, timeout: float, output_format: str
) -> None:
    """Show one mission, or every mission of the running manager: each vehicle's progress, the
    outcome once over, open reassignment proposals, tasks waiting on a dependency and open inferred
    events ("no missions" when it runs none)."""
    _show(_send(broker, username, timeout, "status", mission), output_format == "json")


@command.command("abort")
@click.argument("mission")
@click.option("--vehicle", help="Abort only this vehicle's plan (codename); the others go on.")
@broker_options
@_timeout
@_json
@handle_errors
def abort(
    mission: str, vehicle: str | None, broker: str, username: str | None, timeout: float, output_format: str
) -> None:
    """Abort MISSION, or one vehicle's plan in it."""
    args = {"vehicle": vehicle} if vehicle else {}
    _show(_send(broker, username, timeout, "abort", mission, **args), output_format == "json")


@command.command("pause")
@click.argument("mission")
@broker_options
@_timeout
@_json
@handle_errors
def pause(mission: str, broker: str, username: str | None, timeout: float, output_format: str) -> None:
    """Stop dispatching MISSION's next tasks (reports are still stored)."""
    _show(_send(broker, username, timeout, "pause", mission), output_format == "json")


@command.command("resume")
@click.argument("mission")
@broker_options
@_timeout
@_json
@handle_errors
def resume(mission: str, broker: str, username: str | None, timeout: float, output_format: str) -> None:
    """Continue a paused MISSION where it stopped."""
    _show(_send(broker, username, timeout, "resume", mission), output_format == "json")


@command.command("reassign")
@click.argument("mission")
@click.argument("vehicle")
@click.option("--to", "to", help="The vehicle to take the work (codename); default: the proposed one.")
@click.option("--decline", is_flag=True, help="Decline the proposal: the work stays undone.")
@broker_options
@_timeout
@_json
@handle_errors
def reassign(
    mission: str,
    vehicle: str,
    to: str | None,
    decline: bool,
    broker: str,
    username: str | None,
    timeout: float,
    output_format: str,
) -> None:
    """Give the remaining work of VEHICLE in MISSION (its plan failed, lost contact or was aborted)
    to another capable vehicle of the mission: accept a proposal (policy notify), or choose --to.
    Exit 0 done, 1 refused (the reason names what is wrong)."""
    if to and decline:
        raise click.UsageError("--to and --decline exclude each other")
    args: dict[str, Any] = {"vehicle": vehicle}
    if to:
        args["to"] = to
    if decline:
        args["decline"] = True
    reply = _send(broker, username, timeout, "reassign", mission, **args)
    if reply.ok and output_format != "json":
        for change in reply.result.get("changes", []):
            n = len(change.get("copies", {}))
            click.echo(f"change {change['number']}: {n} action(s) of {vehicle} reassigned to {change['to']}")
            labels = change.get("labels", {})
            for copy in change.get("copies", {}).values():
                click.echo(f"  {copy}" + (f" ({labels[copy]})" if copy in labels else ""))
        if decline:
            click.echo(f"declined: the work of {vehicle} stays undone")
        if reply.result.get("pending"):
            click.echo(f"still proposed: {', '.join(reply.result['pending'])}")
    _show(reply, output_format == "json")


@command.command("edit")
@click.argument("mission")
@click.argument("vehicle")
@click.option("--insert", "insert", type=click.Path(dir_okay=False), help="Turtle file of actions to insert.")
@click.option("--after", help="Insert after this high-level action (IRI); default: after the last one.")
@click.option("--replace", "replace", help="Replace this high-level action (IRI) by the --insert actions.")
@click.option("--skip", "skip", help="Skip this high-level action (IRI) and its steps.")
@broker_options
@_timeout
@_json
@handle_errors
def edit(
    mission: str,
    vehicle: str,
    insert: str | None,
    after: str | None,
    replace: str | None,
    skip: str | None,
    broker: str,
    username: str | None,
    timeout: float,
    output_format: str,
) -> None:
    """Edit the plan of VEHICLE in running MISSION: --insert FILE [--after ACTION], --replace ACTION
    --insert FILE, or --skip ACTION. The plan after the edit must pass the plan shapes; work already
    sent cannot be replaced or skipped. Exit 0 applied, 1 refused (with the reasons), 2 bad input."""
    if sum(x is not None for x in (skip, replace)) > 1 or (skip and (insert or after)):
        raise click.UsageError("give one of --insert [--after], --replace with --insert, or --skip")
    if replace and not insert:
        raise click.UsageError("--replace needs the new actions: --insert FILE")
    if after and replace:
        raise click.UsageError("--after goes with a plain --insert")
    kind = "skip" if skip else "replace" if replace else "insert" if insert else None
    if kind is None:
        raise click.UsageError("nothing to do: give --insert, --replace or --skip")
    args: dict[str, Any] = {"vehicle": vehicle, "edit": kind}
    if skip or replace:
        args["action"] = skip or replace
    if after:
        args["after"] = after
    if insert:
        args["actions"] = _read(insert)
    reply = _send(broker, username, timeout, "edit", mission, **args)
    if reply.ok and output_format != "json":
        r = reply.result
        click.echo(
            f"change {r['number']}: {kind} on the plan of {vehicle}"
            + (f"; inserted {', '.join(r['inserted'])}" if r.get("inserted") else "")
            + (f"; withdrawn {', '.join(r['withdrawn'])}" if r.get("withdrawn") else "")
        )
    _show(reply, output_format == "json")
