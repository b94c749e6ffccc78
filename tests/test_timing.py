from __future__ import annotations

import time

from mtrr_kg.timing import Stopwatch, TimingLedger


def test_stopwatch_laps_add_up_to_the_total_with_other_for_the_rest() -> None:
    watch = Stopwatch()
    time.sleep(0.002)
    watch.lap("validate")
    with watch.section("store"):
        time.sleep(0.002)
    laps = watch.finish()
    assert laps["validate"] >= 1.5 and laps["store"] >= 1.5
    assert set(laps) == {"validate", "store", "other"}
    assert abs(sum(laps.values()) - watch.total_ms) < 1.0


def test_ledger_aggregates_per_mission_activity_and_sub_until_drained() -> None:
    ledger = TimingLedger()
    ledger.add("m1", "task_report", {"vehicle_info": 1.0, "other": 0.5})
    ledger.add("m1", "task_report", {"vehicle_info": 3.0})
    ledger.add(None, "env_report", {"history": 2.0})
    rows = {(m, a, s): (t, n) for m, a, s, t, n in ledger.drain()}
    assert rows[("m1", "task_report", "vehicle_info")] == (4.0, 2)
    assert rows[("m1", "task_report", "other")] == (0.5, 1)
    assert rows[(None, "env_report", "history")] == (2.0, 1)
    assert ledger.drain() == [] and len(ledger) == 0
