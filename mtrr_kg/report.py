"""Per-mission timing reports, like the paper's Tables 4–8: totals per sub-activity, the average
per report, and the Pareto share of each sub-activity in its activity."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from mtrr_kg.errors import UnknownMission
from mtrr_kg.store.history import History
from mtrr_kg.timing import SUB_ACTIVITIES


@dataclass(frozen=True)
class SubActivityTiming:
    sub: str
    total_ms: float
    avg_ms: float  # per occurrence of the activity (per report; the start happens once)
    share_pct: float  # of the activity's total


@dataclass(frozen=True)
class ActivityTiming:
    activity: str
    occurrences: int
    total_ms: float
    subs: tuple[SubActivityTiming, ...]  # Pareto order: largest share first

    @property
    def avg_ms(self) -> float:
        return self.total_ms / self.occurrences if self.occurrences else 0.0


def timing_report(history: History, mission_id: str) -> list[ActivityTiming]:
    """The timings history holds for ``mission_id``, per activity in the paper's order.

    Raises :class:`UnknownMission` when history has no such mission.
    """
    if history.mission(mission_id) is None:
        raise UnknownMission(f"no mission {mission_id!r} in the history")
    totals: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    counts: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for rec in history.timings(mission_id):
        totals[rec.activity][rec.sub] += rec.ms
        counts[rec.activity][rec.sub] += rec.count
    order = [a for a in SUB_ACTIVITIES if a in totals] + sorted(a for a in totals if a not in SUB_ACTIVITIES)
    out: list[ActivityTiming] = []
    for activity in order:
        subs = totals[activity]
        # Every occurrence closes an "other" lap, so its count is the number of occurrences.
        n = max(counts[activity].get("other", 0), *counts[activity].values())
        total = sum(subs.values())
        rows = sorted(
            (
                SubActivityTiming(sub, ms, ms / n if n else 0.0, 100.0 * ms / total if total else 0.0)
                for sub, ms in subs.items()
            ),
            key=lambda r: -r.total_ms,
        )
        out.append(ActivityTiming(activity, n, total, tuple(rows)))
    return out
