"""The SPARQL endpoint's admission control (mtrr_kg/web/admission.py), stepped by hand: a fake clock
and a busy signal the test sets, no threads, no sockets."""

from __future__ import annotations

import math
from collections.abc import Callable
from types import SimpleNamespace

import pytest

from mtrr_kg.web.admission import (
    INTAKE_BUSY,
    MAX_OWED,
    QUERIES_RUNNING,
    QUEUE_FULL,
    SHUTTING_DOWN,
    Admission,
    AdmissionGate,
    HeldBack,
    IntakeSignal,
    _Waiter,
    writer_busy,
)


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Signal:
    def __init__(self) -> None:
        self.busy = False

    def __call__(self) -> bool:
        return self.busy


def gate(policy: Admission | None = None, max_running: int = 4) -> tuple[AdmissionGate, Clock, Signal]:
    clock, signal = Clock(), Signal()
    return (
        AdmissionGate(
            max_running, policy or Admission(busy_running=1, busy_cpu=0.1, hold=1.0), signal, clock
        ),
        clock,
        signal,
    )


def test_an_idle_intake_admits_up_to_max_running_uncharged() -> None:
    g, clock, _ = gate()
    assert [g.try_enter(clock.now) for _ in range(5)] == [False, False, False, False, None]
    g.leave(False, 5.0, clock.now)  # an idle evaluation is never charged, however long
    assert g.try_enter(clock.now) is False
    assert g.stats()["admitted_while_busy"] == 0


def test_a_busy_intake_admits_busy_running_at_once_and_charges_them() -> None:
    g, clock, signal = gate()
    signal.busy = True
    assert g.try_enter(clock.now) is True
    assert g.try_enter(clock.now) is None  # busy_running = 1
    g.leave(True, 0.02, clock.now)
    assert g.try_enter(clock.now) is True  # 0.1 - 0.02 of credit left
    stats = g.stats()
    assert stats["admitted_while_busy"] == 2 and stats["intake_busy"] is True
    assert stats["cpu_seconds_while_busy"] == pytest.approx(0.02)
    assert stats["cpu_seconds_while_idle"] == 0.0


def test_the_cpu_of_evaluations_admitted_while_idle_is_counted_apart() -> None:
    g, clock, signal = gate()
    assert g.try_enter(clock.now) is False
    g.leave(False, 0.3, clock.now)
    signal.busy = True
    assert g.try_enter(clock.now) is True
    g.leave(True, 0.01, clock.now)
    stats = g.stats()
    assert stats["cpu_seconds_while_idle"] == pytest.approx(0.3)
    assert stats["cpu_seconds_while_busy"] == pytest.approx(0.01)


def test_the_cpu_budget_refills_at_busy_cpu_per_second() -> None:
    g, clock, signal = gate()
    signal.busy = True
    assert g.try_enter(clock.now) is True
    g.leave(True, 0.3, clock.now)  # overdrawn: 0.1 - 0.3 = -0.2 s of credit
    assert g.try_enter(clock.now) is None
    assert g.retry_after(clock.now) == 2  # 0.2 s owed at 0.1 s per second
    clock.now += 1.9
    assert g.try_enter(clock.now) is None  # still -0.01
    clock.now += 0.2
    assert g.try_enter(clock.now) is True


def test_the_intake_stays_busy_for_the_hold_after_the_signal_drops() -> None:
    g, clock, signal = gate()
    signal.busy = True
    assert g.busy(clock.now)
    signal.busy = False  # the writer between two batches
    clock.now += 0.9
    assert g.busy(clock.now)
    clock.now += 0.2
    assert not g.busy(clock.now)
    assert [g.try_enter(clock.now) for _ in range(4)] == [False] * 4  # idle again: full speed


def test_a_disabled_gate_never_holds_back() -> None:
    g, clock, signal = gate(Admission(enabled=False))
    signal.busy = True
    assert [g.try_enter(clock.now) for _ in range(4)] == [False] * 4
    assert g.stats()["intake_busy"] is False


def test_a_query_waiting_past_the_timeout_is_held_back_with_a_retry_after() -> None:
    g, clock, signal = gate()
    signal.busy = True
    assert g.try_enter(clock.now) is True  # the one busy slot, taken
    ticks: list[float] = []

    def advancing() -> float:  # each look at the clock: 0.4 s later (enter() never sleeps for real long)
        clock.now += 0.4
        ticks.append(clock.now)
        return clock.now

    g._clock = advancing  # the waiting loop reads time through the gate's clock
    with pytest.raises(HeldBack) as caught:
        g.enter(timeout=1.0)
    assert caught.value.retry_after >= 1 and caught.value.waited >= 1.0
    stats = g.stats()
    assert stats["held_back"] == 1 and stats["refused"] == 1 and stats["running"] == 1


def test_enter_admits_at_once_when_allowed_and_run_releases_the_slot() -> None:
    g, _clock, signal = gate()
    signal.busy = True
    assert g.run(1.0, lambda: "answer") == "answer"
    assert g.stats()["running"] == 0 and g.stats()["held_back"] == 0
    with pytest.raises(ValueError):
        g.run(1.0, lambda: int("x"))  # a failing evaluation frees its slot too
    assert g.stats()["running"] == 0


@pytest.mark.parametrize(
    ("pending", "busy"),
    [(0, False), (500, False), (999, False), (1_000, True), (5_000, True)],
)
def test_the_default_signal_is_two_full_batches_pending_in_the_graph_writer(pending: int, busy: bool) -> None:
    station = SimpleNamespace(writer=SimpleNamespace(pending=pending, batch_size=500))
    assert writer_busy(station)() is busy


def test_a_writer_that_fell_behind_counts_as_busy_until_it_is_under_half_a_batch() -> None:
    writer = SimpleNamespace(pending=0, batch_size=500)
    busy = writer_busy(SimpleNamespace(writer=writer))
    seen = []
    for pending in (300, 1_000, 900, 400, 250, 249, 400, 999):
        writer.pending = pending
        seen.append(busy())
    # behind at 1,000; still while it writes its last batches; caught up under 250; steady again
    assert seen == [False, True, True, True, True, False, False, False]


def test_a_station_without_a_writer_is_never_busy() -> None:
    assert writer_busy(SimpleNamespace())() is False
    assert writer_busy(SimpleNamespace(writer=None))() is False


@pytest.mark.parametrize(
    "policy",
    [{"busy_running": 0}, {"busy_cpu": 0.0}, {"hold": -1.0}],
)
def test_a_policy_out_of_range_is_refused(policy: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        Admission(**policy)  # type: ignore[arg-type]


def test_the_policy_comes_from_the_serve_options() -> None:
    from mtrr_kg.web.sparql import admission_of

    assert admission_of({}) == Admission()
    given = admission_of({"sparql_busy_queries": 2, "sparql_busy_cpu": 0.5, "sparql_admission": False})
    assert (given.busy_running, given.busy_cpu, given.enabled) == (2, 0.5, False)


def test_waiting_on_the_event_loop_admits_when_a_turn_frees_and_refuses_past_the_timeout() -> None:
    import asyncio

    g, clock, signal = gate()
    signal.busy = True
    assert g.try_enter(clock.now) is True  # the one busy slot, taken

    async def scenario() -> tuple[bool, HeldBack | None]:
        waiting = asyncio.ensure_future(g.enter_async(timeout=60.0))
        await asyncio.sleep(0)  # it looked once, and waits
        assert not waiting.done() and g.stats()["held_back"] == 1
        g.leave(True, 0.001, clock.now)  # the slot frees, credit remains
        admitted = await waiting
        clock.now += 0.01
        refused: HeldBack | None = None
        try:
            await g.enter_async(timeout=0.0)  # the slot is taken again: no wait allowed
        except HeldBack as exc:
            refused = exc
        return admitted, refused

    admitted, refused = asyncio.run(scenario())
    assert admitted is True and refused is not None
    assert g.stats()["refused"] == 1 and g.stats()["running"] == 1


class FakeHistory:
    def __init__(self) -> None:
        self.listeners: list[object] = []
        self.write_seconds = 0.0

    def add_journal_listener(self, fn: object) -> None:
        self.listeners.append(fn)

    def remove_journal_listener(self, fn: object) -> None:
        self.listeners.remove(fn)


def test_the_intake_signal_is_the_journal_rate_or_the_writers_backlog() -> None:
    clock = Clock()
    history = FakeHistory()
    writer = SimpleNamespace(pending=0, batch_size=500)
    signal = IntakeSignal(SimpleNamespace(writer=writer, history=history), busy_rate=1_500, clock=clock)
    assert history.listeners == [signal.journaled]
    for _ in range(10):  # a steady fleet: 1,000 entries in the last second
        signal.journaled(100)
        clock.now += 0.1
    assert signal.rate() == pytest.approx(1_000, rel=0.25) and signal() is False
    for _ in range(10):  # a flood: 2,000 per second
        signal.journaled(200)
        clock.now += 0.1
    assert signal() is True
    clock.now += 1.5  # nothing journaled for longer than the window
    assert signal.rate() == 0 and signal() is False
    writer.pending = 1_000  # the writer two batches behind
    assert signal() is True
    signal.close()
    assert history.listeners == []


def test_the_intake_counts_as_busy_when_the_history_writes_most_of_the_time_at_any_rate() -> None:
    """The regression: analysts slowed a flat-out intake under --sparql-busy-rate, so the rate said
    idle and they were admitted at full speed (14.3 s of their CPU in three bursts, half the ingest).
    The history's duty cycle says busy at any rate."""
    clock = Clock()
    history = FakeHistory()
    signal = IntakeSignal(SimpleNamespace(writer=None, history=history), busy_rate=1_500, clock=clock)

    def commits(count: int, every: float, writing: float, n: int) -> None:
        for _ in range(n):
            clock.now += every
            history.write_seconds += writing
            signal.journaled(count)

    commits(100, 0.1, 0.01, 10)  # a steady fleet: 1,000/s, 10 % of the time writing
    assert signal.duty() == pytest.approx(0.1, abs=0.03) and signal() is False
    commits(300, 0.3, 0.24, 4)  # slowed: 1,000/s only, but writing 80 % of the time
    assert signal.rate() < 1_500
    assert signal.duty() >= 0.5 and signal() is True
    clock.now += 1.0  # nothing committed for longer than the window
    assert signal.duty() == 0.0 and signal() is False
    for _ in range(10):  # a quiet spell: writes that journal nothing (watermarks), 2.5 % of the time
        clock.now += 1.0
        history.write_seconds += 0.025
    commits(10, 0.1, 0.0, 1)
    assert signal.duty() < 0.05  # the spell's 0.25 s is not one lump in the last window


def test_a_station_whose_history_has_no_write_counter_is_judged_by_rate_and_backlog() -> None:
    clock = Clock()
    history = FakeHistory()
    del history.write_seconds
    signal = IntakeSignal(SimpleNamespace(writer=None, history=history), busy_rate=1_500, clock=clock)
    signal.journaled(100)
    assert signal.duty() == 0.0 and signal() is False


# --- one expensive query, the queue, the reasons, the stop (review M1, M2, M3 and the unverified items)


class Wakes:
    """Records which waiter was woken, in order."""

    def __init__(self) -> None:
        self.order: list[str] = []

    def of(self, name: str) -> Callable[[], None]:
        return lambda: self.order.append(name)


def test_one_expensive_query_overdraws_the_budget_by_at_most_max_owed() -> None:
    g, clock, signal = gate()  # busy_cpu 0.1 s per second
    signal.busy = True
    assert g.try_enter(clock.now) is True
    g.leave(True, 3.0, clock.now)  # 30 s of refill owed, uncapped
    assert g.retry_after(clock.now) == math.ceil(MAX_OWED)
    clock.now += MAX_OWED - 0.5
    assert g.try_enter(clock.now) is None  # still overdrawn
    clock.now += 0.5
    assert g.try_enter(clock.now) is True  # busy admission resumes after MAX_OWED s, not 30 s
    assert g.stats()["cpu_seconds_while_busy"] == 3.0  # the whole CPU time is still counted


def test_waiting_queries_are_admitted_first_come_first_served() -> None:
    g, clock, signal = gate(max_running=1)
    signal.busy = True
    assert g.try_enter(clock.now) is True
    wakes = Wakes()
    waiters = [g.join(clock.now, wakes.of(name)) for name in "abc"]
    assert all(isinstance(w, _Waiter) for w in waiters)
    a, b, c = (w for w in waiters if isinstance(w, _Waiter))
    g.leave(True, 0.001, clock.now)
    assert (a.charged, b.charged, c.charged) == (True, None, None)
    assert wakes.order == ["a", "b"]  # the admitted one, and the new head (it sets its timer)
    g.leave(True, 0.001, clock.now)
    assert (b.charged, c.charged) == (True, None)
    assert g.stats()["waiting"] == 1 and g.stats()["held_back"] == 3


def test_a_newcomer_never_overtakes_a_waiting_query() -> None:
    g, clock, signal = gate()
    signal.busy = True
    assert g.try_enter(clock.now) is True
    waiter = g.join(clock.now, lambda: None)
    assert isinstance(waiter, _Waiter)
    signal.busy = False
    clock.now += 2.0  # idle, past the hold: a turn is free, but the head has not looked yet
    assert g.try_enter(clock.now) is None
    assert isinstance(g.join(clock.now, lambda: None), _Waiter)  # joins behind it
    charged, _ = g.look(waiter, clock.now, clock.now - 2.0, clock.now + 60.0)
    assert charged is False  # the head's look admits it (idle: uncharged)


def test_only_the_head_looks_again_on_its_own_and_only_when_the_intake_may_let_it_in() -> None:
    g, clock, signal = gate(max_running=2)  # hold 1.0 s
    signal.busy = True
    assert g.try_enter(clock.now) is True  # the one busy slot
    head, second = (g.join(clock.now, lambda: None) for _ in range(2))
    assert isinstance(head, _Waiter) and isinstance(second, _Waiter)
    end = clock.now + 30.0
    assert g.look(second, clock.now, clock.now, end) == (None, 30.0)  # sleeps until woken or its timeout
    assert g.look(head, clock.now, clock.now, end) == (None, 1.0)  # the hold may run out
    g.running = 2  # every slot taken: only a leave() can let it in
    assert g.look(head, clock.now, clock.now, end) == (None, 30.0)


def test_the_async_waiters_are_woken_in_order_from_a_worker_thread() -> None:
    import asyncio
    import threading

    g, clock, signal = gate(max_running=1)
    signal.busy = True
    assert g.try_enter(clock.now) is True

    async def scenario() -> tuple[bool, bool, bool]:
        first = asyncio.ensure_future(g.enter_async(timeout=60.0))
        await asyncio.sleep(0)
        second = asyncio.ensure_future(g.enter_async(timeout=60.0))
        await asyncio.sleep(0)
        assert g.stats()["waiting"] == 2
        worker = threading.Thread(target=g.leave, args=(True, 0.001, clock.now))
        worker.start()
        worker.join()
        admitted = await asyncio.wait_for(first, 10)  # a guard against a hang, not a timing
        await asyncio.sleep(0)
        return admitted, second.done(), g.stats()["waiting"] == 1

    assert asyncio.run(scenario()) == (True, False, True)


def test_beyond_max_waiting_a_query_is_refused_at_once() -> None:
    g, clock, signal = gate(Admission(busy_running=1, busy_cpu=0.1, hold=1.0, max_waiting=2))
    signal.busy = True
    assert g.try_enter(clock.now) is True
    for _ in range(2):
        assert isinstance(g.join(clock.now, lambda: None), _Waiter)
    with pytest.raises(HeldBack) as caught:
        g.join(clock.now, lambda: None)
    assert caught.value.reason == QUEUE_FULL and caught.value.blocker == INTAKE_BUSY
    assert caught.value.waited == 0.0
    stats = g.stats()
    assert stats["refused_queue_full"] == 1 and stats["refused"] == 1 and stats["waiting"] == 2


def test_a_query_held_by_running_queries_is_not_blamed_on_the_intake() -> None:
    g, clock, _signal = gate(max_running=2)  # the intake stays idle
    assert g.try_enter(clock.now) is False
    g.leave(False, 0.0, clock.now, took=3.0)  # evaluations take about 3 s
    assert [g.try_enter(clock.now) for _ in range(2)] == [False, False]
    waiter = g.join(clock.now, lambda: None)
    assert isinstance(waiter, _Waiter)
    with pytest.raises(HeldBack) as caught:
        g.look(waiter, clock.now + 30.0, clock.now, clock.now + 30.0)
    assert caught.value.reason == QUERIES_RUNNING
    assert caught.value.retry_after == 2  # nobody else waits: one round of 2 slots, 3 s each, ceil(3 / 2)
    stats = g.stats()
    assert stats["refused_queries_running"] == 1 and stats["refused_intake_busy"] == 0
    assert stats["waiting"] == 0


def test_the_503_says_why_the_query_got_no_turn() -> None:
    from mtrr_kg.web.sparql import held_back_error

    busy = held_back_error(HeldBack(30.0, 3, INTAKE_BUSY))
    assert busy.status == 503 and busy.retry_after == 3
    assert "intake is busy" in busy.message and "waited 30 s" in busy.message
    assert busy.hint is not None and "--sparql-busy-cpu" in busy.hint
    running = held_back_error(HeldBack(30.0, 7, QUERIES_RUNNING))
    assert "intake" not in running.message and "taken by running queries" in running.message
    assert running.retry_after == 7
    full = held_back_error(HeldBack(0.0, 1, QUEUE_FULL, QUERIES_RUNNING))
    assert "too many queries are waiting" in full.message and "intake" not in full.message
    stopping = held_back_error(HeldBack(1.0, 5, SHUTTING_DOWN))
    assert "stopping" in stopping.message and stopping.retry_after == 5


def test_closing_the_gate_releases_the_waiting_queries_at_once() -> None:
    import asyncio
    import threading

    g, clock, signal = gate()
    signal.busy = True
    assert g.try_enter(clock.now) is True

    async def scenario() -> list[object]:
        waiting = [asyncio.ensure_future(g.enter_async(timeout=600.0)) for _ in range(3)]
        await asyncio.sleep(0)
        assert g.stats()["waiting"] == 3
        closer = threading.Thread(target=g.close)  # WebServer.stop's thread
        closer.start()
        closer.join()
        done = await asyncio.wait_for(asyncio.gather(*waiting, return_exceptions=True), 10)
        return list(done)

    released = asyncio.run(scenario())
    assert all(isinstance(r, HeldBack) and r.reason == SHUTTING_DOWN for r in released)
    with pytest.raises(HeldBack) as caught:
        g.join(clock.now, lambda: None)  # and nobody joins after
    assert caught.value.reason == SHUTTING_DOWN
    assert g.stats()["refused_shutting_down"] == 4 and g.stats()["waiting"] == 0


def test_a_cancelled_waiter_leaves_the_queue_and_an_admitted_one_frees_its_turn() -> None:
    g, clock, signal = gate(max_running=1)
    signal.busy = True
    assert g.try_enter(clock.now) is True
    first, second = (g.join(clock.now, lambda: None) for _ in range(2))
    assert isinstance(first, _Waiter) and isinstance(second, _Waiter)
    g.abandon(second, clock.now)
    assert g.stats()["waiting"] == 1
    g.leave(True, 0.001, clock.now)
    assert first.charged is True and g.stats()["running"] == 1
    g.abandon(first, clock.now)  # admitted, then its client went away before it ran
    assert g.stats()["running"] == 0


def test_a_submit_after_the_workers_shut_down_frees_the_turn() -> None:
    import asyncio

    from mtrr_kg.web.sparql import _in_worker
    from mtrr_kg.web.sparql_protocol import EndpointLimits, ProtocolError
    from mtrr_kg.web.workers import QueryWorkers

    g, _clock, _signal = gate()
    workers = QueryWorkers(1, "test-shut")
    workers.shutdown(wait=False)
    with pytest.raises(ProtocolError) as caught:
        asyncio.run(_in_worker(workers, EndpointLimits(timeout=1.0), lambda: "answer", g))
    assert caught.value.status == 503 and "stopping" in caught.value.message
    assert g.stats()["running"] == 0 and g.stats()["admitted"] == 1


def test_reading_the_stats_does_not_extend_the_busy_hold() -> None:
    g, clock, signal = gate()  # hold 1.0 s
    signal.busy = True
    assert g.try_enter(clock.now) is True  # busy until 101.0
    clock.now += 0.9
    assert g.stats()["intake_busy"] is True
    signal.busy = False
    clock.now += 0.5
    assert g.busy(clock.now) is False  # the hold ran from the last decision, not from the stats read
