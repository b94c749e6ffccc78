"""Admission control of the SPARQL endpoint: the intake comes first.

Analysts' queries share the station's cores (and its one GIL) with the intake: the history commits and
the graph writer, which must keep up with the vehicles. Measured (docs/performance.md, "Issue 16"):
ten analysts querying in a loop halved the writer's flat-out rate, although the workers run niced
and the engine evaluates with the GIL released. So while the intake is **busy** the endpoint admits
fewer evaluations, and spends at most a budget of CPU time per second on them; while it is **idle**
they run at full speed (``max_running`` at once, no budget).

Busy is read from signals the station already has (:class:`mtrr_kg.web.intake_signal.IntakeSignal`):
the history's journal rate, the history's duty cycle (the share of the time
it spends in write transactions) and the graph writer's backlog. The writer's backlog dips between
two of its batches, so the intake stays busy for ``hold`` seconds after it was last seen busy
(otherwise one dip would let every waiting query in at once).

While busy, a query is admitted when fewer than ``busy_running`` evaluate and the CPU budget is not
overdrawn: the budget refills at ``busy_cpu`` seconds per second (up to one second's worth) and each
evaluation admitted while busy is charged, when it ends, the CPU time of its worker thread (the
engine's work, the binding of parameters, the serialization). One evaluation can cost far more than
the budget (a 3 s query against 0.02 s per second), so the charge overdraws the budget by at most
``MAX_OWED`` seconds of refill: after any one query, busy admission resumes within ``MAX_OWED``
seconds instead of minutes. The price, chosen over shortening a busy-admitted query's deadline
(which would refuse every expensive query while busy, however long it had waited): while busy, the
analysts may use more than ``busy_cpu`` on average, at most one expensive evaluation per
``MAX_OWED`` seconds per busy slot, in niced workers.

Waiting queries are served first come, first served (:class:`AdmissionGate`); at most
``max_waiting`` wait at once, and one more is refused at once. A query waits for its turn up to the
endpoint's timeout; past it the request is refused (503 with ``Retry-After``). The refusal says why
(:class:`HeldBack`'s ``reason``): the intake is busy, or the intake is idle and all ``max_running``
slots are taken by running queries, or the queue is full, or the endpoint is stopping (waiting
queries are then released at once). Counts are in :meth:`AdmissionGate.stats`
(``GET /sparql/stats``), the refusals by reason.

The gate is steppable without threads: :meth:`AdmissionGate.try_enter`, :meth:`AdmissionGate.join`,
:meth:`AdmissionGate.look` and :meth:`AdmissionGate.leave` take the time (``now``) as an argument,
the busy signal is any callable.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

from mtrr_kg.web.intake_signal import (
    BUSY_BATCHES,
    DEFAULT_BUSY_DUTY,
    DEFAULT_BUSY_RATE,
    IntakeSignal,
    writer_busy,
)

__all__ = [
    "BUSY_BATCHES",
    "DEFAULT_BUSY_CPU",
    "DEFAULT_BUSY_DUTY",
    "DEFAULT_BUSY_RATE",
    "DEFAULT_BUSY_RUNNING",
    "DEFAULT_HOLD",
    "DEFAULT_MAX_WAITING",
    "INTAKE_BUSY",
    "MAX_OWED",
    "QUERIES_RUNNING",
    "QUEUE_FULL",
    "SHUTTING_DOWN",
    "Admission",
    "AdmissionGate",
    "HeldBack",
    "IntakeSignal",
    "writer_busy",
]

T = TypeVar("T")

#: Evaluations at once while the intake is busy (``mtrr serve --sparql-busy-queries``).
DEFAULT_BUSY_RUNNING = 1
#: CPU seconds per second the analysts' evaluations may use while the intake is busy
#: (``mtrr serve --sparql-busy-cpu``).
DEFAULT_BUSY_CPU = 0.02
#: Seconds the intake stays busy after the signal was last seen busy.
DEFAULT_HOLD = 0.5
#: The CPU budget is never overdrawn by more than this many seconds of its refill (see the module
#: docstring: one expensive query holds the others back for at most this long).
MAX_OWED = 5.0
#: Queries that may wait for a turn at once (``Admission.max_waiting``); one more is refused at once.
DEFAULT_MAX_WAITING = 64
#: Shortest a waiting query at the head of the queue sleeps before it looks again (s): a floor, so that
#: a zero ``hold`` cannot make it spin.
MIN_LOOK = 0.05
#: Retry-After of a query released because the endpoint is stopping (s).
SHUTDOWN_RETRY = 5

#: Why a query got no turn (:attr:`HeldBack.reason`, the ``refused_*`` counts of ``GET /sparql/stats``).
INTAKE_BUSY = "intake_busy"
QUERIES_RUNNING = "queries_running"
QUEUE_FULL = "queue_full"
SHUTTING_DOWN = "shutting_down"
REASONS = (INTAKE_BUSY, QUERIES_RUNNING, QUEUE_FULL, SHUTTING_DOWN)


@dataclass(frozen=True)
class Admission:
    """The gate's policy: ``busy_running`` evaluations at once and ``busy_cpu`` CPU seconds per
    second while the intake is busy; at most ``max_waiting`` queries waiting for a turn;
    ``enabled=False`` admits as the idle intake always would."""

    busy_running: int = DEFAULT_BUSY_RUNNING
    busy_cpu: float = DEFAULT_BUSY_CPU
    hold: float = DEFAULT_HOLD
    enabled: bool = True
    max_waiting: int = DEFAULT_MAX_WAITING

    def __post_init__(self) -> None:
        if self.busy_running < 1:
            raise ValueError("busy_running must be at least 1")
        if self.busy_cpu <= 0:
            raise ValueError("busy_cpu must be more than 0")
        if self.hold < 0:
            raise ValueError("hold must not be negative")
        if self.max_waiting < 0:
            raise ValueError("max_waiting must not be negative")


class HeldBack(Exception):
    """A query got no turn: ``reason`` says why (:data:`INTAKE_BUSY`: the analysts' limits while the
    intake is busy; :data:`QUERIES_RUNNING`: the intake is idle and all ``max_running`` slots are
    taken by evaluations; :data:`QUEUE_FULL`: ``max_waiting`` queries already wait, refused at once;
    :data:`SHUTTING_DOWN`: the endpoint is stopping, released at once). ``waited`` is how long it
    waited; ``retry_after`` is a whole number of seconds worth waiting before asking again, computed
    from the reason (see :meth:`AdmissionGate.retry_after`); ``blocker`` is, for QUEUE_FULL, what
    the queue waits for (INTAKE_BUSY or QUERIES_RUNNING), else the reason itself."""

    def __init__(self, waited: float, retry_after: int, reason: str = INTAKE_BUSY, blocker: str = "") -> None:
        super().__init__(f"held back for {waited:.1f} s: {reason}")
        self.waited = waited
        self.retry_after = retry_after
        self.reason = reason
        self.blocker = blocker or reason


class _Waiter:
    """One query waiting in the gate's queue: ``wake`` tells it to look again (from any thread);
    ``charged`` is set when the gate admitted it (True: charged), ``closed`` when the gate closed."""

    __slots__ = ("charged", "closed", "wake")

    def __init__(self, wake: Callable[[], None]) -> None:
        self.wake = wake
        self.charged: bool | None = None
        self.closed = False


class AdmissionGate:
    """Admits evaluations by the policy (see the module docstring). Thread-safe.

    Waiting queries are served first come, first served: a query that finds others waiting joins the
    end of the queue, and :meth:`leave` admits from the head, in order, as many as the policy allows,
    then wakes them (an event-loop waiter through ``loop.call_soon_threadsafe``). Only the head ever
    looks again on its own, at the moment its turn could come without a :meth:`leave`: the hold
    running out (the signal may have dropped) or the CPU budget no longer overdrawn; the others
    sleep until woken or until their own timeout.

    Args:
        max_running: evaluations at once while the intake is idle (the endpoint's ``max_running``).
        policy: what is allowed while busy.
        busy: the intake's busy signal, read at each decision (must be cheap and never raise).
        clock: seconds, monotonic (a fake one in tests).
    """

    def __init__(
        self,
        max_running: int,
        policy: Admission,
        busy: Callable[[], bool],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.max_running = max_running
        self.policy = policy
        self._signal = busy
        self._clock = clock
        self._cv = threading.Condition()
        self.running = 0
        self._busy_until = -math.inf
        self._credit = policy.busy_cpu  # one second's worth
        self._refilled = clock()
        self._queue: deque[_Waiter] = deque()
        self._closed = False
        self._took = 0.0  # wall seconds of an evaluation, smoothed (Retry-After of QUERIES_RUNNING)
        self.admitted = 0
        self.admitted_busy = 0
        self.held = 0
        self.refused = 0
        self.refused_by = dict.fromkeys(REASONS, 0)
        self.busy_cpu_spent = 0.0
        self.idle_cpu_spent = 0.0

    # --- steppable core (the caller holds no lock; every public method takes it)
    def busy(self, now: float) -> bool:
        """Whether the intake counts as busy at ``now`` (the signal, held for ``policy.hold``)."""
        with self._cv:
            return self._busy(now)

    def _busy(self, now: float) -> bool:
        if not self.policy.enabled:
            return False
        if self._signal():
            self._busy_until = now + self.policy.hold
        return now < self._busy_until

    def _refill(self, now: float) -> None:
        cap = self.policy.busy_cpu
        self._credit = min(cap, self._credit + (now - self._refilled) * self.policy.busy_cpu)
        self._refilled = now

    def _admit(self, now: float) -> bool | None:
        """(lock held) As :meth:`try_enter`, regardless of the queue."""
        self._refill(now)
        if self.running >= self.max_running:
            return None
        if self._busy(now):
            if self.running >= self.policy.busy_running or self._credit < 0:
                return None
            self.running += 1
            self.admitted += 1
            self.admitted_busy += 1
            return True
        self.running += 1
        self.admitted += 1
        return False

    def try_enter(self, now: float) -> bool | None:
        """Admit one evaluation now if the policy allows and nobody waits (a newcomer never overtakes
        a waiting query): True (admitted while busy: charge it), False (admitted while idle), None
        (not now)."""
        with self._cv:
            if self._queue or self._closed:
                return None
            return self._admit(now)

    def _serve(self, now: float) -> list[_Waiter]:
        """(lock held) Admit waiters from the head while the policy allows; returns whom to wake: the
        admitted, and the new head (it sets its own timer)."""
        woken: list[_Waiter] = []
        while self._queue:
            charged = self._admit(now)
            if charged is None:
                break
            waiter = self._queue.popleft()
            waiter.charged = charged
            woken.append(waiter)
        if self._queue:
            woken.append(self._queue[0])
        return woken

    def leave(self, charged: bool, cpu: float, now: float, took: float | None = None) -> None:
        """An admitted evaluation ended after ``cpu`` CPU seconds (``took`` wall seconds, if known);
        ``charged``: as ``try_enter`` said. The charge overdraws the budget by at most ``MAX_OWED``
        seconds of refill. Admits the waiting queries now allowed, in order."""
        with self._cv:
            self.running -= 1
            if charged:
                self._refill(now)
                self._credit = max(self._credit - cpu, -MAX_OWED * self.policy.busy_cpu)
                self.busy_cpu_spent += cpu
            else:
                self.idle_cpu_spent += cpu
            if took is not None:
                self._took = took if self._took == 0.0 else 0.8 * self._took + 0.2 * took
            woken = self._serve(now)
        for waiter in woken:
            waiter.wake()

    def _blocker(self, now: float) -> str:
        """(lock held) Why a query gets no turn now: the intake's limits, or all slots taken."""
        if self._closed:
            return SHUTTING_DOWN
        busy = self.policy.enabled and now < self._busy_until
        return INTAKE_BUSY if busy else QUERIES_RUNNING

    def _retry_after(self, now: float, reason: str) -> int:
        """(lock held) See :meth:`retry_after`."""
        if reason == SHUTTING_DOWN:
            return SHUTDOWN_RETRY
        if reason == INTAKE_BUSY:
            self._refill(now)
            owed = max(0.0, -self._credit) / self.policy.busy_cpu
            return max(1, math.ceil(max(owed, self.policy.hold)))
        # all slots taken: the queries ahead (waiting and running) drain max_running at a time
        rounds = (len(self._queue) + 1) / self.max_running
        return max(1, math.ceil(rounds * self._took))

    def retry_after(self, now: float, reason: str = INTAKE_BUSY) -> int:
        """Whole seconds worth waiting (at least 1) before asking again after a refusal for
        ``reason``: for INTAKE_BUSY, until the budget is no longer overdrawn, at least the hold (so
        at most ``MAX_OWED``); for QUERIES_RUNNING, the queries ahead times an evaluation's smoothed
        wall time over ``max_running``; for SHUTTING_DOWN, ``SHUTDOWN_RETRY``."""
        with self._cv:
            return self._retry_after(now, reason)

    def _refuse(self, reason: str, waited: float, now: float) -> HeldBack:
        """(lock held) Count a refusal and build its HeldBack."""
        blocker = self._blocker(now) if reason == QUEUE_FULL else reason
        self.refused += 1
        self.refused_by[reason] += 1
        return HeldBack(waited, self._retry_after(now, blocker), reason, blocker)

    def join(self, now: float, wake: Callable[[], None]) -> bool | _Waiter:
        """Admit at once (True/False as :meth:`try_enter`), or queue a waiter woken by ``wake``.
        Raises HeldBack (QUEUE_FULL, SHUTTING_DOWN) when it may not even wait."""
        with self._cv:
            if self._closed:
                raise self._refuse(SHUTTING_DOWN, 0.0, now)
            if not self._queue:
                charged = self._admit(now)
                if charged is not None:
                    return charged
            if len(self._queue) >= self.policy.max_waiting:
                raise self._refuse(QUEUE_FULL, 0.0, now)
            waiter = _Waiter(wake)
            self._queue.append(waiter)
            self.held += 1
            return waiter

    def look(self, waiter: _Waiter, now: float, started: float, end: float) -> tuple[bool | None, float]:
        """One look of a waiting query: (True/False when admitted, or None and the seconds until it
        should look again unless woken). Raises HeldBack when the gate closed or ``end`` passed
        (then the waiter has left the queue)."""
        with self._cv:
            if waiter.charged is not None:
                return waiter.charged, 0.0
            woken = self._serve(now) if self._queue and self._queue[0] is waiter else []
            admitted: bool | None = waiter.charged
            failure: HeldBack | None = None
            if admitted is None and (waiter.closed or now >= end):
                if waiter in self._queue:
                    self._queue.remove(waiter)
                    woken = self._serve(now)
                reason = SHUTTING_DOWN if waiter.closed else self._blocker(now)
                failure = self._refuse(reason, now - started, now)
            delay = min(end, self._look_at(waiter, now)) - now
        for other in woken:
            if other is not waiter:
                other.wake()
        if failure is not None:
            raise failure
        return admitted, max(0.0, delay)

    def _look_at(self, waiter: _Waiter, now: float) -> float:
        """(lock held) When ``waiter`` may get its turn without a :meth:`leave`: never unless it is
        the head and only the intake holds it back (the hold runs out, the budget refills)."""
        if not self._queue or self._queue[0] is not waiter or self.running >= self.max_running:
            return math.inf
        if not (self.policy.enabled and now < self._busy_until):
            return now + MIN_LOOK  # idle again but not admitted: the signal is read at the next look
        at = self._busy_until
        if self._credit < 0:
            at = min(at, now + -self._credit / self.policy.busy_cpu)
        return max(at, now + MIN_LOOK)

    def abandon(self, waiter: _Waiter, now: float) -> None:
        """The waiting query went away (cancelled, client gone): leave the queue, or free the turn it
        was given."""
        with self._cv:
            charged, waiter.charged = waiter.charged, None
            woken: list[_Waiter] = []
            if charged is None and waiter in self._queue:
                self._queue.remove(waiter)
                woken = self._serve(now)
        if charged is not None:
            self.leave(charged, 0.0, now)
        for other in woken:
            other.wake()

    def close(self) -> None:
        """The endpoint stops: every waiting query is released at once (HeldBack SHUTTING_DOWN), and
        no query is admitted any more. Thread-safe; safe to call twice."""
        with self._cv:
            self._closed = True
            waiters = list(self._queue)
            self._queue.clear()
            for waiter in waiters:
                waiter.closed = True
        for waiter in waiters:
            waiter.wake()

    def now(self) -> float:
        """The gate's clock."""
        return self._clock()

    # --- waiting for a turn
    async def enter_async(self, timeout: float) -> bool:
        """Wait for a turn on the event loop, up to ``timeout`` seconds; returns whether the
        evaluation is charged (then :meth:`leave` it). Raises HeldBack when no turn came in time, the
        queue is full or the gate closed.

        Why on the event loop, not in a worker thread: the workers run niced, and a niced thread
        that wakes to look at the gate must take the GIL; on busy cores the scheduler lets it wait
        for its slice while the threads it took the GIL from (the intake's) wait for it — a
        priority inversion. A waiter costs the loop nothing until it is woken or its head timer
        fires (see the class docstring)."""
        loop = asyncio.get_running_loop()
        current: list[asyncio.Future[None]] = [loop.create_future()]

        def resolve() -> None:
            if not current[0].done():
                current[0].set_result(None)

        def wake() -> None:
            with contextlib.suppress(RuntimeError):  # the loop is closed: nobody waits on it any more
                loop.call_soon_threadsafe(resolve)

        started = self._clock()
        joined = self.join(started, wake)
        if isinstance(joined, bool):
            return joined
        try:
            while True:
                current[0] = loop.create_future()  # before the look: a wake after it is not lost
                charged, delay = self.look(joined, self._clock(), started, started + timeout)
                if charged is not None:
                    return charged
                await asyncio.wait({current[0]}, timeout=delay)
        except BaseException:
            self.abandon(joined, self._clock())
            raise

    def enter(self, timeout: float) -> bool:
        """:meth:`enter_async` blocking the calling thread (library callers, tests)."""
        event = threading.Event()
        started = self._clock()
        joined = self.join(started, event.set)
        if isinstance(joined, bool):
            return joined
        try:
            while True:
                event.clear()
                charged, delay = self.look(joined, self._clock(), started, started + timeout)
                if charged is not None:
                    return charged
                event.wait(delay)
        except BaseException:
            self.abandon(joined, self._clock())
            raise

    def run(self, timeout: float, work: Callable[[], T]) -> T:
        """``work()`` once admitted (see :meth:`enter`), charged its thread's CPU time."""
        return self.charged(self.enter(timeout), work)

    def charged(self, charged: bool, work: Callable[[], T]) -> T:
        """``work()`` of an admitted evaluation in the calling thread, then :meth:`leave` with its
        thread CPU time."""
        cpu, started = time.thread_time(), self._clock()
        try:
            return work()
        finally:
            now = self._clock()
            self.leave(charged, time.thread_time() - cpu, now, took=now - started)

    def stats(self) -> dict[str, object]:
        """Counts since the start, and the policy (``GET /sparql/stats``). Reading them changes
        nothing: ``intake_busy`` reads the signal without extending the hold."""
        with self._cv:
            now = self._clock()
            busy = self.policy.enabled and (now < self._busy_until or self._signal())
            return {
                "intake_busy": busy,
                "running": self.running,
                "waiting": len(self._queue),
                "admitted": self.admitted,
                "admitted_while_busy": self.admitted_busy,
                "held_back": self.held,
                "refused": self.refused,
                **{f"refused_{reason}": count for reason, count in self.refused_by.items()},
                "cpu_seconds_while_busy": round(self.busy_cpu_spent, 6),
                "cpu_seconds_while_idle": round(self.idle_cpu_spent, 6),
                "max_running": self.max_running,
                "busy_running": self.policy.busy_running,
                "busy_cpu": self.policy.busy_cpu,
                "max_waiting": self.policy.max_waiting,
                "admission": self.policy.enabled,
            }
