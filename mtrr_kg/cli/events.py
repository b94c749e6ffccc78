"""``mtrr events MISSION``: what happened in a mission, the vehicles' event reports and the events the
manager inferred (with the time each cleared).

    mtrr events fig4                  # from the history (the journal of record), the default
    mtrr events fig4 --from graph     # as the graph holds them (queries/analyst/mission-events.rq)
    mtrr events fig4 --open --format json

Exit codes: 0 listed (possibly nothing); 1 no such mission, or a store failed.
"""

from __future__ import annotations

import json
from pathlib import Path

import click
from rich.console import Console
from rich.table import Table

from mtrr_kg import config
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.cli.options import store_options
from mtrr_kg.inference import EventRow, events_from_graph, events_from_history
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History


def _load(
    source: str, mission: str, data: str | None, graph_url: str | None, history_url: str | None
) -> list[EventRow]:
    folder = config.data_dir(data)
    if source == "graph":
        store = open_graph_store(config.graph_url(graph_url, Path(folder)))
        try:
            return events_from_graph(store, mission)
        finally:
            store.close()
    history = History(config.history_url(history_url, Path(folder)))
    try:
        return events_from_history(history, mission)
    finally:
        history.close()


@click.command("events")
@click.argument("mission")
@store_options
@click.option(
    "--from",
    "source",
    type=click.Choice(["history", "graph"]),
    default="history",
    show_default=True,
    help="Read the history (notifications and event reports) or the graph (event nodes).",
)
@click.option("--open", "only_open", is_flag=True, help="Only inferred events not cleared yet.")
@click.option("--format", "fmt", type=click.Choice(["table", "json"]), default="table", show_default=True)
@handle_errors
def command(
    mission: str,
    data: str | None,
    graph_url: str | None,
    history_url: str | None,
    source: str,
    only_open: bool,
    fmt: str,
) -> None:
    """List MISSION's events, oldest first: vehicle event reports and inferred events."""
    rows = _load(source, mission, data, graph_url, history_url)
    if only_open:
        rows = [r for r in rows if r.source == "inferred" and r.cleared is None]
    if fmt == "json":
        click.echo(json.dumps([r.as_dict() for r in rows], indent=2))
        return
    table = Table(title=f"{mission}: {len(rows)} events ({source})")
    for col in ("time", "source", "kind", "severity", "vehicle", "description", "cleared"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r.time.isoformat() if r.time else "",
            r.source,
            r.kind,
            r.severity,
            r.vehicle,
            r.description,
            r.cleared.isoformat() if r.cleared else ("open" if r.source == "inferred" else ""),
        )
    Console(width=200).print(table)
