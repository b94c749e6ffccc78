"""The SPARQL endpoint's admission control (mtrr_kg/web/admission.py), stepped by hand: a fake clock
and a busy signal the test sets, no threads, no sockets."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from mtrr_kg.web.admission import Admission, AdmissionGate, HeldBack, IntakeSignal, writer_busy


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
