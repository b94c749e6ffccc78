"""Large mission starts, this tree beside a baseline commit, in one run (issue 20, item 4).

Run: ``python -m benchmarks.bench_start [--quick] [--sizes 100,1000,10000] [--baseline a8aeb9c]``.
Writes ``benchmarks/results/start.md``. For each size, one start of a plan of that many actions over
the four example vehicles (``benchmarks.scale.start_large``: fresh manager, stores on disk,
validation included), once with this tree's code and once with the baseline's, each in its own
process, alternating which goes first. The baseline's code is ``git archive``d into a temporary
folder (no worktree is created). Reported: wall and process CPU time, and the manager's laps
(validate, store_plan, parse_vehicles, ...). The curve is linear when 10× the actions costs about 10×.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results" / "start.md"

_CHILD = """
import json, sys, tempfile, time
from pathlib import Path
from benchmarks.scale import start_large
n = int(sys.argv[1])
with tempfile.TemporaryDirectory() as tmp:
    start_large(12, Path(tmp) / "warm")  # imports, shapes, ontology: not what is measured
    c0 = time.process_time()
    run = start_large(n, Path(tmp) / "run")
    cpu = (time.process_time() - c0) * 1000.0
print(json.dumps({"ms": run.ms, "cpu_ms": cpu, "laps": run.laps}))
"""


def baseline_tree(commit: str, folder: Path) -> Path:
    """The baseline commit's files (``git archive``) under ``folder``."""
    archive = folder / "base.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), commit], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(folder / "base", filter="data")
    return folder / "base"


def one(tree: Path, n: int) -> dict[str, object]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(n)], cwd=tree, env=env, capture_output=True, text=True
    )
    if out.returncode != 0:
        raise SystemExit(f"start of {n} actions failed in {tree}:\n{out.stderr[-2000:]}")
    result: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write ``benchmarks/results/start.md``; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="100 and 1,000 actions only")
    parser.add_argument("--sizes", default="100,1000,10000")
    parser.add_argument("--baseline", default="a8aeb9c", help="commit to compare with")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    sizes = [100, 1000] if args.quick else [int(x) for x in args.sizes.split(",")]
    out_path = args.out or (
        Path(tempfile.gettempdir()) / "mtrr-bench-quick" / "start.md" if args.quick else RESULTS
    )
    lines = [
        f"# Large starts: this tree against {args.baseline}, same run",
        "",
        "One start per size and tree, each in its own process after a warm-up start (fresh manager, "
        "embedded graph and SQLite history on disk, validation included; `benchmarks.scale.start_large`). "
        "Shared 2-core machine, other jobs running: compare the two columns of a row. Written by "
        "`python -m benchmarks.bench_start`.",
        "",
        "| actions | baseline wall (CPU) | this tree wall (CPU) | this tree: validate / store_plan / "
        "parse_vehicles / store_vehicles / publish_first ms | baseline parse_vehicles ms |",
        "|---:|---:|---:|---:|---:|",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        base = baseline_tree(args.baseline, Path(tmp))
        for i, n in enumerate(sizes):
            trees = [("base", base), ("ours", ROOT)]
            runs = dict((name, one(tree, n)) for name, tree in (trees if i % 2 == 0 else trees[::-1]))
            b, o = runs["base"], runs["ours"]
            laps = o["laps"]
            assert isinstance(laps, dict)
            blaps = b["laps"]
            assert isinstance(blaps, dict)
            parts = " / ".join(
                f"{laps.get(k, 0.0):.0f}"
                for k in ("validate", "store_plan", "parse_vehicles", "store_vehicles", "publish_first")
            )
            row = (
                f"| {n:,} | {b['ms']:,.0f} ms ({b['cpu_ms']:,.0f}) | {o['ms']:,.0f} ms ({o['cpu_ms']:,.0f}) "
                f"| {parts} | {blaps.get('parse_vehicles', 0.0):,.0f} |"
            )
            print(row, flush=True)
            lines.append(row)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"written {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
