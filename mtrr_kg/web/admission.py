"""Admission control of the SPARQL endpoint: the intake comes first.

Analysts' queries share the station's cores (and its one GIL) with the intake: the history commits and
the graph writer, which must keep up with the vehicles. Measured (docs/performance.md, "Issue 16"):
ten analysts querying in a loop halved the writer's flat-out rate, although the workers run niced
and the engine evaluates with the GIL released. So while the intake is **busy** the endpoint admits
fewer evaluations, and spends at most a budget of CPU time per second on them; while it is **idle**
they run at full speed (``max_running`` at once, no budget).

Busy is read from signals the station already has (:class:`IntakeSignal`): the history's journal
rate (``busy_rate`` entries per second or more: a flood), and the graph writer's pending entries
(journaled, not yet in the graph): ``BUSY_BATCHES`` full batches or more pending means the writer is
behind and writing back to back (:func:`writer_busy`). Measured on the shared 2-core machine
(20,000-vector store, pending sampled every 5 ms, 2026-12-24 11:13 UTC, load 7): with the writer
paced at 1,000 vectors/s, pending was 300 at p50, 700 at p90 and ≥ 1,000 in 2 % of the samples
(≥ 500, one batch, in 24 %: one batch would call a steady fleet busy); flat out, ≥ 1,000 in
96–98 %. The signal dips between two of the
writer's batches, so the intake stays busy for ``hold`` seconds after it was last seen busy
(otherwise one dip would let every waiting query in at once).

While busy, a query is admitted when fewer than ``busy_running`` evaluate and the CPU budget is not
overdrawn: the budget refills at ``busy_cpu`` seconds per second (up to one second's worth) and each
evaluation admitted while busy is charged the CPU time of its worker thread (the engine's work, the
binding of parameters, the serialization). A query waits for its turn up to the endpoint's timeout;
past it the request is refused (503 with ``Retry-After``). Counts are in :meth:`AdmissionGate.stats`
(``GET /sparql/stats``).

The gate is steppable without threads: :meth:`AdmissionGate.try_enter` and :meth:`AdmissionGate.leave`
take the time (``now``) as an argument, the busy signal is any callable.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

__all__ = [
    "BUSY_BATCHES",
    "DEFAULT_BUSY_CPU",
    "DEFAULT_BUSY_RATE",
    "DEFAULT_BUSY_RUNNING",
    "DEFAULT_HOLD",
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
#: The intake is busy when the graph writer has this many full batches pending (see the module docstring).
BUSY_BATCHES = 2
#: The intake is busy when the history journals this many entries per second (``--sparql-busy-rate``):
#: half as much again as the 1,000 vectors/s of the benchmark's steady fleet, under the 2,500/s at
#: which the graph writer (500 a batch, 0.2 s) starts writing full batches back to back.
DEFAULT_BUSY_RATE = 1_500.0
#: Seconds over which the journal's rate is measured.
RATE_WINDOW = 0.5
#: Longest a waiting query sleeps before it reads the signal again (s): the intake turns idle
#: without anyone telling the gate.
POLL = 0.1


@dataclass(frozen=True)
class Admission:
    """The gate's policy: ``busy_running`` evaluations at once and ``busy_cpu`` CPU seconds per
    second while the intake is busy; ``enabled=False`` admits as the idle intake always would."""

    busy_running: int = DEFAULT_BUSY_RUNNING
    busy_cpu: float = DEFAULT_BUSY_CPU
    hold: float = DEFAULT_HOLD
    enabled: bool = True

    def __post_init__(self) -> None:
        if self.busy_running < 1:
            raise ValueError("busy_running must be at least 1")
        if self.busy_cpu <= 0:
            raise ValueError("busy_cpu must be more than 0")
        if self.hold < 0:
            raise ValueError("hold must not be negative")


class HeldBack(Exception):
    """A query waited the whole timeout for its turn; ``retry_after`` is a whole number of seconds
    worth waiting before asking again."""

    def __init__(self, waited: float, retry_after: int) -> None:
        super().__init__(f"held back for {waited:.1f} s while the intake was busy")
        self.waited = waited
        self.retry_after = retry_after


class _Writer(Protocol):
    @property
    def pending(self) -> int: ...

    batch_size: int


def writer_busy(station: Any) -> Callable[[], bool]:
    """The graph writer's half of the busy signal: ``station.writer`` has at least ``BUSY_BATCHES``
    full batches pending. The writer is looked up on every call (a benchmark replaces it); a station
    without one is never busy."""

    def busy() -> bool:
        writer: _Writer | None = getattr(station, "writer", None)
        return writer is not None and writer.pending >= BUSY_BATCHES * writer.batch_size

    return busy


class IntakeSignal:
    """The station's busy signal (the default of the endpoint): the graph writer is behind
    (:func:`writer_busy`), **or** the history journaled at least ``busy_rate`` entries per second
    over the last ``RATE_WINDOW`` seconds (told by the history after each commit:
    ``History.add_journal_listener``).

    Why both: when the cores are shared with other work, the writer keeps up with an intake that is
    itself slowed (measured: flat out at 1,500–2,700 vectors/s on the loaded machine, the writer's
    backlog stayed under two batches and the analysts ran at full speed, taking a third of the
    rate); the journal's rate sees such a flood, the backlog sees a writer falling behind a fleet."""

    def __init__(self, station: Any, busy_rate: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.busy_rate = busy_rate
        self._writer = writer_busy(station)
        self._clock = clock
        self._lock = threading.Lock()
        self._commits: deque[tuple[float, int]] = deque()
        self._in_window = 0
        self._history = getattr(station, "history", None)
        if self._history is not None:
            self._history.add_journal_listener(self.journaled)

    def journaled(self, count: int) -> None:
        """``count`` entries were journaled (the history's listener call: cheap, any thread)."""
        now = self._clock()
        with self._lock:
            self._commits.append((now, count))
            self._in_window += count
            self._trim(now)

    def _trim(self, now: float) -> None:
        while self._commits and self._commits[0][0] < now - RATE_WINDOW:
            self._in_window -= self._commits.popleft()[1]

    def rate(self) -> float:
        """Entries journaled per second over the last ``RATE_WINDOW`` seconds."""
        with self._lock:
            self._trim(self._clock())
            return self._in_window / RATE_WINDOW

    def __call__(self) -> bool:
        return self._writer() or self.rate() >= self.busy_rate

    def close(self) -> None:
        """Stop listening to the history."""
        if self._history is not None:
            self._history.remove_journal_listener(self.journaled)


class AdmissionGate:
    """Admits evaluations by the policy (see the module docstring). Thread-safe.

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
        self.admitted = 0
        self.admitted_busy = 0
        self.held = 0
        self.refused = 0
        self.busy_cpu_spent = 0.0

    # --- steppable core (the caller holds no lock; every method takes it)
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

    def try_enter(self, now: float) -> bool | None:
        """Admit one evaluation now if the policy allows: True (admitted while busy: charge it),
        False (admitted while idle), None (not now)."""
        with self._cv:
            self._refill(now)
            if self.running >= self.max_running:
                return None
            if self._busy(now):
                if self.running >= self.policy.busy_running or self._credit <= 0:
                    return None
                self.running += 1
                self.admitted += 1
                self.admitted_busy += 1
                return True
            self.running += 1
            self.admitted += 1
            return False

    def leave(self, charged: bool, cpu: float, now: float) -> None:
        """An admitted evaluation ended after ``cpu`` CPU seconds; ``charged``: as ``try_enter`` said."""
        with self._cv:
            self.running -= 1
            if charged:
                self._refill(now)
                self._credit -= cpu
                self.busy_cpu_spent += cpu
            self._cv.notify_all()

    def retry_after(self, now: float) -> int:
        """Whole seconds until the budget is no longer overdrawn, at least the hold (at least 1)."""
        with self._cv:
            self._refill(now)
            owed = max(0.0, -self._credit) / self.policy.busy_cpu
            return max(1, math.ceil(max(owed, self.policy.hold)))

    def now(self) -> float:
        """The gate's clock."""
        return self._clock()

    # --- waiting for a turn
    def _turn(self, now: float, started: float, end: float, waited: bool) -> bool | None:
        """One look at the gate while waiting: as :meth:`try_enter`; counts the first wait of a
        query, and raises HeldBack once ``end`` has passed."""
        charged = self.try_enter(now)
        if charged is not None:
            return charged
        with self._cv:
            if not waited:
                self.held += 1
            if now >= end:
                self.refused += 1
                refuse = True
            else:
                refuse = False
        if refuse:
            raise HeldBack(now - started, self.retry_after(now))
        return None

    async def enter_async(self, timeout: float) -> bool:
        """Wait for a turn on the event loop, up to ``timeout`` seconds; returns whether the
        evaluation is charged (then :meth:`leave` it). Raises HeldBack when no turn came in time.

        Why on the event loop, not in a worker thread: the workers run niced, and a niced thread
        that wakes to look at the gate must take the GIL; on busy cores the scheduler lets it wait
        for its slice while the threads it took the GIL from (the intake's) wait for it — a
        priority inversion, many times a second per waiting query."""
        started = self._clock()
        end, waited = started + timeout, False
        while True:
            now = self._clock()
            charged = self._turn(now, started, end, waited)
            if charged is not None:
                return charged
            waited = True
            await asyncio.sleep(min(POLL, max(0.0, end - now)))

    def enter(self, timeout: float) -> bool:
        """:meth:`enter_async` blocking the calling thread (library callers, tests)."""
        started = self._clock()
        end, waited = started + timeout, False
        while True:
            now = self._clock()
            charged = self._turn(now, started, end, waited)
            if charged is not None:
                return charged
            waited = True
            with self._cv:
                self._cv.wait(min(POLL, max(0.0, end - now)))

    def run(self, timeout: float, work: Callable[[], T]) -> T:
        """``work()`` once admitted (see :meth:`enter`), charged its thread's CPU time."""
        return self.charged(self.enter(timeout), work)

    def charged(self, charged: bool, work: Callable[[], T]) -> T:
        """``work()`` of an admitted evaluation in the calling thread, then :meth:`leave` with its
        thread CPU time."""
        cpu = time.thread_time()
        try:
            return work()
        finally:
            self.leave(charged, time.thread_time() - cpu, self._clock())

    def stats(self) -> dict[str, object]:
        """Counts since the start, and the policy (``GET /sparql/stats``)."""
        with self._cv:
            now = self._clock()
            return {
                "intake_busy": self._busy(now),
                "running": self.running,
                "admitted": self.admitted,
                "admitted_while_busy": self.admitted_busy,
                "held_back": self.held,
                "refused": self.refused,
                "cpu_seconds_while_busy": round(self.busy_cpu_spent, 6),
                "max_running": self.max_running,
                "busy_running": self.policy.busy_running,
                "busy_cpu": self.policy.busy_cpu,
                "admission": self.policy.enabled,
            }
