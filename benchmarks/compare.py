"""Two commits' benchmark figures side by side, measured in one run: ``python -m benchmarks.compare``.

A refactor must not make the product slower, and "no figure worse than before" is only a claim when
both figures come from the same machine under the same load. This runs the named benchmarks for a
base commit and for the working tree **alternately** (base, head, base, head, …), so drift in the
machine's load falls on both sides alike, then pairs the figures of each results table row by row and
writes one markdown table with base, head and their ratio.

The base commit is checked out in a temporary ``git worktree`` and run with this interpreter, its own
folder first on ``PYTHONPATH`` (so ``mtrr_kg`` resolves to the base's code, not to the editable
install of the working tree). Each benchmark writes its usual ``benchmarks/results/*.md`` in its own
tree; the markdown tables there are what is compared: a row is matched by its text cells (the
figure's name, the store…), each numeric cell becomes ``base → head (×ratio)``, the median over the
rounds. A benchmark whose output changed shape between the commits pairs only the rows both have.

Usage::

    python -m benchmarks.compare --base c2ee47a bench_manager bench_start --rounds 2
    python -m benchmarks.compare --base main~5 --quick inference
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "benchmarks" / "results" / "compare.md"
#: A figure: an optional percentile label, a number, then a unit, a space or the end (``76.3 ms``,
#: ``p95 140.5``, ``1,428``, ``16.3%``); a target (``≤ 60 ms``) or a date is text.
_FIGURE = re.compile(r"^(?:p\d+\s+)?(-?\d[\d,]*(?:\.\d+)?)(?=\s|$|[%a-zµ×/])")


@dataclass
class Table:
    """One markdown table of a results file: its header, and its rows keyed by their text cells."""

    header: tuple[str, ...]
    rows: dict[tuple[str, ...], list[str]] = field(default_factory=dict)


def number(cell: str) -> float | None:
    """The figure a results cell states (``76.3 ms`` → 76.3, ``p95 140.5`` → 140.5, ``1,428`` → 1428),
    or None for a text cell. A cell with two figures (``73.0 / 140.5``) counts as its first."""
    match = _FIGURE.match(cell.strip())
    if match is None:
        return None
    return float(match.group(1).replace(",", ""))


def tables(markdown: str) -> list[Table]:
    """The tables of a markdown text, in order; a row's key is the tuple of its text cells before its
    first figure, made unique by a counter when two rows share it (a table of figures only is paired
    row by row)."""
    found: list[Table] = []
    current: Table | None = None
    for line in markdown.splitlines():
        if not line.startswith("|"):
            current = None
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if current is None:
            current = Table(tuple(cells))
            found.append(current)
            continue
        if all(re.fullmatch(r":?-+:?", c) for c in cells if c):
            continue  # the separator row
        # The row's name: its text cells before the first figure (after it, a verdict such as "holds:
        # yes" may differ between the two sides and must not unpair them).
        first = next((i for i, c in enumerate(cells) if number(c) is not None), len(cells))
        key = tuple(cells[:first]) if first else ()
        n, unique = 1, key
        while unique in current.rows:
            n += 1
            unique = (*key, f"#{n}")
        current.rows[unique] = cells
    return found


def pair(base: dict[str, str], head: dict[str, str], header: Sequence[str]) -> list[str]:
    """One row's cells, column by column of ``header`` (matched by name: two runs may order their
    columns differently): numeric cells become ``base → head (×head/base)``, text cells are head's."""
    out = []
    for column in header:
        b, h = base.get(column, ""), head.get(column, "")
        nb, nh = number(b), number(h)
        if nb is None or nh is None:
            out.append(h)
        elif nb == 0:
            out.append(f"{b} → {h}")
        else:
            out.append(f"{b} → {h} (×{nh / nb:.2f})")
    return out


def median_cells(rounds: list[list[str]]) -> list[str]:
    """One row from several rounds of it: each numeric cell the median of its rounds (text as in the
    first round)."""
    merged = list(rounds[0])
    for i, cell in enumerate(merged):
        values = [number(r[i]) for r in rounds if i < len(r)]
        if cell and all(v is not None for v in values):
            nums = [v for v in values if v is not None]
            med = statistics.median(nums)
            merged[i] = f"{med:.3g}" if abs(med) < 100 else f"{med:,.0f}"
    return merged


def compare_markdown(base_rounds: list[str], head_rounds: list[str]) -> str:
    """The side-by-side tables of one results file measured in several rounds on each side."""
    lines: list[str] = []
    base_tables = [tables(text) for text in base_rounds]
    head_tables = [tables(text) for text in head_rounds]
    everyone = base_tables + head_tables
    for index, head_table in enumerate(head_tables[0]):
        if any(index >= len(t) for t in everyone):
            break
        common = [k for k in head_table.rows if all(k in t[index].rows for t in everyone)]
        if not common or not any(number(c) is not None for k in common for c in head_table.rows[k]):
            continue
        header = head_table.header
        lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for key in common:
            sides = []
            for side in (base_tables, head_tables):
                rounds = [_by_column(t[index], key, header) for t in side]
                sides.append(dict(zip(header, median_cells(rounds), strict=True)))
            lines.append("| " + " | ".join(pair(sides[0], sides[1], header)) + " |")
    return "\n".join(lines)


def _by_column(table: Table, key: tuple[str, ...], header: Sequence[str]) -> list[str]:
    """Row ``key`` of ``table`` with its cells in the order of ``header`` (by column name)."""
    cells = dict(zip(table.header, table.rows[key], strict=False))
    return [cells.get(column, "") for column in header]


@contextmanager
def base_tree(rev: str) -> Iterator[Path]:
    """A temporary worktree of ``rev`` (removed afterwards)."""
    folder = Path(tempfile.mkdtemp(prefix="mtrr-bench-base-"))
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(folder), rev], check=True)
    try:
        yield folder
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(folder)], check=False)
        shutil.rmtree(folder, ignore_errors=True)


def run_once(tree: Path, name: str, quick: bool) -> dict[str, str]:
    """Run benchmark ``name`` in ``tree``; the results markdown files it wrote, by name.

    Full runs write ``benchmarks/results/``; smoke runs (``--quick``) write ``$TMPDIR/mtrr-bench-quick``,
    so each run gets a ``TMPDIR`` of its own. The committed results are put back as they were."""
    results = tree / "benchmarks" / "results"
    results.mkdir(parents=True, exist_ok=True)
    kept = {p: p.read_bytes() for p in results.iterdir() if p.is_file()}
    before = {p.name: p.stat().st_mtime for p in results.glob("*.md")}
    with tempfile.TemporaryDirectory(prefix="mtrr-bench-tmp-") as tmp:
        env = {**os.environ, "PYTHONPATH": str(tree), "TMPDIR": tmp}
        cmd = [sys.executable, "-m", "benchmarks", name, *(["--quick"] if quick else [])]
        done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"{name} failed in {tree} (rc {done.returncode}):\n{done.stderr[-2000:]}")
        written = {p.name: p.read_text() for p in (Path(tmp) / "mtrr-bench-quick").glob("*.md")}
        written |= {
            p.name: p.read_text() for p in results.glob("*.md") if before.get(p.name) != p.stat().st_mtime
        }
    # The committed results stay as they were: a comparison run (often at quick sizes) is not the record.
    for p in results.iterdir():
        if p.is_file() and p not in kept:
            p.unlink()
    for p, content in kept.items():
        p.write_bytes(content)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.compare", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("names", nargs="+", help="benchmarks to run (as python -m benchmarks takes them)")
    parser.add_argument("--base", required=True, help="the commit to compare the working tree with")
    parser.add_argument("--rounds", type=int, default=1, help="alternating runs on each side (default 1)")
    parser.add_argument("--quick", action="store_true", help="each benchmark's smoke size")
    parser.add_argument("--out", type=Path, default=OUT, help=f"markdown written (default {OUT})")
    args = parser.parse_args(argv)
    head_rev = subprocess.run(
        ["git", "-C", str(REPO), "describe", "--always", "--dirty"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    sections = [
        f"# Benchmarks side by side: {args.base} (base) → {head_rev} (head)",
        "",
        f"Measured in one run, alternating base and head, {args.rounds} round(s) each"
        f"{' (quick sizes)' if args.quick else ''}; each figure base → head (×head/base), the median of"
        f" the rounds. Load at the start: {os.getloadavg()[0]:.2f}. Command: "
        f"`python -m benchmarks.compare {' '.join(argv if argv is not None else sys.argv[1:])}`",
    ]
    with base_tree(args.base) as base:
        for name in args.names:
            got: dict[str, tuple[list[str], list[str]]] = {}
            for _ in range(args.rounds):
                for side, tree in ((0, base), (1, REPO)):
                    for file, text in run_once(tree, name, args.quick).items():
                        got.setdefault(file, ([], []))[side].append(text)
                    print(f"compare: {name} on {'base' if side == 0 else 'head'} done", flush=True)
            for file, (b, h) in sorted(got.items()):
                if b and h:
                    sections += ["", f"## {name}: {file}", compare_markdown(b, h)]
    args.out.write_text("\n".join(sections) + "\n")
    print(f"compare: wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
