"""``mtrr report timings MISSION``: where a mission's time went, like the paper's Tables 4–8."""

from __future__ import annotations

import csv
import io
import json

import click
from rich.table import Table

from mtrr_kg import config
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.cli.output import echo_tables, format_option
from mtrr_kg.report import timing_report
from mtrr_kg.store.existing import require_history
from mtrr_kg.store.history import History


@click.group("report")
def command() -> None:
    """Reports over the history."""


@command.command("timings")
@click.argument("mission")
@click.option(
    "--history",
    "history_url",
    envvar="MTRR_HISTORY",
    default=None,
    help="History database URL [MTRR_HISTORY]; default: DATA/history.sqlite.",
)
@click.option(
    "--data",
    envvar="MTRR_DATA",
    default=None,
    type=click.Path(file_okay=False),
    help="Data folder holding the default history [MTRR_DATA]; default: ./mtrr-data.",
)
@format_option("table", "json", "csv", help="csv: one row per activity and sub-activity.")
@handle_errors
def timings(mission: str, history_url: str | None, data: str | None, output_format: str) -> None:
    """Per sub-activity totals, averages per report and Pareto shares for MISSION. Exit 2 when the
    mission or the history does not exist (it is never created here)."""
    fmt = output_format
    url = config.history_url(history_url, config.data_dir(data))
    require_history(url)
    history = History(url)
    try:
        report = timing_report(history, mission)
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
