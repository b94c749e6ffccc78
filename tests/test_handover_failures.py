"""What a hand-over does when its commit fails, and what the serve loop's tick leaves to it
(review of integ, H1 and M5; mtrr_kg/mission/handover.py). The rig is test_crash_handover's
(tests/handover_kit.py): an in-process bus that acknowledges as MQTT does."""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mtrr_kg.errors import HistoryRefused, StoreError, StoreUnavailable
from mtrr_kg.model import TaskState, TaskStatusReport
from mtrr_kg.store.history import HistoryBatch
from tests.handover_kit import RELAY, Rig, hold_the_puback_commit, started_relay, take_the_history_down


@pytest.fixture(name="rig")
def _rig(tmp_path: Path) -> Iterator[Rig]:
    """A relay mission whose first task went out (as test_crash_handover's ``rig``)."""
    r = started_relay(tmp_path)
    yield r
    r.close()


def _refuse_row_of(monkeypatch: pytest.MonkeyPatch, msg_id: str) -> None:
    """The history refuses the report row of ``msg_id`` for good (as a too-long msg_id would be)."""
    append = HistoryBatch.append_status

    def refusing(self: HistoryBatch, report: TaskStatusReport, **kw: Any) -> bool:
        if report.msg_id == msg_id:
            raise HistoryRefused(f"report msg_id {msg_id!r} refused")
        return append(self, report, **kw)

    monkeypatch.setattr(HistoryBatch, "append_status", refusing)


def test_a_held_report_refused_for_good_is_not_stored_and_blocks_nothing(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    first = rig.fleet.report("NTNU", "COMPLETED")
    _refuse_row_of(monkeypatch, first)
    rig.bus.puback()
    # Not retried: no longer held, acknowledged (as any report refused for good), and notified.
    assert not rig.manager.book.held
    assert rig.bus.events == ["publish auv-2", f"ack {first}"]
    refused = [n for n in rig.history.notifications("relay") if n.kind == "report_not_stored"]
    assert [n.detail["msg_id"] for n in refused] == [first]
    # What it decided is in the history all the same: the next task went out.
    assert rig.state("auv-1") is TaskState.COMPLETED and rig.state("auv-2") is TaskState.DISPATCHED
    assert rig.dispatched().count("auv-2") == 1
    # The vehicle's next report is taken, stored and acknowledged, not blamed for the first.
    second = rig.fleet.report("NTNU", "RUNNING")
    assert rig.bus.events[-1] == f"ack {second}"
    assert rig.reports() == [second] and rig.state("auv-2") is TaskState.RUNNING
    refused = [n for n in rig.history.notifications("relay") if n.kind == "report_not_stored"]
    assert [n.detail["msg_id"] for n in refused] == [first]


def test_a_later_report_behind_a_held_commit_that_fails_is_left_for_redelivery(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    rig.manager.propagate_store_errors = True  # as `mtrr serve`: a store error leaves it unacknowledged
    first = rig.fleet.report("NTNU", "COMPLETED")
    batch = take_the_history_down(rig, monkeypatch, StoreUnavailable)
    rig.bus.puback()
    assert rig.bus.events == ["publish auv-2", f"abandon {first}"]
    with pytest.raises(StoreUnavailable) as caught:
        rig.fleet.report("NTNU", "RUNNING")
    assert not isinstance(caught.value, HistoryRefused)  # a temporary error: never "refused for good"
    assert "earlier report" in str(caught.value)
    second = next(m for m in rig.bus.status if m != first)
    assert second not in rig.bus.acked and rig.manager.book.held
    monkeypatch.setattr(rig.history, "batch", batch)
    rig.mono += 1.0
    rig.manager.tick()
    assert not rig.manager.book.held
    rig.bus.redeliver()  # the broker, after a reconnection: both again, in order
    assert {first, second} <= rig.bus.acked
    assert rig.reports() == [first, second]
    assert rig.state("auv-2") is TaskState.RUNNING and rig.dispatched().count("auv-2") == 1
    assert not [n for n in rig.history.notifications("relay") if n.kind == "report_not_stored"]


def test_the_tick_leaves_a_fresh_hand_over_to_its_puback(rig: Rig) -> None:
    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    rig.manager.tick()
    assert rig.manager.book.held and msg_id not in rig.reports()  # the PUBACK commits it, with its dispatch
    rig.mono += 0.5
    rig.manager.tick()
    assert rig.manager.book.held
    rig.bus.puback()
    assert not rig.manager.book.held and msg_id in rig.bus.acked
    assert rig.dispatched().count("auv-2") == 1


def test_the_tick_commits_a_held_report_whose_puback_is_late(rig: Rig) -> None:
    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    rig.mono += 1.0
    rig.manager.tick()
    assert not rig.manager.book.held and msg_id in rig.reports() and msg_id in rig.bus.acked
    assert rig.dispatched().count("auv-2") == 0
    rig.bus.puback()  # the dispatch is recorded on its own
    assert rig.dispatched().count("auv-2") == 1 and rig.state("auv-2") is TaskState.DISPATCHED


def test_the_tick_does_not_wait_for_a_commit_under_way(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    rig.fleet.report("NTNU", "COMPLETED")
    held = hold_the_puback_commit(rig, monkeypatch, in_the_batch=False)
    try:
        assert held.entered.wait(10)
        rig.mono += 5.0
        ticker = threading.Thread(target=rig.manager.tick)
        ticker.start()
        ticker.join(5)
        assert not ticker.is_alive()  # returned at once: the commit under way is not waited for
    finally:
        held.release.set()
        held.broker.join(10)
    assert not rig.manager.book.held


def test_a_held_commit_that_keeps_failing_is_logged_once_in_a_while(
    rig: Rig, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    rig.fleet.report("NTNU", "COMPLETED")
    take_the_history_down(rig, monkeypatch, StoreError)
    with caplog.at_level(logging.ERROR, logger="mtrr_kg.manager"):
        rig.bus.puback()
        for _ in range(20):  # 20 s of an outage, one try a second
            rig.mono += 1.0
            rig.manager.tick()
    lines = [r for r in caplog.records if "not committed" in r.getMessage()]
    assert len(lines) == 1
    assert rig.manager.book.held


def test_a_lost_vehicle_s_plan_ends_after_its_held_report_is_committed(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Review M4: the commit that came with the PUBACK claimed the report (auv-2 DISPATCHED) and
    runs outside the lock; ending the plan meanwhile must not be overwritten by it."""
    from mtrr_kg.mission import proposals

    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    held = hold_the_puback_commit(rig, monkeypatch, in_the_batch=False)  # claimed, not yet written
    assert held.entered.wait(10)

    def end(m: Any) -> None:
        rt = m.book.missions["relay"]
        proposals.end_lost(m.book, m.ports, rt, rt.by_codename("NTNU"), "lost contact")

    ender = threading.Thread(target=lambda: rig.manager.inspect(end))
    ender.start()
    ender.join(0.3)
    assert ender.is_alive()  # it waits for the commit under way
    held.release.set()
    held.broker.join(10)
    ender.join(10)
    assert msg_id in rig.reports() and msg_id in rig.bus.acked
    assert rig.state("auv-1") is TaskState.COMPLETED
    assert rig.state("auv-2") is TaskState.FAILED  # the plan's end is the last word
    log = [c for c in rig.history.task_state_log("relay") if (c.action_iri or "").endswith("/auv-2")]
    assert log[-1].state == TaskState.FAILED.value


def test_a_hand_over_tells_the_graph_writer_once_through_the_journal(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Review L5: the history's journal listener tells the writer after the commit; the hand-over
    adding a notify() of its own counted one entry more per hand-over."""
    writer = rig.manager.ports.writer
    direct: list[object] = []
    # The history keeps the writer's own bound method as its listener: this sees only direct calls.
    monkeypatch.setattr(writer, "notify", lambda count=None: direct.append(count))
    rig.fleet.report("NTNU", "COMPLETED")
    rig.bus.puback()
    assert not rig.manager.book.held
    assert direct == []


def test_start_timings_whose_commit_failed_are_recorded_on_their_own(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Review L4: the commit that carries the first dispatches and the start's timings fails; the
    log names both, and the timings are written again on their own (they were lost silently)."""
    from mtrr_kg.testing import ManagerRig
    from tests.handover_kit import FLEET

    timing = HistoryBatch.record_timing
    failed: list[bool] = []

    def once(self: HistoryBatch, *args: Any) -> None:
        if not failed:
            failed.append(True)
            raise StoreUnavailable("history unreachable for a moment")
        timing(self, *args)

    monkeypatch.setattr(HistoryBatch, "record_timing", once)
    with ManagerRig.open(tmp_path, fleet=FLEET) as mr, caplog.at_level(logging.ERROR, "mtrr_kg.manager"):
        assert mr.manager.start_mission(RELAY).accepted
        assert failed
        assert {t.sub for t in mr.history.timings("relay")} >= {"publish_first", "store_plan", "validate"}
    lines = [r.getMessage() for r in caplog.records if "not recorded" in r.getMessage()]
    assert len(lines) == 1 and "dispatch of" in lines[0] and "the start's timings" in lines[0]


def test_a_copy_of_a_report_stored_as_refused_does_not_hand_over_later(rig: Rig) -> None:
    """Review L1: a COMPLETED of auv-2 sent before the vehicle had it is stored as refused; the
    broker delivers the same message again once auv-2 is current: still a duplicate."""
    from mtrr_kg import protocol

    vv = rig.manager.book.missions["relay"].by_codename("NTNU")
    assert vv is not None
    auv2 = next(t.task for t in vv.tasks if t.task.endswith("/auv-2"))
    copy = rig.fleet.report("NTNU", "COMPLETED", task=auv2)  # never dispatched: refused, stored so
    rig.fleet.report("NTNU", "COMPLETED", task=rig.fleet["NTNU"].tasks[0]["task"])
    rig.bus.puback()
    assert rig.sent("NTNU") == ["auv-1", "auv-2"] and rig.state("auv-2") is TaskState.DISPATCHED
    rig.bus.publish(protocol.status_topic("NTNU"), rig.bus.status[copy])  # delivered again
    rig.bus.pump()
    rig.bus.puback()
    assert rig.sent("NTNU") == ["auv-1", "auv-2"]  # the plan did not move on a duplicate
    assert rig.state("auv-2") is TaskState.DISPATCHED and not rig.manager.book.held
    assert [s.accepted for s in rig.history.status_reports("relay") if s.report.msg_id == copy] == [False]
