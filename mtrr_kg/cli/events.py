"""``mtrr events MISSION``: what happened in a mission, the vehicles' event reports and the events the
manager inferred (with the time each cleared).

    mtrr events fig4                  # from the history (the journal of record), the default
    mtrr events fig4 --from graph     # as the graph holds them (queries/analyst/mission-events.rq)
    mtrr events fig4 --open --format json

Exit codes: 0 listed (possibly nothing); 1 a store failed; 2 no such mission, or the store does
not exist (it is never created here).
"""

from __future__ import annotations

import csv
import io
import json
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import click

from mtrr_kg import config
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.cli.options import store_options
from mtrr_kg.cli.output import echo_tables, format_option, short_time

if TYPE_CHECKING:  # the stores and the rules load when the command runs, not for its --help
    from mtrr_kg.inference import EventRow

_CSV_COLUMNS = ["time", "source", "kind", "severity", "vehicle", "description", "cleared", "event"]


def _load(
    source: str, mission: str, data: str | None, graph_url: str | None, history_url: str | None
) -> list[EventRow]:
    from mtrr_kg.inference import events_from_graph, events_from_history
    from mtrr_kg.store.existing import require_graph_store, require_history
    from mtrr_kg.store.graph import open_graph_store
    from mtrr_kg.store.history import History

    folder = config.data_dir(data)
    if source == "graph":
        url = config.graph_url(graph_url, Path(folder))
        require_graph_store(url)
        store = open_graph_store(url)
        try:
            return events_from_graph(store, mission)
        finally:
            store.close()
    url = config.history_url(history_url, Path(folder))
    require_history(url)
    history = History(url)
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
@format_option("table", "json", "csv")
@handle_errors
def command(
    mission: str,
    data: str | None,
    graph_url: str | None,
    history_url: str | None,
    source: str,
    only_open: bool,
    output_format: str,
) -> None:
    """List MISSION's events, oldest first: vehicle event reports and inferred events."""
    rows = _load(source, mission, data, graph_url, history_url)
    if only_open:
        rows = [r for r in rows if r.source == "inferred" and r.cleared is None]
    if output_format == "json":
        click.echo(json.dumps([r.as_dict() for r in rows], indent=2))
        return
    if output_format == "csv":
        dicts = [r.as_dict() for r in rows]
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=_CSV_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: "" if v is None else v for k, v in d.items()} for d in dicts)
        click.echo(buffer.getvalue().rstrip("\n"))
        return
    # Six columns fit 80 terminal columns with the kinds whole: the source is told by the status
    # (a vehicle's own report, or an inferred event open or cleared at a time). When every time is on
    # one day, the day goes in the title and the cells keep the time of day.
    times = [t for r in rows for t in (r.time, r.cleared) if t is not None]
    days = {t.astimezone(UTC).date() for t in times}
    one_day = days.pop() if len(days) == 1 else None

    def when(value: datetime) -> str:
        return value.astimezone(UTC).strftime("%H:%M:%S") if one_day else short_time(value)

    title = f"{mission}: {len(rows)} events ({source})" + (f", {one_day.isoformat()} UTC" if one_day else "")
    from rich.table import Table

    table = Table(title=title)
    for col in ("time", "kind", "severity", "vehicle", "description", "status"):
        table.add_column(col, no_wrap=col in ("kind", "severity", "vehicle"))
    for r in rows:
        if r.source != "inferred":
            status = f"reported by {r.source}"
        else:
            status = f"cleared {when(r.cleared)}" if r.cleared else "open"
        table.add_row(when(r.time) if r.time else "", r.kind, r.severity, r.vehicle, r.description, status)
    echo_tables(table)
