"""A simulated fleet on a transport: vehicles that speak the protocol of docs/protocol.md.

:class:`SimFleet` subscribes to each vehicle's ``tasks`` and ``control`` topics. Handlers only queue
what arrives (they may run on a network thread); :meth:`SimFleet.step` does all the work on the
caller's thread, deterministically for a given seed: it applies the queued messages, moves every vehicle
by ``dt`` simulated seconds (in sub-steps of at most ``max_substep``, cut where a state vector is due),
publishes task status reports, events and state vectors (at ``state_rate_hz`` of simulated time, even
when ``dt`` is longer than the state period), and applies the faults of :class:`Faults` to what it
sends. :meth:`SimFleet.run` repeats ``step`` in real time, sped up by a factor, for ``mtrr sim``.

Report times. A fleet given a ``start_time`` stamps its reports with simulated time
(``start_time + t``): deterministic, for tests and for the demo, whose manager runs on that same
clock. A live fleet (no ``start_time``) stamps them with the wall clock at sending, so that with a
speed-up no stored time lies in the future of a real manager's clock (which would refuse such state
vectors: mtrr_kg/clock.py); its physics still runs ``speedup`` times faster. ``clock`` overrides both.

The fleet keeps a log of every message it received and sent (:attr:`SimFleet.log`), so reliability
checks can ask which tasks a vehicle was given, in which order (:meth:`SimFleet.tasks_received`).
Long runs pass ``log_state_vectors=False`` so that the log holds task traffic and events only.
"""

from __future__ import annotations

import logging
import random
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any, Literal

from mtrr_kg import protocol
from mtrr_kg.errors import ConfigError, MessageError
from mtrr_kg.model import EventReport, TaskStatusReport, Vehicle
from mtrr_kg.sim.geo import LocalFrame
from mtrr_kg.sim.plume import GaussianPlume
from mtrr_kg.sim.vehicle import SimVehicle
from mtrr_kg.transport.base import Subscription, Transport, topic_matches

log = logging.getLogger(__name__)

#: Where vehicles start by default: the reference point of the Trondheim trial plans.
HOME = (63.4417, 10.3524)
BATTERY_WARNING = 20.0
BATTERY_CRITICAL = 10.0
PLUME_THRESHOLD_PSU = 1.0


@dataclass(frozen=True)
class Faults:
    """Fault injection.

    - ``fail_prob``: probability that a task fails (reported FAILED half-way).
    - ``fail_tasks``: task IRIs, or vehicle codenames, whose tasks always fail.
    - ``silence``: codename → simulated seconds after the start at which the vehicle loses contact: from
      then on it neither sends nor receives anything (it keeps executing what it had).
    - ``duplicate_prob``: probability that a message a vehicle sends is sent twice (same ``msg_id``).
    - ``reorder_prob``: probability that a message a vehicle sends is held back and sent after that
      vehicle's next message (or at the end of the next step).
    """

    fail_prob: float = 0.0
    fail_tasks: frozenset[str] = frozenset()
    silence: Mapping[str, float] = field(default_factory=dict)
    duplicate_prob: float = 0.0
    reorder_prob: float = 0.0

    def __post_init__(self) -> None:
        for name in ("fail_prob", "duplicate_prob", "reorder_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"fault option {name} = {value}: a probability must be within 0..1")
        for v, t in self.silence.items():
            if t < 0:
                raise ConfigError(f"fault option silence {v}:{t}: the time must be >= 0")


@dataclass(frozen=True)
class LogEntry:
    """One message as the fleet saw it: ``direction`` in/out/refused/dropped, simulated seconds."""

    t: float
    direction: Literal["in", "out", "refused", "dropped"]
    topic: str
    payload: Mapping[str, Any] | bytes


class SimFleet:
    """Simulated vehicles on ``transport``. Not thread-safe: call ``step``/``run`` from one thread."""

    def __init__(
        self,
        transport: Transport,
        vehicles: Iterable[Vehicle | SimVehicle],
        *,
        plume: GaussianPlume | None = None,
        start_time: datetime | None = None,
        state_rate_hz: float = 1.0,
        seed: int | None = None,
        faults: Faults | None = None,
        home: tuple[float, float] = HOME,
        max_substep: float = 1.0,
        log_state_vectors: bool = True,
        clock: Callable[[], datetime] | None = None,
    ) -> None:
        if state_rate_hz < 0:
            raise ConfigError(f"state rate {state_rate_hz} Hz: must be >= 0 (0 = no periodic state)")
        self.transport = transport
        self.frame = LocalFrame(*home)
        self.plume = plume if plume is not None else GaussianPlume()
        self.start_time = start_time or datetime.now(UTC)
        #: What reports are stamped with (see the module docstring).
        self.stamp: Callable[[], datetime] = clock or (
            (lambda: self.now) if start_time is not None else (lambda: datetime.now(UTC))
        )
        self.state_rate_hz = state_rate_hz
        self.faults = faults or Faults()
        self.max_substep = max_substep
        self.log_state_vectors = log_state_vectors
        self.rng = random.Random(seed)
        # Message ids must not repeat across runs (the manager drops repeats), even with the same
        # seed: the run id comes from the start time, so a test with a fixed start stays deterministic.
        self.run_id = f"{int(self.start_time.timestamp() * 1000) % 2**40:010x}"
        self.t = 0.0
        self.vehicles: dict[str, SimVehicle] = {}
        for i, v in enumerate(vehicles):
            sim = v if isinstance(v, SimVehicle) else SimVehicle.from_record(v, self.frame, east=20.0 * i)
            self.vehicles[sim.codename] = sim
        self.log: list[LogEntry] = []
        self._inbox: deque[tuple[str, bytes]] = deque()
        self._inbox_lock = threading.Lock()
        self._counters = dict.fromkeys(self.vehicles, 0)
        self._next_state = dict.fromkeys(self.vehicles, 0.0)
        self._held: dict[str, tuple[int, str, dict[str, Any]]] = {}
        self._steps = 0
        self._warned: set[tuple[str, str]] = set()
        self._stop = threading.Event()
        self._subs: list[Subscription] = []
        for codename in self.vehicles:
            for topic in (protocol.tasks_topic(codename), protocol.control_topic(codename)):
                self._subs.append(transport.subscribe(topic, self._enqueue, qos=1))

    # --- time and ids --------------------------------------------------------------------------

    @property
    def now(self) -> datetime:
        """Simulated wall-clock time."""
        return self.start_time + timedelta(seconds=self.t)

    def _ids(self, codename: str) -> Iterator[str]:
        while True:
            self._counters[codename] += 1
            yield f"{codename}-{self.run_id}-{self._counters[codename]}"

    def silent(self, codename: str) -> bool:
        """Whether ``codename`` has lost contact (fault injection)."""
        after = self.faults.silence.get(codename)
        return after is not None and self.t >= after

    # --- inputs --------------------------------------------------------------------------------

    def _enqueue(self, topic: str, payload: bytes) -> None:
        with self._inbox_lock:
            self._inbox.append((topic, payload))

    def _apply_inbox(self) -> None:
        with self._inbox_lock:
            items = list(self._inbox)
            self._inbox.clear()
        for topic, payload in items:
            try:
                codename, kind = protocol.vehicle_of(topic)
                vehicle = self.vehicles[codename]
                if self.silent(codename):
                    self.log.append(LogEntry(self.t, "dropped", topic, payload))
                    continue
                if kind == "tasks":
                    delivery = protocol.parse_tasks(topic, payload)
                    self.log.append(LogEntry(self.t, "in", topic, protocol.decode(topic, payload)))
                    vehicle.receive_tasks(delivery.tasks, full_plan=delivery.full_plan)
                else:
                    command = protocol.parse_control(topic, payload)
                    self.log.append(LogEntry(self.t, "in", topic, protocol.decode(topic, payload)))
                    if command.command == "ABORT":
                        for r in vehicle.abort(self.stamp(), command.mission, next(self._ids(codename))):
                            self._send_status(r)
                    else:
                        self._send_state(vehicle)
            except (MessageError, KeyError) as exc:
                log.warning("simulator refused a message on %s: %s", topic, exc)
                self.log.append(LogEntry(self.t, "refused", topic, payload))

    # --- outputs -------------------------------------------------------------------------------

    def _publish(self, codename: str, topic: str, message: dict[str, Any], qos: int) -> None:
        if self.silent(codename):
            self.log.append(LogEntry(self.t, "dropped", topic, message))
            return
        if (
            self.faults.reorder_prob
            and codename not in self._held
            and self.rng.random() < self.faults.reorder_prob
        ):
            self._held[codename] = (self._steps, topic, message)
            return
        self._emit(topic, message, qos)
        held = self._held.pop(codename, None)
        if held is not None:
            self._emit(held[1], held[2], protocol.QOS.get(protocol.vehicle_of(held[1])[1], 1))

    def _emit(self, topic: str, message: dict[str, Any], qos: int) -> None:
        copies = 2 if self.faults.duplicate_prob and self.rng.random() < self.faults.duplicate_prob else 1
        keep = self.log_state_vectors or not topic.endswith("/state")
        for _ in range(copies):
            self.transport.publish(topic, message, qos=qos)
            if keep:
                self.log.append(LogEntry(self.t, "out", topic, message))

    def _send_status(self, report: TaskStatusReport) -> None:
        topic = protocol.status_topic(report.vehicle)
        self._publish(report.vehicle, topic, protocol.status_message(report), protocol.QOS["task_status"])

    def _send_state(self, vehicle: SimVehicle) -> None:
        vector = vehicle.state_vector(self.stamp(), next(self._ids(vehicle.codename)), self.plume)
        topic = protocol.state_topic(vehicle.codename)
        self._publish(vehicle.codename, topic, protocol.state_message(vector), protocol.QOS["state"])
        if vector.salinity is not None and abs(vector.salinity - self.plume.background) > PLUME_THRESHOLD_PSU:
            cur = vehicle.current
            key = (vehicle.codename, f"plume:{cur.task.task if cur else ''}")
            if key not in self._warned:
                self._warned.add(key)
                self._send_event(
                    vehicle,
                    "PLUME_DETECTED",
                    "info",
                    f"salinity {vector.salinity:.2f} PSU at depth {vector.depth} m",
                )

    def _send_event(
        self, vehicle: SimVehicle, kind: str, severity: Literal["info", "warning", "critical"], text: str
    ) -> None:
        report = EventReport(
            vehicle.codename, self.stamp(), kind, severity, text, next(self._ids(vehicle.codename))
        )
        topic = protocol.events_topic(vehicle.codename)
        self._publish(vehicle.codename, topic, protocol.event_message(report), protocol.QOS["events"])

    def _check_battery(self, vehicle: SimVehicle) -> None:
        if vehicle.returning:
            return  # the reserve event said it all
        for level, severity in ((BATTERY_CRITICAL, "critical"), (BATTERY_WARNING, "warning")):
            key = (vehicle.codename, f"battery:{severity}")
            if vehicle.battery <= level and key not in self._warned:
                self._warned.add(key)
                sev: Literal["warning", "critical"] = "critical" if severity == "critical" else "warning"
                self._send_event(vehicle, "BATTERY_LOW", sev, f"battery at {vehicle.battery:.1f} %")
                break

    def _will_fail(self, vehicle: SimVehicle) -> bool:
        nxt = vehicle.queue[0] if vehicle.current is None and vehicle.queue else None
        if nxt is None:
            return False
        if vehicle.codename in self.faults.fail_tasks or nxt.task in self.faults.fail_tasks:
            return True
        return bool(self.faults.fail_prob) and self.rng.random() < self.faults.fail_prob

    # --- stepping ------------------------------------------------------------------------------

    def step(self, dt: float) -> None:
        """Advance the simulation by ``dt`` simulated seconds (see the module docstring)."""
        if dt < 0:
            raise ValueError(f"cannot step back in time (dt = {dt})")
        self._apply_inbox()
        remaining = dt
        while True:
            sub = min(remaining, self.max_substep)
            if self.state_rate_hz > 0 and self._next_state:
                # End the sub-step where the next state vector is due: a vehicle sends at most one
                # per sub-step, so a step longer than the state period would send fewer than asked.
                due = min(self._next_state.values()) - self.t
                sub = min(sub, due if due > 1e-9 else 1.0 / self.state_rate_hz)
            self.t += sub
            for codename in sorted(self.vehicles):
                vehicle = self.vehicles[codename]
                fail = self._will_fail(vehicle)
                reports = vehicle.advance(sub, self.stamp(), self._ids(codename), fail_next=fail)
                notice = vehicle.take_reserve_notice()
                if notice is not None:  # the reason first, then the FAILED it explains
                    self._send_event(vehicle, "BATTERY_RESERVE", "critical", notice)
                for report in reports:
                    self._send_status(report)
                self._check_battery(vehicle)
                if self.state_rate_hz > 0 and self.t + 1e-9 >= self._next_state[codename]:
                    self._send_state(vehicle)
                    self._next_state[codename] = self.t + 1.0 / self.state_rate_hz
            remaining -= sub
            if remaining <= 1e-12:
                break
        self._steps += 1
        for codename, (when, topic, message) in list(self._held.items()):
            if when < self._steps - 1 and not self.silent(codename):
                del self._held[codename]
                self._emit(topic, message, protocol.QOS.get(protocol.vehicle_of(topic)[1], 1))

    def run(
        self,
        realtime_factor: float = 1.0,
        *,
        tick: float = 0.1,
        duration: float | None = None,
        on_tick: Callable[[SimFleet], None] | None = None,
    ) -> None:
        """Step in real time, ``realtime_factor`` simulated seconds per real second, until :meth:`stop`
        is called or ``duration`` simulated seconds have passed."""
        if realtime_factor <= 0:
            raise ConfigError(f"speed-up {realtime_factor}: must be > 0")
        end = None if duration is None else self.t + duration
        last = time.monotonic()
        while not self._stop.is_set() and (end is None or self.t < end):
            self._stop.wait(tick)
            now = time.monotonic()
            dt = (now - last) * realtime_factor
            last = now
            if end is not None:
                dt = min(dt, end - self.t)
            self.step(dt)
            if on_tick is not None:
                on_tick(self)

    def stop(self) -> None:
        """Make :meth:`run` return after its current step (thread-safe)."""
        self._stop.set()

    def recharge(self) -> None:
        """Recover and recharge every vehicle between missions (as a crew does at sea): full battery,
        no longer returning at its reserve, battery warnings armed again. Tasks and positions stay."""
        for vehicle in self.vehicles.values():
            vehicle.battery = 100.0
            vehicle.returning = False
            vehicle.reserve_notice = None
        self._warned = {key for key in self._warned if not key[1].startswith("battery")}

    def close(self) -> None:
        """Unsubscribe from the transport."""
        for sub in self._subs:
            self.transport.unsubscribe(sub)
        self._subs.clear()

    # --- the log -------------------------------------------------------------------------------

    def tasks_received(self, codename: str) -> list[str]:
        """Task IRIs received by ``codename``, in arrival order (duplicates included, refused excluded)."""
        out: list[str] = []
        topic = protocol.tasks_topic(codename)
        for entry in self.log:
            if entry.direction == "in" and entry.topic == topic and isinstance(entry.payload, Mapping):
                if "tasks" in entry.payload:
                    out += [t["task"] for t in entry.payload["tasks"]]
                else:
                    out.append(entry.payload["task"])
        return out

    def sent(self, pattern: str = "#") -> list[LogEntry]:
        """Messages sent, whose topic matches ``pattern``."""
        return [e for e in self.log if e.direction == "out" and topic_matches(pattern, e.topic)]
