"""``mtrr demo``: a simulated four-vehicle mission end to end, with a live display."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import click

from mtrr_kg.cli.common import EXIT_FAILED, handle_errors
from mtrr_kg.cli.output import echo_tables, fit

# The station, the simulator and rich load when the demo runs, not for `mtrr demo --help`.
if TYPE_CHECKING:
    from rich.table import Table

    from mtrr_kg.demo import DemoSummary
    from mtrr_kg.sim.fleet import SimFleet
    from mtrr_kg.station import Station


def _live_table(station: Station, sim: SimFleet, mission_id: str) -> Table:
    from rich.table import Table

    rt = station.manager.missions[mission_id]
    table = Table(title=f"mission {mission_id}: {rt.state.value}   (simulated t = {sim.t:,.0f} s)")
    for col in ("vehicle", "level", "task", "type", "done", "lat", "lon", "depth m", "battery %"):
        table.add_column(col)
    for vv in rt.vehicles.values():
        cur = vv.current()
        sv = sim.vehicles.get(vv.codename)
        done = sum(1 for s in vv.states.values() if s.value == "COMPLETED")
        table.add_row(
            vv.codename,
            vv.level,
            cur.task.rsplit("/", 1)[-1] if cur else vv.plan_state,
            cur.type if cur else "",
            f"{done}/{len(vv.tasks)}",
            f"{sv.lat:.5f}" if sv else "",
            f"{sv.lon:.5f}" if sv else "",
            f"{sv.depth:.1f}" if sv else "",
            f"{sv.battery:.1f}" if sv else "",
        )
    return table


def _summary(summary: DemoSummary) -> Table:
    """One row per mission that started (refusals are told as text)."""
    from rich.table import Table

    table = Table(title="demo summary")
    for col in ("mission", "state", "tasks completed per vehicle", "simulated", "wall", "start (ms)"):
        table.add_column(col, no_wrap=col in ("mission", "state"))
    for m in summary.missions:
        if not m.accepted:
            continue
        table.add_row(
            m.mission,
            m.state,
            ", ".join(f"{v} {n}" for v, n in sorted(m.tasks.items())),
            f"{m.sim_seconds:,.0f} s",
            f"{m.wall_seconds:.2f} s",
            f"{sum(m.start_timings.values()):.1f}",
        )
    return table


def _timings(summary: DemoSummary) -> Table:
    """The start activity's sub-activities, one row each and a column per started mission: the
    sub-activities are many and their names long, the missions few (so it fits 80 columns)."""
    from rich.table import Table

    started = [m for m in summary.missions if m.accepted]
    table = Table(title="start of mission, by sub-activity (ms)")
    table.add_column("sub-activity", no_wrap=True)
    for m in started:
        table.add_column(m.mission, justify="right")
    subs = list(dict.fromkeys(s for m in started for s in m.start_timings))
    for sub in subs:
        table.add_row(sub, *(f"{m.start_timings.get(sub, 0.0):.2f}" for m in started))
    return table


@click.command("demo")
@click.option(
    "--data",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("mtrr-demo"),
    show_default=True,
    help="Folder for the demo's graph and history, left for `mtrr query --data DIR` (apart from "
    "`mtrr serve`'s ./mtrr-data, so that the README's deployment starts clean).",
)
@click.option("--keep", is_flag=True, help="Keep earlier demo data in the folder (default: reset it).")
@click.option(
    "--plan",
    "plans",
    multiple=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Plan(s) to run instead of the shipped trial and relay plans.",
)
@click.option(
    "--fleet", type=click.Path(dir_okay=False, path_type=Path), help="Fleet (default: the trial's)."
)
@click.option(
    "--no-live",
    is_flag=True,
    help="No live display: progress lines on stderr instead (the default off a terminal).",
)
@click.option(
    "--silence",
    multiple=True,
    metavar="CODENAME:SECONDS",
    help="Silence a vehicle after SECONDS of simulated time (repeatable): LostContact is inferred and, "
    "under --adaptation auto, its remaining work goes to another capable vehicle.",
)
@click.option(
    "--adaptation",
    type=click.Choice(["auto", "notify", "off"]),
    default="auto",
    show_default=True,
    help="Reassignment policy for a vehicle that fails or goes silent (docs/adaptation.md).",
)
@click.option(
    "--http",
    "http",
    default=None,
    metavar="HOST:PORT",
    help="Serve the operator console during the demo (e.g. 127.0.0.1:8080; port 0 picks a free one) and "
    "run the simulation at --pace so that it can be watched.",
)
@click.option(
    "--pace",
    type=click.FloatRange(min=0, min_open=True),
    default=30.0,
    show_default=True,
    help="With --http: simulated seconds per real second.",
)
@handle_errors
def command(
    data: Path,
    keep: bool,
    plans: tuple[Path, ...],
    fleet: Path | None,
    no_live: bool,
    silence: tuple[str, ...],
    adaptation: str,
    http: str | None,
    pace: float,
) -> None:
    """Run the example plans end to end: embedded graph, SQLite history, in-process bus, and the four
    trial vehicles simulated (AUVs NTNU, PORTO1, PORTO2; USV MAROB).

    Exit status: 0 every mission completed; 1 one was refused or did not complete (each is named on
    stderr with the reason); 2 bad input (a plan or fleet that cannot be read, a bad --silence).
    """
    from rich.console import Console
    from rich.live import Live

    from mtrr_kg.cli.sim import parse_silence
    from mtrr_kg.demo import run_demo
    from mtrr_kg.sim.fleet import Faults

    console = Console()
    if not keep:
        _clear(data)
    live = None if no_live or not console.is_terminal else Live(console=console, refresh_per_second=8)
    steps = [0]

    def on_progress(line: str) -> None:
        if live is None:  # the live display shows progress itself
            click.echo(f"mtrr demo: {line}", err=True)

    def on_step(station: Station, sim: SimFleet, mission_id: str) -> None:
        steps[0] += 1
        if live is not None and steps[0] % 5 == 0:
            live.update(fit(_live_table(station, sim, mission_id), console.width))

    if live is not None:
        live.start()
    try:
        summary = run_demo(
            data,
            plans=list(plans) or None,
            fleet_path=fleet,
            on_step=on_step,
            faults=Faults(silence=parse_silence(silence)) if silence else None,
            adaptation="notify" if adaptation == "notify" else "off" if adaptation == "off" else "auto",
            on_progress=on_progress,
            http=http,
            pace=pace if http else None,
            on_http=lambda url: console.print(f"operator console: {url}  (open it in a browser)"),
        )
    finally:
        if live is not None:
            live.stop()
    _tell(summary, data)


def _clear(data: Path) -> None:
    """Remove an earlier demo's graph and history from ``data`` (anything else there is kept)."""
    for name in ("graph", "history.sqlite", "history.sqlite-wal", "history.sqlite-shm"):
        target = data / name
        if target.is_dir():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()


def _tell(summary: DemoSummary, data: Path) -> None:
    """Print the refusals, the tables and what was stored; exit 1 naming each mission that was
    refused or did not complete."""
    for m in summary.missions:
        if not m.accepted:
            click.echo(m.explanation)  # text: the refusal's reasons, one per line
    if any(m.accepted for m in summary.missions):
        echo_tables(_summary(summary), _timings(summary))
    click.echo(
        f"stored: {summary.vectors_stored:,} state vectors, {summary.status_reports:,} task status reports, "
        f"{summary.events:,} events, {summary.notifications:,} notifications; "
        f"graph {summary.graph_quads:,} quads"
    )
    click.echo(f"data left in {data}/ — try: mtrr query analyst/where-is-everyone --data {data}")
    failed = [m for m in summary.missions if not m.accepted or m.state != "COMPLETED"]
    for m in failed:
        click.echo(f"mtrr: error: {m.why()}", err=True)
    if failed:
        raise SystemExit(EXIT_FAILED)
