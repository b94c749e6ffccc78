"""Wall time of two `mtrr` commands in fresh processes, beside their targets (issue 20, item 5).

Run: ``python -m benchmarks.bench_cli [--quick] [--runs 5] [--baseline c2ee47a]``. Writes
``benchmarks/results/cli.md``. Measured: ``mtrr --help`` (target ≤ 0.3 s) and ``mtrr validate
examples/plan-fig4.ttl --fleet examples/fleet.ttl`` (target ≤ 0.7 s), each run ``--runs`` times as
``python -m mtrr_kg …`` in a new process (interpreter start, imports, work and exit: what a user
waits for), median reported, alternating with the same commands of a baseline commit's tree
(``git archive``d into a temporary folder) when one is given. Then one ``-X importtime`` run of each
command shows which top-level imports its time goes to. The machine's load average is printed with
the figures: on a shared machine, compare the columns of one run.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results" / "cli.md"

#: (label, arguments after ``mtrr``, target in seconds)
COMMANDS: tuple[tuple[str, tuple[str, ...], float], ...] = (
    ("mtrr --help", ("--help",), 0.3),
    (
        "mtrr validate examples/plan-fig4.ttl --fleet examples/fleet.ttl",
        ("validate", "examples/plan-fig4.ttl", "--fleet", "examples/fleet.ttl"),
        0.7,
    ),
)


def baseline_tree(commit: str, folder: Path) -> Path:
    """The baseline commit's files (``git archive``) under ``folder``."""
    archive = folder / "base.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), commit], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(folder / "base", filter="data")
    return folder / "base"


def _run(tree: Path, args: tuple[str, ...], *flags: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(tree), "COLUMNS": "80"}
    done = subprocess.run(
        [sys.executable, *flags, "-m", "mtrr_kg", *args],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    if done.returncode != 0:
        raise SystemExit(
            f"mtrr {' '.join(args)} failed in {tree} (exit {done.returncode}):\n{done.stderr[-2000:]}"
        )
    return done


def wall(tree: Path, args: tuple[str, ...]) -> float:
    """Seconds from starting ``python -m mtrr_kg ARGS`` in ``tree`` to its exit."""
    started = time.perf_counter()
    _run(tree, args)
    return time.perf_counter() - started


def top_imports(tree: Path, args: tuple[str, ...], count: int = 6) -> list[tuple[str, float]]:
    """The top-level imports of one run that took longest (cumulative ms, ``-X importtime``)."""
    done = _run(tree, args, "-X", "importtime")
    found = []
    for line in done.stderr.splitlines():
        match = re.match(r"import time:\s+\d+ \|\s+(\d+) \| (\S.*)$", line)
        if match:  # no indent after the bar: imported by the program itself, not by another module
            found.append((match.group(2), int(match.group(1)) / 1000.0))
    return sorted(found, key=lambda item: -item[1])[:count]


def _load() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def _median_ms(samples: list[float]) -> str:
    return f"{statistics.median(samples) * 1000:,.0f} ms (min {min(samples) * 1000:,.0f})"


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write ``benchmarks/results/cli.md``; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 runs each, no baseline")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--baseline", default="c2ee47a", help="commit to compare with ('' for none)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    runs = 2 if args.quick else args.runs
    baseline = "" if args.quick else args.baseline
    out_path = args.out or (
        Path(tempfile.gettempdir()) / "mtrr-bench-quick" / "cli.md" if args.quick else RESULTS
    )
    load_before = _load()
    with tempfile.TemporaryDirectory() as tmp:
        trees = [("ours", ROOT)] + ([("base", baseline_tree(baseline, Path(tmp)))] if baseline else [])
        for _, tree in trees:  # warm the file cache and the bytecode of both trees: not measured
            for _, command, _ in COMMANDS:
                _run(tree, command)
        samples: dict[tuple[str, str], list[float]] = {}
        for i in range(runs):
            for name, tree in trees if i % 2 == 0 else trees[::-1]:
                for label, command, _ in COMMANDS:
                    samples.setdefault((name, label), []).append(wall(tree, command))
        imports = {label: top_imports(ROOT, command) for label, command, _ in COMMANDS}
    load_after = _load()
    lines = [
        "# `mtrr` start-up: wall time in fresh processes, beside the targets",
        "",
        f"Median of {runs} runs of `python -m mtrr_kg …` each in a new process (interpreter start, "
        "imports, work, exit), after one warm-up run; `python -m benchmarks.bench_cli`. "
        f"Load average (1 / 5 / 15 min) before {load_before}, after {load_after}; {os.cpu_count()} cores.",
        "",
        "| command | target | this tree | met |" + (f" {baseline} |" if baseline else ""),
        "|---|---:|---:|---|" + ("---:|" if baseline else ""),
    ]
    for label, _, target in COMMANDS:
        ours = samples[("ours", label)]
        met = "yes" if statistics.median(ours) <= target else "**no**"
        row = f"| `{label}` | ≤ {target * 1000:.0f} ms | {_median_ms(ours)} | {met} |"
        if baseline:
            row += f" {_median_ms(samples[('base', label)])} |"
        lines.append(row)
    lines += ["", "Where the time goes (this tree, one run, `-X importtime`, top-level imports):", ""]
    for label, top in imports.items():
        lines.append(f"- `{label}`: " + ", ".join(f"{name} {ms:,.0f} ms" for name, ms in top))
    text = "\n".join(lines) + "\n"
    print(text, end="", flush=True)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(text, encoding="utf-8")
    print(f"written {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
