"""The station's busy signal, read by the SPARQL endpoint's admission control (mtrr_kg/web/admission.py).

The intake is **busy** while it must have the cores to itself: a flood of reports, an intake
committing back to back (the history's duty cycle), or a graph writer behind.
:class:`IntakeSignal` reads these from what the station already has (its history and its graph
writer); it is cheap, thread-safe and never raises, and it takes the time from an injected clock, so
it is steppable in tests.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

__all__ = [
    "BUSY_BATCHES",
    "DEFAULT_BUSY_DUTY",
    "DEFAULT_BUSY_RATE",
    "RATE_WINDOW",
    "IntakeSignal",
    "writer_busy",
]

#: The intake is busy when the graph writer has this many full batches pending. Measured on the shared
#: 2-core machine (20,000-vector store, pending sampled every 5 ms, 2026-12-24 11:13 UTC, load 7): with
#: the writer paced at 1,000 vectors/s, pending was 300 at p50, 700 at p90 and ≥ 1,000 in 2 % of the
#: samples (≥ 500, one batch, in 24 %: one batch would call a steady fleet busy); flat out, ≥ 1,000 in
#: 96–98 %.
BUSY_BATCHES = 2
#: The intake is busy when the history journals this many entries per second (``--sparql-busy-rate``):
#: half as much again as the 1,000 vectors/s of the benchmark's steady fleet, under the 2,500/s at
#: which the graph writer (500 a batch, 0.2 s) starts writing full batches back to back.
DEFAULT_BUSY_RATE = 1_500.0
#: The intake is busy when the history spent this share of the last ``RATE_WINDOW`` seconds in write
#: transactions (``--sparql-busy-duty``; ``History.write_seconds``): see :class:`IntakeSignal`.
#: Measured (50,000-vector store, 2026-12-24 14:52 UTC, sampled every 10 ms): the writer paced at 1,000
#: vectors/s, duty 0.12 at p50 and 0.23 at p90 alone, 0.38 and 0.55 beside four unthrottled analysts;
#: flat out, 0.88 at p50 alone (the rate sees that flood), 0.89 at p50 and 0.84 at p10 beside them.
DEFAULT_BUSY_DUTY = 0.7
#: Seconds over which the journal's rate and the history's duty cycle are measured.
RATE_WINDOW = 0.5


class _Writer(Protocol):
    @property
    def pending(self) -> int: ...

    batch_size: int


def writer_busy(station: Any) -> Callable[[], bool]:
    """The graph writer's half of the busy signal: ``station.writer`` has at least ``BUSY_BATCHES``
    full batches pending, and then until it is down to less than half a batch (its last batches
    after a flood: measured on 1,000,000 vectors, 2026-12-24 14:38 UTC, the writer took 1.5–2 s
    over the last two batches of a burst while the queries admitted the moment it dipped under two
    ran beside it). The writer is looked up on every call (a benchmark replaces it); a station
    without one is never busy. The returned callable keeps that state unsynchronized: call it from
    one thread at a time (the admission gate reads the signal under its lock)."""
    behind = False

    def busy() -> bool:
        nonlocal behind
        writer: _Writer | None = getattr(station, "writer", None)
        if writer is None:
            behind = False
            return False
        pending = writer.pending
        if pending >= BUSY_BATCHES * writer.batch_size:
            behind = True
        elif pending < writer.batch_size / 2:
            behind = False
        return behind

    return busy


class IntakeSignal:
    """The station's busy signal (the default of the endpoint), true when any of three holds:

    - the graph writer is behind (:func:`writer_busy`);
    - the history journaled at least ``busy_rate`` entries per second over the last
      ``RATE_WINDOW`` seconds (a flood);
    - the history spent at least ``busy_duty`` of the last ``RATE_WINDOW`` seconds in write
      transactions (its duty cycle, from ``History.write_seconds``): the intake commits back to
      back, whatever rate it reaches.

    The history tells the signal after each commit that journaled entries
    (``History.add_journal_listener``). The duty cycle is the growth of ``History.write_seconds``
    (the time at least one write transaction was open, whatever journals) since a sample taken at
    least ``RATE_WINDOW`` seconds ago, over the time since it (at least ``RATE_WINDOW``): samples
    are taken at each commit told and each reading, so after a quiet spell the first readings
    average over the spell and err towards idle.

    Why three: when the cores are shared with other work, the writer keeps up with an intake that
    is itself slowed, so its backlog never shows (measured: flat out at 1,500–2,700 vectors/s on
    the loaded machine, the backlog stayed under two batches). The rate sees a flood, but not a
    flood the analysts have already slowed under ``busy_rate``: measured on 1,000,000 vectors
    (2026-12-24 14:09 UTC), 244 of the 254 queries admitted during three flat-out bursts were
    admitted as idle, at 1,264–3,005 vectors/s, and their 14.3 s of CPU took half the ingest. The
    duty cycle rises as the intake is slowed, so that feedback runs the right way: the more the
    analysts take, the busier the intake counts. Every query admitted before the signal trips
    runs to its end (an evaluation cannot be interrupted)."""

    def __init__(
        self,
        station: Any,
        busy_rate: float,
        clock: Callable[[], float] = time.monotonic,
        busy_duty: float = DEFAULT_BUSY_DUTY,
    ) -> None:
        self.busy_rate = busy_rate
        self.busy_duty = busy_duty
        self._writer = writer_busy(station)
        self._clock = clock
        self._lock = threading.Lock()
        #: (when, entries journaled) per commit told
        self._commits: deque[tuple[float, int]] = deque()
        self._in_window = 0
        self._history = getattr(station, "history", None)
        #: (when, History.write_seconds then); the first is the reference of the duty cycle
        self._samples: deque[tuple[float, float]] = deque([(clock(), self._write_seconds())])
        if self._history is not None:
            self._history.add_journal_listener(self.journaled)

    def _write_seconds(self) -> float:
        return float(getattr(self._history, "write_seconds", 0.0))

    def journaled(self, count: int) -> None:
        """``count`` entries were journaled (the history's listener call: cheap, any thread)."""
        with self._lock:
            now = self._clock()
            self._commits.append((now, count))
            self._in_window += count
            self._trim(now)
            self._sample(now)

    def _trim(self, now: float) -> None:
        while self._commits and self._commits[0][0] < now - RATE_WINDOW:
            self._in_window -= self._commits.popleft()[1]

    def _sample(self, now: float) -> float:
        """(lock held) Take a sample of the history's write time; returns the duty cycle."""
        written = self._write_seconds()
        samples = self._samples
        samples.append((now, written))
        while len(samples) > 1 and samples[1][0] <= now - RATE_WINDOW:
            samples.popleft()  # the newest sample at least a window old stays the reference
        then, written_then = samples[0]
        return max(0.0, min(1.0, (written - written_then) / max(now - then, RATE_WINDOW)))

    def rate(self) -> float:
        """Entries journaled per second over the last ``RATE_WINDOW`` seconds."""
        with self._lock:
            self._trim(self._clock())
            return self._in_window / RATE_WINDOW

    def duty(self) -> float:
        """The share (0–1) of the recent time (the last ``RATE_WINDOW`` seconds, or longer after a
        quiet spell: see the class docstring) during which a write transaction of the history was
        open."""
        with self._lock:
            return self._sample(self._clock())

    def __call__(self) -> bool:
        return self._writer() or self.rate() >= self.busy_rate or self.duty() >= self.busy_duty

    def close(self) -> None:
        """Stop listening to the history."""
        if self._history is not None:
            self._history.remove_journal_listener(self.journaled)
