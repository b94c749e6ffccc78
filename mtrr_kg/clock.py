"""The manager's clock, and how far a vehicle's own time is trusted.

Every judgement about time passing — freshness, request timeouts, LostContact, overdue tasks — is
made on the manager's clock (an injected :data:`Clock`; tests pass a fake one) from when messages
*arrived*, never from the times vehicles stamp on their reports: a vehicle whose clock runs ahead or
behind must neither delay nor hasten any of them.

A vehicle's stamp is still what its report says about *when it observed* something, and it orders
observations (``mtrr:currentState`` follows the latest vector by time). A stamp far in the future
would win that ordering for ever (a vector dated 2099 pins the current state, and the area and
depth rules keep reading it), so :class:`FutureStamps` flags every report stamped more than a
tolerance ahead of the manager's clock: the manager refuses such a state vector (it is not stored,
so it orders nothing) and keeps a task status or event report (its time orders nothing), notifying
the operator once per run of such reports and counting them per vehicle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime

from mtrr_kg.errors import ConfigError

__all__ = ["DEFAULT_FUTURE_TOLERANCE", "Clock", "FutureStamp", "FutureStamps", "Monotonic", "utcnow"]

#: What the manager reads the time from (aware UTC datetimes).
Clock = Callable[[], datetime]
#: What the manager measures intervals with (seconds that never jump: retries, rate buckets, the
#: throttle of refusal notices); injected beside :data:`Clock` (the station's default is
#: ``time.monotonic``), so a test steps both.
Monotonic = Callable[[], float]

#: Seconds a report's stamp may lie ahead of the manager's clock before it is flagged: room for
#: ordinary clock drift and for a stamp taken just before the message left, not for a wrong clock.
DEFAULT_FUTURE_TOLERANCE = 30.0


def utcnow() -> datetime:
    """The wall clock, aware UTC (the manager's default clock)."""
    return datetime.now(UTC)


@dataclass(frozen=True)
class FutureStamp:
    """A report stamped beyond the tolerance ahead of the manager's clock.

    Attributes:
        vehicle: the reporting vehicle's codename.
        stamped: the report's own time.
        now: the manager's time when it arrived.
        ahead: seconds ``stamped`` lies ahead of ``now``.
        tolerance: the tolerance it exceeded (seconds).
        count: reports of this vehicle flagged so far (this one included).
        first: True for the first of a run of flagged reports (the one to notify).
    """

    vehicle: str
    stamped: datetime
    now: datetime
    ahead: float
    tolerance: float
    count: int
    first: bool

    def detail(self, report: str, msg_id: str, *, refused: bool) -> dict[str, object]:
        """The ``clock_skew`` notification's detail for this flag on a ``report`` (its kind)."""
        from mtrr_kg.protocol import format_time

        what = "refused (not stored)" if refused else "kept; its time orders nothing"
        return {
            "report": report,
            "msg_id": msg_id,
            "time": format_time(self.stamped),
            "manager_time": format_time(self.now),
            "ahead_s": round(self.ahead, 3),
            "tolerance_s": self.tolerance,
            "count": self.count,
            "refused": refused,
            "reason": (
                f"{report} {msg_id!r} of {self.vehicle} is stamped {format_time(self.stamped)}, "
                f"{self.ahead:.0f} s ahead of the manager's clock (tolerance {self.tolerance:g} s): {what}"
            ),
        }


@dataclass
class FutureStamps:
    """Flags reports stamped more than ``tolerance`` seconds ahead of the manager's clock (pure; the
    manager calls it under its lock with the time it read).

    Raises:
        ConfigError: a tolerance that is negative or not a number.
    """

    tolerance: float = DEFAULT_FUTURE_TOLERANCE
    #: codename → reports flagged since the manager started.
    counts: dict[str, int] = field(default_factory=dict)
    _running: set[str] = field(default_factory=set)  # vehicles inside a run of flagged reports

    def __post_init__(self) -> None:
        if not self.tolerance >= 0:  # also refuses NaN
            raise ConfigError(f"clock tolerance {self.tolerance} s: must be >= 0")

    def check(self, vehicle: str, stamped: datetime, now: datetime) -> FutureStamp | None:
        """The flag for a report of ``vehicle`` stamped ``stamped`` that arrived at ``now``, or None
        when the stamp is within the tolerance (which also ends the vehicle's run of flags)."""
        ahead = (stamped - now).total_seconds()
        if ahead <= self.tolerance:
            self._running.discard(vehicle)
            return None
        count = self.counts[vehicle] = self.counts.get(vehicle, 0) + 1
        first = vehicle not in self._running
        self._running.add(vehicle)
        return FutureStamp(vehicle, stamped, now, ahead, self.tolerance, count, first)
