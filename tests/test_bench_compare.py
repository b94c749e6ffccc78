"""The side-by-side benchmark comparison pairs the right figures (benchmarks/compare.py)."""

from __future__ import annotations

from benchmarks.compare import compare_markdown, number, tables

BASE = """# Manager speed

| figure | stores | target | median | n | holds |
|---|---|---|---:|---:|---|
| start (wall) | disk | ≤ 60 ms | 76.3 ms | 20 | no |
| start (wall) | tmpfs | ≤ 60 ms | 74.7 ms | 20 | no |
| COMPLETED → next | disk | p99 ≤ 1 ms | p99 3.212 | 208 | no |
"""

HEAD = BASE.replace("76.3 ms", "38.15 ms").replace("p99 3.212", "p99 6.424")


def test_a_figure_is_read_from_its_cell_and_a_target_or_a_word_is_not() -> None:
    assert number("76.3 ms") == 76.3
    assert number("p95 140.5") == 140.5
    assert number("1,428") == 1428
    assert number("16.3%") == 16.3
    assert number("≤ 60 ms") is None
    assert number("p99 ≤ 1 ms") is None
    assert number("disk") is None
    assert number("2026-12-12") is None


def test_rows_are_keyed_by_their_text_cells_before_the_first_figure() -> None:
    (table,) = tables(BASE)
    assert table.header[0] == "figure"
    assert ("start (wall)", "disk", "≤ 60 ms") in table.rows
    assert ("start (wall)", "tmpfs", "≤ 60 ms") in table.rows


def test_each_figure_is_paired_with_its_twin_and_the_ratio_is_head_over_base() -> None:
    out = compare_markdown([BASE], [HEAD])
    lines = {line.split("|")[2].strip() + line.split("|")[1].strip(): line for line in out.splitlines()[3:]}
    assert "76.3 → 38.1 (×0.50)" in lines["diskstart (wall)"]
    assert "74.7 → 74.7 (×1.00)" in lines["tmpfsstart (wall)"]
    assert "3.21 → 6.42 (×2.00)" in lines["diskCOMPLETED → next"]


def test_the_median_of_the_rounds_is_compared() -> None:
    slow = BASE.replace("76.3 ms", "500 ms")
    out = compare_markdown([BASE, slow, BASE], [HEAD, HEAD, HEAD])
    assert "76.3 → 38.1 (×0.50)" in out


def test_a_row_only_one_side_has_is_left_out() -> None:
    extra = HEAD + "| new figure | disk | — | 1.0 ms | 5 | yes |\n"
    assert "new figure" not in compare_markdown([BASE], [extra])


def test_columns_are_matched_by_name_when_the_two_runs_order_them_differently() -> None:
    base = "| validate | store_plan |\n|---:|---:|\n| 10 | 40 |\n"
    head = "| store_plan | validate |\n|---:|---:|\n| 20 | 5 |\n"
    out = compare_markdown([base], [head])
    assert "| 40 → 20 (×0.50) | 10 → 5 (×0.50) |" in out


def test_a_verdict_after_the_figures_does_not_unpair_a_row() -> None:
    head = HEAD.replace("| 20 | no |", "| 20 | yes |", 1)
    assert "76.3 → 38.1 (×0.50)" in compare_markdown([BASE], [head])
