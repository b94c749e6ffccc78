"""A crash at every point of the hand-over (issue 20, item 4; mtrr_kg/mission/handover.py).

A COMPLETED is decided, the next task is published at once, and the report is committed with that
task's dispatch record when the transport hands the task over (MQTT: the broker's PUBACK); the
report's own acknowledgement waits for that commit. Here the transport is an in-process bus that
behaves as MQTT does at the two places that matter: it holds each task's ``on_sent`` until the test
lets the "broker" acknowledge it, and it gives each task status report an acknowledgement token.
A crash is the manager dropped on the floor (nothing more of it runs: no callback, no close, no
acknowledgement) and a new one restored on the same stores; the broker then delivers again every
report that was not acknowledged. The bus and the rig are in tests/handover_kit.py.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mtrr_kg.model import TaskState
from tests.handover_kit import FLEET, RELAY, Rig, hold_the_puback_commit, started_relay, take_the_history_down


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = started_relay(tmp_path)
    assert r.sent("NTNU") == ["auv-1"]
    yield r
    r.close()


def test_the_next_task_goes_out_before_the_commit_and_the_report_is_acknowledged_after_it(
    rig: Rig,
) -> None:
    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    assert rig.sent("NTNU") == ["auv-1", "auv-2"]  # published on the decision
    assert msg_id not in rig.reports() and rig.dispatched().count("auv-2") == 0
    assert rig.bus.events == ["publish auv-2"]  # not acknowledged: nothing durable yet
    rig.bus.puback()
    # One commit holds the report, the completed task's state and the dispatch; then the PUBACK.
    assert msg_id in rig.reports() and rig.dispatched().count("auv-2") == 1
    assert rig.state("auv-1") is TaskState.COMPLETED and rig.state("auv-2") is TaskState.DISPATCHED
    assert rig.bus.events == ["publish auv-2", f"ack {msg_id}"]


def test_a_crash_before_the_commit_sends_the_same_next_task_again_after_the_restart(rig: Rig) -> None:
    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    first = rig.fleet["NTNU"].tasks[-1]
    rig.restart()  # the task went out; the broker's PUBACK, the commit and the report's ack did not
    assert rig.sent("NTNU") == ["auv-1", "auv-2", "auv-2"]
    assert rig.fleet["NTNU"].tasks[-1] == first  # the same mission, task and seq: the vehicle ignores it
    rig.bus.puback()
    assert rig.reports().count(msg_id) == 1 and rig.dispatched().count("auv-2") == 1
    assert msg_id in rig.bus.acked
    # The mission goes on from there, each task once more at most.
    rig.fleet.report("NTNU", "COMPLETED")
    rig.bus.puback()
    assert rig.sent("NTNU")[-1] == "auv-3"


def test_a_crash_before_the_task_went_out_sends_it_after_the_restart(rig: Rig) -> None:
    real = rig.bus.publish

    def dies(topic: str, payload: Any, qos: int = 1, on_sent: Any = None) -> None:
        if topic.endswith("/tasks"):
            raise KeyboardInterrupt  # kill -9 on the way to the broker (not caught by the manager)
        real(topic, payload, qos, on_sent)

    rig.bus.publish = dies  # type: ignore[method-assign]
    with pytest.raises(KeyboardInterrupt):
        rig.fleet.report("NTNU", "COMPLETED")
    rig.bus.publish = real  # type: ignore[method-assign]
    assert rig.sent("NTNU") == ["auv-1"] and rig.reports() == []
    rig.restart()
    rig.bus.puback()
    assert rig.sent("NTNU") == ["auv-1", "auv-2"]
    assert len(rig.reports()) == 1 and rig.dispatched().count("auv-2") == 1


def test_a_crash_after_the_commit_sends_nothing_again(rig: Rig) -> None:
    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    rig.bus.alive = False  # committed, but the manager dies before its PUBACK leaves
    rig.bus.puback()
    assert msg_id in rig.reports() and msg_id not in rig.bus.acked
    rig.restart()  # the report comes again: a duplicate, acknowledged; the task is not sent again
    assert rig.sent("NTNU") == ["auv-1", "auv-2"]
    assert rig.reports().count(msg_id) == 1 and rig.dispatched().count("auv-2") == 1
    assert msg_id in rig.bus.acked


def test_a_repeat_of_a_held_report_is_acknowledged_only_with_it(rig: Rig) -> None:
    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    rig.fleet.report("NTNU", "COMPLETED", task=rig.fleet["NTNU"].tasks[0]["task"], msg_id=msg_id)
    assert rig.bus.events == ["publish auv-2"]  # the repeat is a duplicate, its ack waits too
    rig.bus.puback()
    assert rig.bus.events == ["publish auv-2", f"ack {msg_id}", f"ack {msg_id}"]
    assert rig.reports().count(msg_id) == 1
    assert [s.accepted for s in rig.history.status_reports("relay")] == [True]


def test_a_running_report_before_the_puback_keeps_its_state(rig: Rig) -> None:
    rig.fleet.report("NTNU", "COMPLETED")
    rig.fleet.report("NTNU", "RUNNING")  # of auv-2, which the vehicle already has
    rig.bus.puback()
    assert rig.state("auv-2") is TaskState.RUNNING  # not overwritten by the later dispatch record
    assert rig.dispatched().count("auv-2") == 1
    order = [s.report.status.value for s in rig.history.status_reports("relay")]
    assert order == ["COMPLETED", "RUNNING"]  # the held report was committed first


def test_a_failed_commit_keeps_the_report_held_and_the_tick_retries_it(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    batch = take_the_history_down(rig, monkeypatch)
    rig.bus.puback()
    # Still held, but its acknowledgement is abandoned: it must not hold back every later PUBACK.
    assert msg_id not in rig.bus.acked and rig.manager.book.held
    assert rig.bus.events == ["publish auv-2", f"abandon {msg_id}"]
    rig.mono += 1.0
    rig.manager.tick()  # still down: logged, still held
    assert rig.manager.book.held
    monkeypatch.setattr(rig.history, "batch", batch)
    rig.manager.tick()  # failed a moment ago: not due yet
    assert rig.manager.book.held
    rig.mono += 1.0
    rig.manager.tick()
    assert not rig.manager.book.held and msg_id not in rig.bus.acked
    assert rig.reports() == [msg_id] and rig.dispatched().count("auv-2") == 1
    rig.bus.redeliver()  # after a reconnection: a duplicate now, acknowledged
    assert msg_id in rig.bus.acked and rig.reports() == [msg_id]
    assert rig.sent("NTNU") == ["auv-1", "auv-2"]


def test_an_operator_command_commits_what_is_held_first(rig: Rig) -> None:
    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    rig.manager.abort("relay", "NTNU")
    assert msg_id in rig.reports() and msg_id in rig.bus.acked
    rig.bus.puback()  # the dispatch record comes later; the abort's state stays
    assert rig.dispatched().count("auv-2") == 1
    assert rig.state("auv-2") is TaskState.ABORTED


# --- a start's first dispatches (issue 20 item 4: the 62-action start's commits) --------------------


def test_a_start_records_its_first_dispatches_and_its_timings_in_one_commit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mtrr_kg.store.history import HistoryBatch
    from mtrr_kg.testing import ManagerRig

    writes: list[tuple[int, str]] = []
    record, timing = HistoryBatch.record_dispatch, HistoryBatch.record_timing

    def spy_record(self: HistoryBatch, *args: Any) -> None:
        writes.append((id(self), "dispatch"))
        record(self, *args)

    def spy_timing(self: HistoryBatch, *args: Any) -> None:
        writes.append((id(self), "timing"))
        timing(self, *args)

    monkeypatch.setattr(HistoryBatch, "record_dispatch", spy_record)
    monkeypatch.setattr(HistoryBatch, "record_timing", spy_timing)
    with ManagerRig.open(tmp_path, fleet=FLEET) as rig:
        result = rig.manager.start_mission(RELAY)
        assert result.accepted
        sent = [c for c, t in result.first_tasks.items() if t]
        assert len(sent) >= 2
        assert [k for _, k in writes].count("dispatch") == len(sent)
        assert len({batch for batch, _ in writes}) == 1  # one transaction for all of them
        assert {t.sub for t in rig.history.timings("relay")} >= {"publish_first", "store_plan", "validate"}
        assert len(rig.history.dispatches("relay")) == len(sent)


def test_the_commit_after_the_puback_runs_outside_the_lock_and_a_later_report_waits_for_it(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    import threading

    msg_id = rig.fleet.report("NTNU", "COMPLETED")
    held = hold_the_puback_commit(rig, monkeypatch, in_the_batch=True)  # an fsync that takes its time
    assert held.entered.wait(10)
    # The manager's lock is free meanwhile: another activity goes on.
    assert rig.manager.inspect(lambda m: len(m.book.held)) == 1
    waiter = threading.Thread(target=lambda: rig.fleet.report("NTNU", "RUNNING"), name="vehicle")
    waiter.start()
    waiter.join(0.3)
    assert waiter.is_alive()  # the vehicle's next report waits for the commit under way
    held.release.set()
    held.broker.join(10)
    waiter.join(10)
    assert [s.report.msg_id for s in rig.history.status_reports("relay")] == [msg_id, rig.reports()[1]]
    assert rig.state("auv-2") is TaskState.RUNNING and msg_id in rig.bus.acked


def test_a_report_of_the_next_task_completes_a_hand_over_the_broker_forgot(rig: Rig) -> None:
    """Review M6: the manager died before the hand-over's commit and the broker lost its session
    (down longer than the session expiry, or restarted without persistence): the COMPLETED is never
    delivered again. The vehicle's report of the task it has then shows the completion."""
    first = rig.fleet.report("NTNU", "COMPLETED")
    assert rig.sent("NTNU") == ["auv-1", "auv-2"]
    rig.bus.crash()
    rig.manager.detach()
    rig.bus.acked.add(first)  # the broker forgot it: nothing is delivered again
    rig.manager = rig._manager()
    rig.manager.restore()
    rig.bus.alive = True
    rig.bus.pump()
    assert rig.state("auv-1") is TaskState.DISPATCHED and first not in rig.reports()
    running = rig.fleet.report("NTNU", "RUNNING")  # of auv-2, which the vehicle has
    assert rig.state("auv-1") is TaskState.COMPLETED and rig.state("auv-2") is TaskState.RUNNING
    assert rig.dispatched().count("auv-2") == 1 and running in rig.reports()
    rig.fleet.report("NTNU", "COMPLETED")
    rig.bus.puback()
    assert rig.sent("NTNU")[-1] == "auv-3" and rig.state("auv-2") is TaskState.COMPLETED


@pytest.mark.parametrize("restored", [False, True])
def test_a_report_of_a_task_not_sent_is_still_refused(rig: Rig, restored: bool) -> None:
    """No evidence: the next task without a restore (a vehicle reporting early), or a task two ahead."""
    if restored:
        rig.restart()
    vv = rig.manager.book.missions["relay"].by_codename("NTNU")
    assert vv is not None and len(vv.tasks) >= 3
    ahead = vv.tasks[2 if restored else 1].task
    msg_id = rig.fleet.report("NTNU", "RUNNING", task=ahead)
    assert [s.accepted for s in rig.history.status_reports("relay") if s.report.msg_id == msg_id] == [False]
    assert rig.state("auv-1") is TaskState.DISPATCHED
