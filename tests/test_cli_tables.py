"""Tables at 80 columns (issue 13 item 12): they wrap or abbreviate, never cut a header or a cell to a
letter and an ellipsis, and never run past the terminal's width. (The demo's tables: test_cli_demo.py.)"""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner
from rich.table import Table

from mtrr_kg.cli import main
from mtrr_kg.cli.output import render
from tests.test_cli_exit_codes import data

__all__ = ["data"]


def _table_lines(out: str) -> list[str]:
    return [line for line in out.splitlines() if line[:1] in "┏┃┡│└"]


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["query", "--list"], ["analyst/where-is-everyone", "analyst/vehicle-track", "params"]),
        (["query", "analyst/vehicles"], ["codename", "capabilities", "maxDepth", "PORTO1"]),
        (["query", "analyst/mission-progress", "-p", "missionId=relay"], ["vehicle", "tasks"]),
        (["kg", "stats"], ["named graph", "quads", "total"]),
        (["report", "timings", "relay"], ["sub-activity", "cumulative", "validate", "store_plan"]),
    ],
    ids=lambda v: " ".join(v[:2]) if isinstance(v, list) and v and v[0] in ("query", "kg", "report") else "",
)
def test_tables_fit_80_columns(data: Path, args: list[str], words: list[str]) -> None:
    result = CliRunner().invoke(
        main, [*args, "--data", str(data)], env={"COLUMNS": "80"}, catch_exceptions=False
    )
    assert result.exit_code == 0, result.output
    lines = _table_lines(result.stdout)
    assert lines, result.stdout
    assert max(len(line) for line in lines) <= 80, result.stdout
    assert all(line[-1] in "┓┃┩│┘" for line in lines), "the right edge is drawn: nothing cropped"
    assert "…" not in result.stdout
    for word in words:
        assert word in result.stdout, f"{word!r} is cut: {result.stdout}"


def test_a_wide_table_wraps_cells_and_keeps_names_whole() -> None:
    table = Table()
    table.add_column("name", no_wrap=True)
    for header in ("description", "availability", "capabilities", "last seen"):
        table.add_column(header)
    table.add_row(
        "DepthLimitExceeded", "x " * 40, "available", "mtrr:CTDSensor mtrr:SideScanSonar", "2026-03-01"
    )
    out = render(table, width=80)
    lines = _table_lines(out)
    assert max(len(line) for line in lines) == 80 and "…" not in out
    for word in ("DepthLimitExceeded", "description", "availability", "capabilities", "available"):
        assert word in out
