"""``mtrr fleet load|list|show|remove|status``: the fleet registry of a running ``mtrr serve``.

Like ``mtrr mission``, these commands go through the operator command channel on the broker: the
registry (descriptions in the fleet graph) and the vehicles' availability (in the manager's memory)
belong to the running manager, and an embedded store is held open by it.
"""

from __future__ import annotations

import json
from typing import Any

import click

from mtrr_kg.cli.common import handle_errors, reply_exit_code
from mtrr_kg.cli.mission import _read, _send
from mtrr_kg.cli.options import broker_options
from mtrr_kg.cli.output import format_option
from mtrr_kg.protocol import Reply

_timeout = click.option(
    "--timeout", default=10.0, show_default=True, help="Seconds to wait for the manager's reply."
)
_json = format_option("table", "json", json_flag=True, help="table: lines for people; json: the whole reply.")


def _table(rows: list[dict[str, Any]]) -> None:
    if not rows:
        click.echo("no vehicle in the fleet registry (load one with `mtrr fleet load FLEET.ttl`)")
        return
    click.echo(
        f"{'CODENAME':<10} {'TYPE':<5} {'LEVEL':<5} {'AVAILABILITY':<12} {'LAST SEEN':<25} CAPABILITIES"
    )
    for r in rows:
        click.echo(
            f"{r['codename']:<10} {r['type']:<5} {r['level']:<5} {r['availability']:<12} "
            f"{r['last_seen'] or 'never':<25} {' '.join(r['capabilities']) or '-'}"
            + (f"  (in mission {r['mission']})" if r.get("mission") else "")
        )


def _finish(reply: Reply, as_json: bool) -> dict[str, Any]:
    """Print the reply as JSON or, on error, its message; exit 1 when it is a refusal, 2 when the
    manager did not know a name (a vehicle) or could not read the input."""
    if as_json:
        click.echo(json.dumps({"ok": reply.ok, "error": reply.error, "result": reply.result}, indent=2))
    if not reply.ok:
        if not as_json:
            click.echo(f"mtrr: error: {reply.error}", err=True)
        raise SystemExit(reply_exit_code(reply))
    return dict(reply.result)


@click.group("fleet")
def command() -> None:
    """The fleet registry of a running `mtrr serve`: load, list, show, remove vehicles, and their
    availability (docs/fleet.md)."""


@command.command("load")
@click.argument("fleet", type=click.Path(dir_okay=False))
@broker_options
@_timeout
@_json
@handle_errors
def load(fleet: str, broker: str, username: str | None, timeout: float, output_format: str) -> None:
    """Register the vehicles of FLEET (Turtle), checked by the fleet shapes. Exit 1 when it does not
    conform (the problems are printed), 2 when it cannot be read."""
    result = _finish(
        _send(broker, username, timeout, "fleet_load", None, fleet=_read(fleet)), output_format == "json"
    )
    if output_format != "json":
        click.echo(f"loaded: {', '.join(result.get('loaded', []))}")


@command.command("list")
@broker_options
@_timeout
@_json
@handle_errors
def list_(broker: str, username: str | None, timeout: float, output_format: str) -> None:
    """Every registered vehicle: type, planning level, availability, last seen, capabilities."""
    result = _finish(_send(broker, username, timeout, "fleet_list", None), output_format == "json")
    if output_format != "json":
        _table(list(result.get("vehicles", [])))


@command.command("show")
@click.argument("vehicle")
@broker_options
@_timeout
@_json
@handle_errors
def show(vehicle: str, broker: str, username: str | None, timeout: float, output_format: str) -> None:
    """One vehicle (by codename): its registry entry and its description in Turtle."""
    r = _finish(
        _send(broker, username, timeout, "fleet_show", None, vehicle=vehicle), output_format == "json"
    )
    if output_format != "json":
        for key in ("codename", "iri", "type", "label", "level", "max_depth", "availability", "last_seen"):
            click.echo(f"{key + ':':<14} {r.get(key) if r.get(key) is not None else '-'}")
        click.echo(f"{'capabilities:':<14} {' '.join(r.get('capabilities', [])) or '-'}")
        click.echo(f"{'mission:':<14} {r.get('mission') or '-'}")
        click.echo(str(r.get("description", "")).rstrip())


@command.command("remove")
@click.argument("vehicle")
@broker_options
@_timeout
@_json
@handle_errors
def remove(vehicle: str, broker: str, username: str | None, timeout: float, output_format: str) -> None:
    """Remove VEHICLE (codename) from the registry; refused while it is in an active mission."""
    r = _finish(
        _send(broker, username, timeout, "fleet_remove", None, vehicle=vehicle), output_format == "json"
    )
    if output_format != "json":
        click.echo(f"removed: {r.get('removed')}")


@command.command("status")
@click.option(
    "--refresh",
    is_flag=True,
    help="Ask every vehicle that is not available for a fresh state first (REPORT_STATE), and "
    "show the answer once they replied or the manager's request timeout passed.",
)
@broker_options
@_timeout
@_json
@handle_errors
def status(refresh: bool, broker: str, username: str | None, timeout: float, output_format: str) -> None:
    """Availability of every registered vehicle, live from the running manager."""
    args: dict[str, Any] = {"refresh": True} if refresh else {}
    result = _finish(_send(broker, username, timeout, "fleet_status", None, **args), output_format == "json")
    if output_format != "json":
        _table(list(result.get("vehicles", [])))
