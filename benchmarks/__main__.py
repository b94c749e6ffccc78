"""Run the benchmarks: ``python -m benchmarks [--quick] [NAME ...]``.

Each module's ``main()`` runs in turn: ``replay``, ``scale`` and every ``bench_*.py`` of this folder
(by default all of them, or the ones named; ``bench_x`` may be called ``x``). ``--quick`` is a smoke
run: each module's own quick mode where it has one. ``--list`` prints the names. Results go to
``benchmarks/results/``.

The full run keeps to a budget (about 15 minutes on an idle 2-core machine): the modules whose own
full size takes much longer get smaller sizes from :data:`BUDGET` (printed when used);
``--no-budget`` runs every module at its own full size.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: Run first, in this order; any other ``bench_*.py`` follows in name order.
FIRST = ("bench_manager", "replay", "scale", "bench_validation")
#: Arguments of the full (budgeted) run for modules whose own full size is long: bench_store's full
#: run (100,000 vectors written, 1,000,000 read) took 23 minutes on the shared 2-core machine.
BUDGET: dict[str, list[str]] = {
    "bench_store": ["--vectors", "20000", "--seed-sample", "2000", "--read-vectors", "200000"],
    # Bulk-loading 1,000,000 vectors alone takes minutes on the shared machine.
    "bench_endpoint": ["--vectors", "200000"],
    # Ten minutes of 10,000 vehicles is the soak; make bench runs its first three.
    "bench_soak": ["--seconds", "180"],
}


def modules() -> list[str]:
    found = sorted(p.stem for p in HERE.glob("bench_*.py"))
    return [m for m in FIRST if m in found or (HERE / f"{m}.py").is_file()] + [
        m for m in found if m not in FIRST
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    parser.add_argument("--quick", action="store_true", help="smoke run: small sizes")
    parser.add_argument("--list", action="store_true", help="print the benchmark names and exit")
    parser.add_argument("--no-budget", action="store_true", help="every module at its own full size")
    args = parser.parse_args(argv)
    known = modules()
    if args.list:
        print("\n".join(known))
        return 0
    names = [n if n in known else f"bench_{n}" for n in args.names] or known
    unknown = [n for n in names if n not in known]
    if unknown:
        parser.error(f"unknown benchmark(s) {', '.join(unknown)}; choose from {', '.join(known)}")
    failed = []
    for name in names:
        module = importlib.import_module(f"benchmarks.{name}")
        run = module.main
        started = time.perf_counter()
        print(f"\n=== {name}{' (quick)' if args.quick else ''} ===", flush=True)
        try:
            if inspect.signature(run).parameters:
                extra = [] if args.quick or args.no_budget else BUDGET.get(name, [])
                if extra:
                    print(f"(budget: {' '.join(extra)}; --no-budget for the module's full size)", flush=True)
                run(["--quick"] if args.quick else extra)
            else:
                run()  # takes no options: always its own (short) size
        except (Exception, SystemExit) as exc:  # one failing benchmark does not stop the others
            if isinstance(exc, SystemExit) and exc.code in (0, None):
                continue
            print(f"=== {name} failed: {exc!r}", file=sys.stderr, flush=True)
            failed.append(name)
        print(f"=== {name}: {time.perf_counter() - started:.1f} s", flush=True)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
