"""Run the benchmarks: ``python -m benchmarks [--quick] [NAME ...]``.

Each module's ``main()`` runs in turn (every module by default, or the ones named: ``replay``,
``scale``, ``bench_manager`` (alias ``manager``), ``bench_store`` (``store``), ``bench_validation``
(``validation``), ``bench_transport`` (``transport``)). ``--quick`` is a smoke run: each module's own
quick mode where it has one. ``--list`` prints the names. Results go to ``benchmarks/results/``.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
import time

#: In the order `make bench` runs them (the shortest first).
MODULES = ("bench_manager", "replay", "scale", "bench_validation", "bench_store", "bench_transport")
ALIASES = {"manager": "bench_manager", "store": "bench_store", "validation": "bench_validation",
           "transport": "bench_transport"}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    parser.add_argument("--quick", action="store_true", help="smoke run: small sizes")
    parser.add_argument("--list", action="store_true", help="print the benchmark names and exit")
    args = parser.parse_args(argv)
    if args.list:
        print("\n".join(MODULES))
        return 0
    names = [ALIASES.get(n, n) for n in args.names] or list(MODULES)
    unknown = [n for n in names if n not in MODULES]
    if unknown:
        parser.error(f"unknown benchmark(s) {', '.join(unknown)}; choose from {', '.join(MODULES)}")
    failed = []
    for name in names:
        module = importlib.import_module(f"benchmarks.{name}")
        run = module.main
        started = time.perf_counter()
        print(f"\n=== {name}{' (quick)' if args.quick else ''} ===", flush=True)
        try:
            if inspect.signature(run).parameters:
                run(["--quick"] if args.quick else [])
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
