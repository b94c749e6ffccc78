"""How commands print: one ``--format`` option with the same names everywhere, and tables that fit.

Format names (docs/cli.md): ``table`` (for people: a table, or plain lines where there is nothing
tabular), ``json`` and ``csv`` (for programs, where the output is tabular), and the RDF names
``turtle``, ``ntriples``, ``nquads``, ``trig``, ``jsonld``, ``xml`` where the output is RDF. Older
spellings (``text``, ``ttl``, ``nt``, ``nq``, and the ``--json`` flag of the operator commands) still
work and print a deprecation warning on stderr.

Tables are drawn as wide as the terminal (``COLUMNS`` when set, 80 off a terminal, as rich does): a
column never shrinks below its header's longest word, and cells wrap (fold) instead of being cut.
"""

from __future__ import annotations

import functools
import io
import shutil
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any, TypeAlias, TypeVar

import click

if TYPE_CHECKING:  # rich loads when a table is drawn, not for every command that has a --format
    from rich.console import RenderableType
    from rich.table import Table

F = TypeVar("F", bound=Callable[..., Any])

#: Old spelling → current name, accepted with a warning.
DEPRECATED_FORMATS = {"text": "table", "ttl": "turtle", "nt": "ntriples", "nq": "nquads"}

#: RDF output names, in help order.
RDF_FORMATS = ("turtle", "ntriples", "nquads", "trig", "jsonld", "xml")


if TYPE_CHECKING:
    _Choice: TypeAlias = click.Choice[str]
else:  # click.Choice is generic only from click 8.2; pyproject allows 8.1
    _Choice = click.Choice


class FormatChoice(_Choice):
    """A ``click.Choice`` of format names that also accepts their deprecated spellings."""

    def __init__(self, choices: Sequence[str]) -> None:
        super().__init__(list(choices))
        self.aliases = {old: new for old, new in DEPRECATED_FORMATS.items() if new in choices}

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and value in self.aliases:
            new = self.aliases[value]
            click.echo(f"mtrr: warning: --format {value} is deprecated, use --format {new}", err=True)
            value = new
        return super().convert(value, param, ctx)


def format_option(
    *choices: str, default: str | None = "table", help: str | None = None, json_flag: bool = False
) -> Callable[[F], F]:
    """``--format`` (keyword argument ``output_format``) with ``choices``, ``default`` first in help.

    ``json_flag`` also accepts the old ``--json`` flag (hidden, deprecated) as ``--format json``.
    """

    def decorate(func: F) -> F:
        target: Callable[..., Any] = func
        if json_flag:

            @functools.wraps(func)
            def with_json_flag(*args: Any, json_flag_given: bool = False, **kwargs: Any) -> Any:
                if json_flag_given:
                    click.echo("mtrr: warning: --json is deprecated, use --format json", err=True)
                    kwargs["output_format"] = "json"
                return func(*args, **kwargs)

            target = click.option("--json", "json_flag_given", is_flag=True, hidden=True)(with_json_flag)
        target = click.option(
            "--format",
            "output_format",
            type=FormatChoice(choices),
            default=default,
            show_default=True,
            help=help,
        )(target)
        return target  # type: ignore[return-value]

    return decorate


def short_time(value: datetime) -> str:
    """A time for a table cell: UTC to the second, ``2026-03-01 12:00:05Z`` (wraps at the space)."""
    return value.astimezone(UTC).strftime("%Y-%m-%d %H:%M:%SZ")


def terminal_width() -> int:
    """Columns to draw in: ``$COLUMNS``, else the terminal's, else 80."""
    return shutil.get_terminal_size((80, 24)).columns


def fit(table: Table, width: int) -> Table:
    """Give ``table``'s columns widths that fit ``width`` terminal columns, wrapping (folding) long
    cells instead of cutting them, and never narrower than the longest word of a column's header
    (so a header is never cut to a letter and an ellipsis).

    A column its caller made ``no_wrap=True`` holds names to copy (query names, event kinds): it
    keeps its widest cell whole when the others can still fit their headers beside it. The widths
    are computed here, by water-filling from those minimums: rich's own shrinking overshoots the
    width once minimum widths are set, and then crops the table's right edge.
    """
    columns = table.columns
    if not columns:
        return table
    header = [max((len(w) for w in str(c.header).split()), default=1) for c in columns]
    widest = [max([header[i], *(_cell_width(cell) for cell in c.cells)]) for i, c in enumerate(columns)]
    keep = [c.no_wrap for c in columns]
    for column in columns:
        column.no_wrap = False
        column.overflow = "fold"
    # One space of padding on either side of each cell, a separator between columns, two edges.
    separators = (len(columns) - 1 + (2 if table.show_edge else 0)) if table.box is not None else 0
    room = width - 2 * len(columns) - separators
    if sum(widest) <= room:
        return table  # fits as it is
    # Minimum widths, most readable first: names whole and words unbroken (up to 12 characters, so
    # a date or a short word stays on one line), then unbroken words only, then headers only.
    words = [
        max(header[i], min(12, max((_longest_word(cell) for cell in c.cells), default=0)))
        for i, c in enumerate(columns)
    ]
    candidates = (
        [widest[i] if keep[i] else words[i] for i in range(len(columns))],
        [widest[i] if keep[i] else header[i] for i in range(len(columns))],
        words,
        header,
    )
    low = next((c for c in candidates if sum(c) <= room), None)
    if low is None:
        return table  # too many columns for any width: rich folds what it can
    sizes = _water_fill(low, widest, room)
    for column, size in zip(columns, sizes, strict=True):
        column.width = size
    return table


def _plain(cell: object) -> str:
    from rich.text import Text

    return cell.plain if isinstance(cell, Text) else str(cell)


def _cell_width(cell: object) -> int:
    text = _plain(cell)
    return max((len(line) for line in text.splitlines()), default=0)


def _longest_word(cell: object) -> int:
    text = _plain(cell)
    return max((len(word) for word in text.split()), default=0)


def _water_fill(low: list[int], high: list[int], room: int) -> list[int]:
    """Widths from ``low`` raised one column at a time, narrowest first, up to ``high``, until
    their sum is ``room``: short columns get all they need, long ones share what is left."""
    sizes = list(low)
    spare = room - sum(sizes)
    while spare > 0:
        growable = [i for i in range(len(sizes)) if sizes[i] < high[i]]
        if not growable:
            break
        for i in sorted(growable, key=lambda i: sizes[i]):
            if spare == 0:
                break
            sizes[i] += 1
            spare -= 1
    return sizes


def render(*items: RenderableType, width: int | None = None) -> str:
    """``items`` (tables fitted by :func:`fit`, text) as plain text ``width`` columns wide."""
    from rich.console import Console
    from rich.table import Table

    console = Console(
        file=io.StringIO(),
        width=width or terminal_width(),
        color_system=None,
        force_terminal=False,
        soft_wrap=False,
    )
    for item in items:
        console.print(fit(item, console.width) if isinstance(item, Table) else item)
    out = console.file
    assert isinstance(out, io.StringIO)
    return out.getvalue().rstrip("\n")


def echo_tables(*items: RenderableType) -> None:
    """Print ``items`` as :func:`render` draws them, on stdout."""
    click.echo(render(*items))
