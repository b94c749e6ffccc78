"""PNG (and SVG) pictures of a mission, drawn with matplotlib off-screen (the Agg back end: no display).

- :func:`map_figure`: the operating area, each vehicle's track in its own colour, its task targets
  numbered in plan order, and the events (a red cross where the vehicle was, labelled by type);
- :func:`timeline_figure`: a Gantt of each vehicle's tasks (dispatched: light, running: the vehicle's
  colour, then a mark for completed, failed or aborted), reassignments as dashed lines, pauses shaded;
- :func:`timings_figure`: per activity, the paper's Pareto chart (Tables 4–8): sub-activities by
  share, largest first, with the cumulative share as a line.
"""

from __future__ import annotations

import math
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mtrr_kg.picture.mission import MissionPicture
from mtrr_kg.report import ActivityTiming

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["colours", "map_figure", "save", "timeline_figure", "timings_figure"]

#: One colour per vehicle, in the order of the mission's sorted codenames (matplotlib's tab10).
PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#7f7f7f",
    "#aec7e8",
)
EVENT_COLOUR = "#d62728"
END_MARKS = {"COMPLETED": ("#2ca02c", "|"), "FAILED": ("#d62728", "x"), "ABORTED": ("#7f7f7f", "x")}


def plain(text: str) -> str:
    """``text`` shown as written: a ``$`` in a codename or an event type would otherwise start
    matplotlib's math mode (and a lone one makes the drawing fail)."""
    return text.replace("$", r"\$")


def colours(picture: MissionPicture) -> dict[str, str]:
    """The colour of each vehicle, shared by the map, the timeline and the HTML map."""
    return {v: PALETTE[i % len(PALETTE)] for i, v in enumerate(picture.vehicles)}


def _figure(width: float, height: float) -> Figure:
    from matplotlib.figure import Figure

    # A Figure without pyplot: no global state, no GUI back end, safe in a server thread.
    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def map_figure(picture: MissionPicture) -> Figure:
    """The map of ``picture`` (1200 × 900 px at the default dpi)."""
    fig = _figure(12, 9)
    ax = fig.add_subplot()
    palette = colours(picture)
    lats: list[float] = []
    if picture.area:
        ax.fill(
            [lon for _, lon in picture.area],
            [lat for lat, _ in picture.area],
            facecolor="#f2f6fa",
            edgecolor="#4a6785",
            linestyle="--",
            linewidth=1.2,
            label="operating area",
        )
        lats += [lat for lat, _ in picture.area]
    for vehicle in picture.vehicles:
        colour = palette[vehicle]
        track = picture.tracks.get(vehicle, [])
        if track:
            ax.plot(
                [p[2] for p in track],
                [p[1] for p in track],
                color=colour,
                linewidth=2,
                label=plain(f"{vehicle} track"),
            )
            ax.plot(track[-1][2], track[-1][1], marker="o", color=colour, markersize=8)
            lats += [p[1] for p in track]
        targets = [t for t in picture.targets if t.vehicle == vehicle]
        if targets:
            ax.scatter(
                [t.lon for t in targets],
                [t.lat for t in targets],
                s=140,
                facecolor="white",
                edgecolor=colour,
                linewidth=1.5,
                zorder=3,
            )
            for t in targets:
                ax.annotate(
                    str(t.number),
                    (t.lon, t.lat),
                    ha="center",
                    va="center",
                    fontsize=7,
                    color=colour,
                    zorder=4,
                )
            lats += [t.lat for t in targets]
    placed = [(e, e.lat, e.lon) for e in picture.events if e.lat is not None and e.lon is not None]
    if placed:
        ax.scatter(
            [lon for _, _, lon in placed],
            [lat for _, lat, _ in placed],
            marker="X",
            s=120,
            color=EVENT_COLOUR,
            zorder=5,
            label="events",
        )
        for e, lat, lon in placed:
            ax.annotate(
                plain(f"{e.vehicle}: {e.type}"),
                (lon, lat),
                textcoords="offset points",
                xytext=(6, 6),
                fontsize=8,
                color=EVENT_COLOUR,
            )
    if lats:
        # Degrees of longitude shrink with latitude: keep distances true on the picture.
        ax.set_aspect(1 / max(math.cos(math.radians(sum(lats) / len(lats))), 0.01))
    ax.set_xlabel("longitude (°)")
    ax.set_ylabel("latitude (°)")
    ax.set_title(plain(f"Mission {picture.mission_id} ({picture.state})"))
    ax.grid(True, linewidth=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8)
    return fig


def timeline_figure(picture: MissionPicture) -> Figure:
    """The task timeline of ``picture``: one row per vehicle, time across."""
    rows = max(len(picture.vehicles), 1)
    fig = _figure(12, 1.6 + 0.9 * rows)
    ax = fig.add_subplot()
    palette = colours(picture)
    times = [s.start for s in picture.spans] + [s.end for s in picture.spans if s.end is not None]
    now = max(times) if times else datetime.now().astimezone()
    origin = picture.started or (min(times) if times else now)

    def date2num(when: datetime) -> float:  # seconds since the mission started
        return (when - origin).total_seconds()

    extent = max(date2num(now), 1.0)

    for row, vehicle in enumerate(picture.vehicles):
        for span in (s for s in picture.spans if s.vehicle == vehicle):
            end = span.end or now
            start, stop = date2num(span.start), date2num(end)
            if span.state in ("DISPATCHED", "RUNNING"):
                ax.broken_barh(
                    [(start, max(stop - start, 1e-3))],
                    (row - 0.35, 0.7),
                    facecolor=palette[vehicle],
                    alpha=0.35 if span.state == "DISPATCHED" else 0.9,
                    edgecolor="white",
                )
                if span.state == "RUNNING" and stop - start > extent / 25:  # room for its label
                    ax.text(
                        (start + stop) / 2,
                        row,
                        plain(span.label),
                        ha="center",
                        va="center",
                        fontsize=6,
                        clip_on=True,
                    )
            elif span.state in END_MARKS:
                colour, marker = END_MARKS[span.state]
                ax.plot(start, row, marker=marker, color=colour, markersize=10, markeredgewidth=2)
    for paused, resumed in picture.pauses:
        ax.axvspan(date2num(paused), date2num(resumed or now), color="#cccccc", alpha=0.5, label="paused")
    for when, what in picture.changes:
        ax.axvline(date2num(when), color="#555555", linestyle="--", linewidth=1)
        ax.annotate(plain(what), (date2num(when), rows - 0.5), rotation=90, fontsize=7, va="top", ha="right")
    ax.set_yticks(range(len(picture.vehicles)), [plain(v) for v in picture.vehicles])
    ax.set_ylim(-0.6, rows - 0.4)
    ax.invert_yaxis()
    ax.set_xlabel(f"seconds since the start ({origin:%Y-%m-%d %H:%M:%S %Z})")
    ax.set_title(
        plain(f"Mission {picture.mission_id}: tasks (light: dispatched, dark: running, | done, x failed)")
    )
    ax.grid(True, axis="x", linewidth=0.3)
    return fig


def timings_figure(mission_id: str, report: list[ActivityTiming]) -> Figure:
    """The Pareto charts of ``report`` (one panel per activity), as in the paper's Tables 4–8."""
    panels = max(len(report), 1)
    fig = _figure(12, 3.2 * panels)
    for index, activity in enumerate(report, start=1):
        ax = fig.add_subplot(panels, 1, index)
        names = [s.sub for s in activity.subs]
        shares = [s.share_pct for s in activity.subs]
        ax.bar(names, shares, color="#4a6785")
        cumulative = [sum(shares[: i + 1]) for i in range(len(shares))]
        line = ax.twinx()
        line.plot(names, cumulative, color="#d62728", marker="o")
        line.set_ylim(0, 105)
        line.set_ylabel("cumulative %")
        ax.set_ylabel("share %")
        ax.set_title(
            f"{activity.activity}: {activity.occurrences} times, {activity.total_ms:.1f} ms in all, "
            f"{activity.avg_ms:.3f} ms each"
        )
        ax.tick_params(axis="x", labelrotation=30, labelsize=8)
    if not report:
        fig.add_subplot().text(0.5, 0.5, plain(f"no timings recorded for {mission_id}"), ha="center")
    fig.suptitle(plain(f"Mission {mission_id}: where the time went"))
    return fig


def save(fig: Figure, path: Path, **options: Any) -> None:
    """Write ``fig`` to ``path`` in the format its extension names (``.png``, ``.svg``)."""
    fig.savefig(path, **options)
