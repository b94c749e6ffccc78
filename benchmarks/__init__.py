"""Benchmarks of mtrr-kg (``make bench``, ``python -m benchmarks``); never part of ``make test``."""
