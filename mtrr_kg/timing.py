"""Instrumentation of the MTRR activities, as the seed measured them (Tables 4–8 of the paper).

Each activity (``start``, ``task_report``, ``env_report``, ``event_report``) is timed per
sub-activity. Per-report timings are accumulated in memory and persisted to history as aggregated rows
(total milliseconds and count per mission, activity and sub-activity), so that instrumentation never
adds a write to the hot path.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

#: Sub-activities per activity, in the paper's order ("other" is what the named ones leave).
SUB_ACTIVITIES: dict[str, tuple[str, ...]] = {
    "start": (
        "validate",
        "availability",  # the fleet registry check, waiting for REPORT_STATE answers included
        "store_coordinates",
        "store_plan",
        "store_vehicles",
        "parse_vehicles",
        "subscribe",
        "publish_first",
        "other",
    ),
    "task_report": ("vehicle_info", "store_status", "notify", "next_action", "mission_end", "other"),
    "env_report": ("history", "graph", "salinity", "other"),
    "event_report": ("store_event", "notify", "other"),
}


class Stopwatch:
    """Times consecutive laps of one activity; ``finish()`` adds the unnamed rest as ``other``."""

    def __init__(self) -> None:
        self._t0 = self._last = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> float:
        """Close the current lap under ``name`` (accumulating if the name repeats); returns its ms."""
        now = time.perf_counter()
        ms = (now - self._last) * 1000.0
        self.laps[name] = self.laps.get(name, 0.0) + ms
        self._last = now
        return ms

    @contextmanager
    def section(self, name: str) -> Iterator[None]:
        """Time a block under ``name``; time before it counts as ``other``."""
        self.lap("other")
        try:
            yield
        finally:
            self.lap(name)

    def finish(self) -> dict[str, float]:
        now = time.perf_counter()
        self.laps["other"] = self.laps.get("other", 0.0) + (now - self._last) * 1000.0
        self._last = now
        return dict(self.laps)

    @property
    def total_ms(self) -> float:
        return (time.perf_counter() - self._t0) * 1000.0


@dataclass
class Aggregate:
    total_ms: float = 0.0
    count: int = 0


class TimingLedger:
    """Accumulates sub-activity timings per (mission, activity, sub) until they are persisted."""

    def __init__(self) -> None:
        self._pending: dict[tuple[str | None, str, str], Aggregate] = defaultdict(Aggregate)

    def add(self, mission: str | None, activity: str, laps: dict[str, float], count: int = 1) -> None:
        """Add one occurrence's laps, or the summed laps of ``count`` occurrences."""
        for sub, ms in laps.items():
            agg = self._pending[(mission, activity, sub)]
            agg.total_ms += ms
            agg.count += count

    def drain(self) -> list[tuple[str | None, str, str, float, int]]:
        """Everything accumulated since the last drain, as (mission, activity, sub, total_ms, count)."""
        out = [(m, a, s, agg.total_ms, agg.count) for (m, a, s), agg in self._pending.items()]
        self._pending.clear()
        return out

    def __len__(self) -> int:
        return len(self._pending)
