"""``mtrr report``: a mission as tables and pictures, from the history.

mtrr report timings MISSION [--chart FILE.png]   where the time went (the paper's Tables 4–8)
mtrr report map MISSION --out FILE.png|.svg|.html
mtrr report timeline MISSION --out FILE.png|.svg|.html
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click

from mtrr_kg import config
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.cli.output import echo_tables, format_option

if TYPE_CHECKING:  # the history (SQLAlchemy) loads when a report is made, not for --help
    from mtrr_kg.store.history import History


@click.group("report")
def command() -> None:
    """Reports over the history."""


F = TypeVar("F", bound=Callable[..., Any])


def history_options(func: F) -> F:
    """``--history URL`` (``MTRR_HISTORY``) and ``--data DIR`` (``MTRR_DATA``): which history to read."""
    func = click.option(
        "--history",
        "history_url",
        envvar="MTRR_HISTORY",
        default=None,
        help="History database URL [MTRR_HISTORY]; default: DATA/history.sqlite.",
    )(func)
    return click.option(
        "--data",
        envvar="MTRR_DATA",
        default=None,
        type=click.Path(file_okay=False),
        help="Data folder holding the default history [MTRR_DATA]; default: ./mtrr-data.",
    )(func)


def open_history(history_url: str | None, data: str | None) -> History:
    """The history to read; a missing one is an error naming it (exit 2), never created."""
    from mtrr_kg.store.existing import require_history
    from mtrr_kg.store.history import History

    url = config.history_url(history_url, config.data_dir(data))
    require_history(url)
    return History(url)


def _draw(picture: Any, mission: str, out: Path, history_url: str | None, data: str | None) -> None:
    from mtrr_kg.picture import draw

    history = open_history(history_url, data)
    try:
        written = draw(history, mission, picture, out)
    finally:
        history.close()
    click.echo(f"{picture} of {mission} written to {written}", err=True)


_OUT = click.Path(path_type=Path, dir_okay=False)


@command.command("map")
@click.argument("mission")
@click.option("--out", "-o", type=_OUT, required=True, help="The picture: FILE.png, FILE.svg or FILE.html.")
@history_options
@handle_errors
def map_(mission: str, out: Path, history_url: str | None, data: str | None) -> None:
    """Draw MISSION on a map: the operating area, each vehicle's track in its colour, its task targets
    numbered in plan order, events where they happened. HTML is one self-contained file (Leaflet
    inlined, no network). Works on a running mission too."""
    _draw("map", mission, out, history_url, data)


@command.command("timeline")
@click.argument("mission")
@click.option("--out", "-o", type=_OUT, required=True, help="The picture: FILE.png, FILE.svg or FILE.html.")
@history_options
@handle_errors
def timeline(mission: str, out: Path, history_url: str | None, data: str | None) -> None:
    """Draw MISSION's tasks as a Gantt chart per vehicle: dispatched, running, completed or failed,
    with reassignments and pauses."""
    _draw("timeline", mission, out, history_url, data)


@command.command("timings")
@click.argument("mission")
@history_options
@format_option("table", "json", "csv", help="csv: one row per activity and sub-activity.")
@click.option("--chart", type=_OUT, default=None, help="Also draw the Pareto charts into FILE.png (or .svg).")
@handle_errors
def timings(
    mission: str, history_url: str | None, data: str | None, output_format: str, chart: Path | None
) -> None:
    """Per sub-activity totals, averages per report and Pareto shares for MISSION. Exit 2 when the
    mission or the history does not exist (it is never created here)."""
    from mtrr_kg.report import timing_report

    fmt = output_format
    history = open_history(history_url, data)
    try:
        report = timing_report(history, mission)
        if chart is not None:
            from mtrr_kg.picture import draw

            draw(history, mission, "timings", chart)
            click.echo(f"timings chart of {mission} written to {chart}", err=True)
    finally:
        history.close()
    if fmt == "json":
        click.echo(
            json.dumps(
                [
                    {
                        "activity": a.activity,
                        "occurrences": a.occurrences,
                        "total_ms": a.total_ms,
                        "avg_ms": a.avg_ms,
                        "subs": [s.__dict__ for s in a.subs],
                    }
                    for a in report
                ],
                indent=2,
            )
        )
        return
    if fmt == "csv":
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["activity", "occurrences", "sub", "total_ms", "avg_ms", "share_pct"])
        for a in report:
            for s in a.subs:
                writer.writerow([a.activity, a.occurrences, s.sub, s.total_ms, s.avg_ms, s.share_pct])
        click.echo(buffer.getvalue().rstrip("\n"))
        return
    from rich.table import Table

    tables = []
    for a in report:
        table = Table(title=f"{mission}: {a.activity} ({a.occurrences} times, {a.total_ms:.1f} ms in all)")
        for col in ("sub-activity", "total ms", "avg ms", "share %", "cumulative %"):
            table.add_column(col, justify="right" if col != "sub-activity" else "left")
        cum = 0.0
        for s in a.subs:
            cum += s.share_pct
            table.add_row(s.sub, f"{s.total_ms:.2f}", f"{s.avg_ms:.3f}", f"{s.share_pct:.2f}", f"{cum:.2f}")
        table.add_row("TOTAL", f"{a.total_ms:.2f}", f"{a.avg_ms:.3f}", "100.00", "")
        tables.append(table)
    echo_tables(*tables)
