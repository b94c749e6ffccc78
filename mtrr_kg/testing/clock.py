"""A fake clock for the manager: deterministic, and steppable by the test."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

__all__ = ["DEFAULT_START", "FakeClock"]

#: Where a :class:`FakeClock` starts unless told otherwise (aware UTC).
DEFAULT_START = datetime(2026, 12, 12, 10, 0, tzinfo=UTC)


class FakeClock:
    """A :data:`mtrr_kg.clock.Clock` (call it for the wall time, aware UTC) whose time moves only
    when it is read (by ``step``) or when the test moves it (:meth:`advance`).

    With the default ``step`` of one second every reading is later than the one before, so the
    manager's times are distinct and ordered; ``step=0`` gives a clock that stands still until
    :meth:`advance` (freshness windows, timeouts, LostContact). :meth:`monotonic` is the seconds
    elapsed since ``start`` on the same timeline, for code that wants a monotonic clock.

    Args:
        start: the first time, aware (default :data:`DEFAULT_START`); a reading returns
            ``start + step`` first.
        step: seconds (or a timedelta) added at each reading.
    """

    def __init__(self, start: datetime | None = None, *, step: float | timedelta = 1.0) -> None:
        self.start = start or DEFAULT_START
        if self.start.tzinfo is None:
            raise ValueError("FakeClock: the start time must be aware (tzinfo=UTC)")
        self.step = step if isinstance(step, timedelta) else timedelta(seconds=step)
        if self.step < timedelta(0):
            raise ValueError("FakeClock: the step must not be negative")
        #: The clock's current time (the last reading, or ``start``).
        self.now = self.start

    def __call__(self) -> datetime:
        """The wall time: ``now`` moved on by ``step``."""
        self.now += self.step
        return self.now

    def wall(self) -> datetime:
        """The same as calling the clock."""
        return self()

    def advance(self, seconds: float) -> datetime:
        """Move the clock ``seconds`` on (without a reading's step); returns the new ``now``."""
        if seconds < 0:
            raise ValueError("FakeClock: time does not go back")
        self.now += timedelta(seconds=seconds)
        return self.now

    def monotonic(self) -> float:
        """Seconds from ``start`` to ``now`` (does not move the clock)."""
        return (self.now - self.start).total_seconds()
