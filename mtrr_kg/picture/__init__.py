"""The mission picture: a map, a task timeline and the timing Pareto charts, as PNG, SVG or HTML.

:func:`draw` is the one entry point (``mtrr report map|timeline|timings --chart`` call it): it gathers
the mission from the history (:mod:`mtrr_kg.picture.mission`) and writes the file its extension names.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from mtrr_kg.errors import InputError
from mtrr_kg.store.history import History

__all__ = ["PICTURES", "draw"]

Picture = Literal["map", "timeline", "timings"]

#: The file types each picture can be written as.
PICTURES: dict[str, tuple[str, ...]] = {
    "map": (".png", ".svg", ".html"),
    "timeline": (".png", ".svg", ".html"),
    "timings": (".png", ".svg"),
}


def draw(history: History, mission_id: str, picture: Picture, path: Path) -> Path:
    """Draw ``picture`` of ``mission_id`` into ``path``; returns the path written.

    Raises InputError for a file type the picture cannot be written as, UnknownMission for a mission
    the history does not hold. The file is written whole or not at all (a temporary file, renamed)."""
    suffix = path.suffix.lower()
    if suffix not in PICTURES[picture]:
        kinds = ", ".join(PICTURES[picture])
        raise InputError(f"{path}: a {picture} is written as {kinds}, not {suffix or 'no extension'}")
    from mtrr_kg.picture import charts, html
    from mtrr_kg.picture.mission import gather

    temporary = path.with_name(f".{path.name}.partial")
    try:
        if picture == "timings":
            from mtrr_kg.report import timing_report

            charts.save(
                charts.timings_figure(mission_id, timing_report(history, mission_id)),
                temporary,
                format=suffix[1:],
            )
        else:
            gathered = gather(history, mission_id)
            if suffix == ".html":
                text = html.map_html(gathered) if picture == "map" else html.timeline_html(gathered)
                temporary.write_text(text, encoding="utf-8")
            else:
                figure = charts.map_figure(gathered) if picture == "map" else charts.timeline_figure(gathered)
                charts.save(figure, temporary, format=suffix[1:])
        temporary.replace(path)
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from exc
    finally:
        temporary.unlink(missing_ok=True)
    return path
