"""The report gate: what a vehicle report must pass before it is parsed, and how refusals are told.

Every message on ``mtrr/vehicles/{v}/task_status|state|events`` meets the gate first, in this order:

1. **Registration.** ``{v}`` must be a vehicle the manager knows (the fleet registry, or a vehicle of
   a mission). A report from any other codename is refused — nothing stored, no availability change, no
   rate-limit bucket made for it — and counted in :attr:`ReportGate.unregistered`. With
   ``accept_unregistered`` (``mtrr serve --accept-unregistered``) the first report of an unknown
   codename *announces* it instead: it is accepted, and the vehicle is known (under its minted IRI,
   ``…/id/vehicle/CODENAME``) until the manager restarts or a fleet description registers it.
2. **Rate.** A token bucket per vehicle (:class:`~mtrr_kg.limits.RateLimiter`).
3. **Size.** The payload's bytes against ``max_message_bytes``.

Refusals are told to the operator through :class:`NoticeThrottle`: **one notification per burst** of
refusals of the same kind from the same source — a vehicle for the rate, a vehicle's topic for the
size, any codename for registration — (a burst ends after :data:`QUIET_S` seconds without one),
and, across every vehicle and kind, at most :data:`NOTICE_BURST` notifications at once and
:data:`NOTICES_PER_MINUTE` a minute after that; what is held back is counted and reported in the
``suppressed`` field of the next notification that passes. So a flood from one vehicle, or from 500
invented codenames, costs a handful of history rows, not one per message.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mtrr_kg import protocol
from mtrr_kg.errors import MessageError
from mtrr_kg.limits import Limits, RateLimiter

#: Seconds without a refusal (same kind, same source) after which the next refusal is a new burst.
QUIET_S = 10.0
#: Refusal notifications allowed at once across every vehicle and kind ...
NOTICE_BURST = 20
#: ... and per minute after that.
NOTICES_PER_MINUTE = 20.0
#: Sources remembered by the throttle before quiet ones are forgotten (memory bound).
MAX_TRACKED = 10_000
#: Unknown codenames named in one ``report_unregistered`` notification (a sample, the rest counted).
SAMPLE = 10


@dataclass
class _Burst:
    last: float  # monotonic time of the latest refusal
    count: int = 1  # refusals in this burst


class NoticeThrottle:
    """Decides which refusals are notified: the first of each burst per key, under a global cap.

    Thread-safe. ``clock`` is monotonic seconds (tests pass a fake one)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._bursts: dict[tuple[str, ...], _Burst] = {}
        self._cap = RateLimiter(NOTICES_PER_MINUTE / 60.0, NOTICE_BURST, clock=clock)
        self._suppressed = 0
        self._lock = threading.Lock()

    def refused(self, key: tuple[str, ...]) -> int | None:
        """Record one refusal for ``key``. Returns None when it is not to be notified (inside a burst,
        or over the global cap); otherwise how many refusals were held back by the cap since the
        last notification that passed (to be reported with this one)."""
        now = self.clock()
        with self._lock:
            burst = self._bursts.get(key)
            if burst is not None and now - burst.last < QUIET_S:
                burst.last = now
                burst.count += 1
                return None
            if len(self._bursts) >= MAX_TRACKED:
                self._forget(now)
            self._bursts[key] = _Burst(now)
            if not self._cap.allow("notices"):
                self._suppressed += 1
                return None
            held, self._suppressed = self._suppressed, 0
            return held

    def in_burst(self, key: tuple[str, ...]) -> int:
        """Refusals recorded in the current burst of ``key`` (0 when none is going on)."""
        with self._lock:
            burst = self._bursts.get(key)
            return 0 if burst is None or self.clock() - burst.last >= QUIET_S else burst.count

    def _forget(self, now: float) -> None:
        for key in [k for k, b in self._bursts.items() if now - b.last >= QUIET_S]:
            del self._bursts[key]
        if len(self._bursts) >= MAX_TRACKED:  # all active: drop the oldest half
            for key in sorted(self._bursts, key=lambda k: self._bursts[k].last)[: MAX_TRACKED // 2]:
                del self._bursts[key]


@dataclass(frozen=True)
class Refusal:
    """A report the gate refused: the notification to send (when ``notify``) and the log reason."""

    kind: str  # notification kind: limit_exceeded or report_unregistered
    vehicle: str | None
    reason: str
    detail: dict[str, Any] = field(default_factory=dict)
    notify: bool = True


class ReportGate:
    """Registration, rate and size checks of vehicle reports (see the module docstring).

    Args:
        limits: the size and rate limits.
        known: whether a codename is a vehicle the manager knows.
        accept_unregistered: accept (and announce) reports of unknown codenames instead of refusing.
        clock: monotonic seconds, for the rate buckets and the throttle.
    """

    def __init__(
        self,
        limits: Limits,
        known: Callable[[str], bool],
        *,
        accept_unregistered: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.limits = limits
        self.known = known
        self.accept_unregistered = accept_unregistered
        self.rates = RateLimiter(limits.max_report_rate, limits.report_burst, clock=clock)
        self.throttle = NoticeThrottle(clock)
        #: Reports refused because their vehicle is not registered, since the gate was made.
        self.unregistered = 0
        self._sample: list[str] = []
        self._lock = threading.Lock()

    def check(self, topic: str, payload: bytes) -> Refusal | None:
        """None when the report may be parsed; else the refusal (the caller notifies when asked)."""
        try:
            vehicle: str | None = protocol.vehicle_of(topic)[0]
        except MessageError:
            vehicle = None  # not a vehicle topic: the parser refuses it with the reason
        if vehicle is not None and not self.accept_unregistered and not self.known(vehicle):
            return self._unregistered(vehicle, topic)
        limits = self.limits
        if vehicle is not None and not self.rates.allow(vehicle):
            limit = "max_report_rate"
            reason = f"more than {limits.max_report_rate:g} reports/s (burst {limits.report_burst})"
        elif len(payload) > limits.max_message_bytes:
            limit = "max_message_bytes"
            reason = f"{len(payload)} bytes, over the limit of {limits.max_message_bytes}"
        else:
            return None
        # One burst per vehicle for the rate (its bucket is shared by every topic); per vehicle and
        # topic for the size (an oversized event says nothing about its state vectors).
        key = (limit, vehicle or "") if limit == "max_report_rate" else (limit, vehicle or "", topic[-16:])
        held = self.throttle.refused(key)
        detail: dict[str, Any] = {"topic": topic, "limit": limit, "reason": reason}
        if held:
            detail["suppressed"] = held
        return Refusal("limit_exceeded", vehicle, reason, detail, notify=held is not None)

    def _unregistered(self, vehicle: str, topic: str) -> Refusal:
        with self._lock:
            self.unregistered += 1
            if vehicle not in self._sample and len(self._sample) < SAMPLE:
                self._sample.append(vehicle[:128])
            held = self.throttle.refused(("unregistered",))
            sample: list[str] = []
            if held is not None:
                sample, self._sample = self._sample, []
            total = self.unregistered
        reason = f"vehicle {vehicle[:128]!r} is not registered (load its fleet description first)"
        detail: dict[str, Any] = {
            "topic": topic[:300],
            "reason": reason,
            "codenames": sample,
            "refused_total": total,
        }
        if held:
            detail["suppressed"] = held
        # The notification names no vehicle: an unregistered codename is not one the operator knows.
        return Refusal("report_unregistered", None, reason, detail, notify=held is not None)
