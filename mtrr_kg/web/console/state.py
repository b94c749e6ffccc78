"""The console's state model: fleet, missions, tasks, alerts and proposals, as the operator sees them.

:class:`ConsoleState` is fed by the manager's observer hooks (notifications, committed state vectors,
changed task states: :mod:`mtrr_kg.web.console.feed`) and never reads the stores. Each change is an
*event* with a number (``seq``, 1, 2, … without gaps within one run); the last :attr:`buffer` events
are kept in a ring, so a client that reconnects with the id of the last event it saw gets exactly the
events it missed (:meth:`ConsoleState.since`), or a snapshot when it is too far behind or comes from
an earlier run of the server (another ``epoch``). A snapshot carries the ``seq`` it is current to, so
the events after it continue with no gap and no duplicate.

The model is plain data behind one lock: a test feeds it events and reads the result, with no
threads, sockets or manager.
"""

from __future__ import annotations

import itertools
import json
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import msgspec

from mtrr_kg.model import Notification, StateVector

#: Notification kinds an operator is asked to acknowledge, by severity (the rest is information).
CRITICAL_KINDS = frozenset(
    {
        "mission_failed",
        "task_failed",
        "vehicle_unreachable",
        "reassignment_impossible",
        "vehicle_plan_aborted",
    }
)
WARNING_KINDS = frozenset(
    {
        "event_inferred",
        "vehicle_stale",
        "message_refused",
        "report_refused",
        "limit_exceeded",
        "reassignment_proposed",
        "reassignment_waiting",
        "task_aborted",
        "mission_refused",
        "vehicle_dropped",
    }
)

#: Event types pushed to clients (docs/console.md, "Push protocol").
EVENT_TYPES = ("snapshot", "vehicle", "fleet", "mission", "alert", "ack", "command")


def severity(n: Notification) -> str:
    """``critical``, ``warning`` or ``info`` for a notification (a vehicle's own event keeps its own)."""
    if n.kind == "vehicle_event":
        value = str(n.detail.get("severity", "info"))
        return value if value in ("info", "warning", "critical") else "info"
    if n.kind == "event_inferred" and n.detail.get("class") == "LostContact":
        return "critical"
    if n.kind in CRITICAL_KINDS:
        return "critical"
    return "warning" if n.kind in WARNING_KINDS else "info"


@dataclass(frozen=True)
class Event:
    """One numbered change; ``data`` is its JSON text and ``wire`` the whole SSE message (``id``,
    ``event``, ``data`` lines), both made once and sent as they are to every client."""

    seq: int
    type: str
    data: str
    wire: bytes


class ConsoleState:
    """What every console shows, and the numbered events that changed it.

    Args:
        buffer: events kept for replay to reconnecting clients (older ones: a snapshot instead).
        trail_seconds: how much of each vehicle's track the map shows (and a snapshot carries).
        trail_points: at most this many points per vehicle's trail.
        alerts: notifications kept (the newest; acknowledged or not).
        epoch: names this run of the server; event ids are ``EPOCH:SEQ`` (random when not given).
        clock: wall-clock seconds; stamps when the console took each vector (``seen``), so a client
            can tell the intake's share of the delay from the push's.
    """

    def __init__(
        self,
        *,
        buffer: int = 4096,
        trail_seconds: float = 600.0,
        trail_points: int = 600,
        alerts: int = 500,
        epoch: str | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.epoch = epoch or secrets.token_hex(4)
        self._clock = clock
        self.buffer = buffer
        self.trail_seconds = trail_seconds
        self.trail_points = trail_points
        self._lock = threading.Lock()
        self._seq = 0
        self._ring: deque[Event] = deque(maxlen=buffer)
        self._fleet: dict[str, dict[str, Any]] = {}  # codename → registry row
        self._positions: dict[str, dict[str, Any]] = {}  # codename → last state vector
        self._trails: dict[str, deque[tuple[float, float, float]]] = {}  # codename → (t, lat, lon)
        self._missions: dict[str, dict[str, Any]] = {}  # mission id → view (mission_view)
        self._alerts: deque[dict[str, Any]] = deque(maxlen=alerts)
        self._alert_ids = itertools.count(1)
        self._candidates: dict[tuple[str, str], list[dict[str, Any]]] = {}
        self._listeners: list[Callable[[], None]] = []

    # ------------------------------------------------------------------ subscribers
    def listen(self, callback: Callable[[], None]) -> None:
        """Call ``callback()`` (no arguments, outside the lock) after each new event."""
        self._listeners.append(callback)

    def _emit(self, type_: str, data: Mapping[str, Any], text: str | None = None) -> Event:
        # Called with the lock held: numbering and buffering are one step, so no event is numbered
        # out of order or lost between the two. ``text``: ``data`` already encoded (one line).
        self._seq += 1
        if text is None:
            text = json.dumps(data, separators=(",", ":"), default=str)  # one line: JSON escapes newlines
        wire = f"id: {self.epoch}:{self._seq}\nevent: {type_}\ndata: {text}\n\n".encode()
        event = Event(self._seq, type_, text, wire)
        self._ring.append(event)
        return event

    def _after(self, seq: int) -> list[Event] | None:
        # The ring holds consecutive numbers ending at self._seq: the events after seq are its tail.
        count = self._seq - seq
        if count <= 0:
            return []
        if count > len(self._ring):
            return None
        return list(itertools.islice(reversed(self._ring), count))[::-1]

    def _tell(self) -> None:
        for callback in self._listeners:
            callback()

    # ------------------------------------------------------------------ inputs
    def set_fleet(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """The registry as :meth:`MissionManager.fleet_list` gives it (replaces the previous rows)."""
        with self._lock:
            fleet = {str(r["codename"]): dict(r) for r in rows}
            if fleet == self._fleet:
                return
            self._fleet = fleet
            self._emit("fleet", {"vehicles": list(fleet.values())})
        self._tell()

    def set_mission(self, view: Mapping[str, Any]) -> None:
        """A mission's current view (:func:`mtrr_kg.web.console.feed.mission_view`); unchanged views
        make no event."""
        with self._lock:
            mission_id = str(view["mission"])
            full = dict(view)
            full["proposals"] = [
                {**p, "candidates": self._candidates.get((mission_id, str(p["vehicle"])), [])}
                for p in view.get("proposals", [])
            ]
            if self._missions.get(mission_id) == full:
                return
            self._missions[mission_id] = full
            self._emit("mission", full)
        self._tell()

    def add_vectors(self, vectors: Sequence[StateVector]) -> None:
        """Committed state vectors: each moves its vehicle (one ``vehicle`` event each)."""
        if not vectors:
            return
        seen = self._clock()
        with self._lock:
            for v in vectors:
                t = v.time.timestamp()
                last = self._positions.get(v.vehicle)
                if last is not None and last["t"] > t:
                    continue  # a late vector does not move the vehicle back
                pos = _position(v, t, seen)
                self._positions[v.vehicle] = pos
                trail = self._trails.setdefault(v.vehicle, deque(maxlen=self.trail_points))
                trail.append((t, v.lat, v.lon))
                while trail and trail[0][0] < t - self.trail_seconds:
                    trail.popleft()
                # msgspec: a position is strings, numbers and nulls only, and its encoder takes a
                # fifth of json.dumps's time, on the intake's thread (docs/performance.md, console).
                self._emit("vehicle", pos, _encode(pos).decode())
        self._tell()

    def add_notification(self, n: Notification) -> dict[str, Any]:
        """A manager notification: kept as an alert (acknowledgeable when warning or critical)."""
        with self._lock:
            if n.kind == "reassignment_proposed" and n.mission and n.vehicle:
                self._candidates[(n.mission, n.vehicle)] = list(n.detail.get("candidates", []))
            alert = {
                "id": next(self._alert_ids),
                "time": _iso(n.time),
                "kind": n.kind,
                "mission": n.mission,
                "vehicle": n.vehicle,
                "severity": severity(n),
                "detail": dict(n.detail),
                "acknowledged": None,
            }
            self._alerts.append(alert)
            self._emit("alert", alert)
        self._tell()
        return alert

    def acknowledge(self, alert_id: int, operator: str) -> dict[str, Any]:
        """Mark an alert acknowledged by ``operator``; KeyError when no such alert is kept."""
        with self._lock:
            for alert in self._alerts:
                if alert["id"] == alert_id:
                    if alert["acknowledged"] is None:
                        alert["acknowledged"] = operator
                        self._emit("ack", {"id": alert_id, "by": operator})
                    break
            else:
                raise KeyError(alert_id)
        self._tell()
        return dict(alert)

    def add_command(self, record: Mapping[str, Any]) -> None:
        """An operator command as audited (who, what, when, result), shown in every console."""
        with self._lock:
            self._emit("command", record)
        self._tell()

    # ------------------------------------------------------------------ outputs
    @property
    def seq(self) -> int:
        with self._lock:
            return self._seq

    def snapshot(self) -> dict[str, Any]:
        """Everything a console shows, current to event ``seq``."""
        with self._lock:
            return self._snapshot()

    def _snapshot(self) -> dict[str, Any]:
        return {
            "epoch": self.epoch,
            "seq": self._seq,
            "fleet": list(self._fleet.values()),
            "positions": list(self._positions.values()),
            "trails": {c: [[lat, lon] for _, lat, lon in t] for c, t in self._trails.items()},
            "missions": list(self._missions.values()),
            "alerts": list(self._alerts),
            "trail_seconds": self.trail_seconds,
        }

    def since(self, last_id: str | None) -> tuple[dict[str, Any] | None, list[Event]]:
        """What a client that saw event ``last_id`` (``EPOCH:SEQ``, or None) needs: (None, the events
        after it) when the ring still holds them all, else (a snapshot, the events after the snapshot
        — none, as the snapshot is taken under the same lock)."""
        with self._lock:
            after = _parse_id(last_id, self.epoch)
            if after is not None and after <= self._seq:
                events = self._after(after)
                if events is not None:
                    return None, events
            return self._snapshot(), []

    def events_after(self, seq: int) -> list[Event] | None:
        """Events numbered after ``seq``, or None when some of them left the ring already."""
        with self._lock:
            return self._after(seq)

    def event_id(self, seq: int) -> str:
        return f"{self.epoch}:{seq}"


def _parse_id(value: str | None, epoch: str) -> int | None:
    """The sequence number of an event id of this epoch, else None (absent, malformed, other run)."""
    if not value:
        return None
    got_epoch, _, number = value.strip().partition(":")
    if got_epoch != epoch or not number.isdigit():
        return None
    return int(number)


def _iso(t: datetime) -> str:
    return t.isoformat().replace("+00:00", "Z")


_encode = msgspec.json.Encoder().encode


def _position(v: StateVector, t: float, seen: float) -> dict[str, Any]:
    return {
        "vehicle": v.vehicle,
        "t": t,
        "seen": round(seen, 4),
        "time": _iso(v.time),
        "lat": v.lat,
        "lon": v.lon,
        "depth": v.depth,
        "altitude": v.altitude,
        "speed": v.speed,
        "heading": v.heading,
        "battery": v.battery,
    }
