"""A simulated vehicle that speaks MAVLink, to test the bridge against (docs/simulator.md, docs/bridges.md).

:class:`MavlinkVehicle` is the vehicle side of the MAVLink microservices the bridge uses, as a pure
state machine fed messages and time:

- HEARTBEAT (MAV_TYPE_SURFACE_BOAT for a USV, MAV_TYPE_SUBMARINE for an AUV; MAV_AUTOPILOT_GENERIC,
  so mission item 0 is the first item), GLOBAL_POSITION_INT, SYS_STATUS, BATTERY_STATUS, VFR_HUD,
  MISSION_CURRENT (with ``total`` and ``mission_state``), SCALED_PRESSURE for an AUV;
- the mission upload, receiving side: MISSION_COUNT → MISSION_REQUEST_INT per item (re-requested
  after ``request_timeout`` without an answer, 5 times) → MISSION_ACK; a repeated last item after the
  ACK gets the ACK again;
- COMMAND_LONG with COMMAND_ACK: MAV_CMD_MISSION_START, MAV_CMD_DO_PAUSE_CONTINUE,
  MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_DO_CHANGE_SPEED (others: MAV_RESULT_UNSUPPORTED);
- kinematics through the items: straight to each NAV_WAYPOINT at the current speed, NAV_LOITER_TIME
  holds ``param1`` seconds once there, DO_CHANGE_SPEED sets the speed; an AUV dives to −z at 0.5 m/s.
  MISSION_ITEM_REACHED at each NAV item reached.

Failure injection (:class:`MavlinkFaults`): ``lose_items`` (item seqs whose first MISSION_ITEM_INT of
each upload is dropped, as a lossy radio would), ``reject_uploads`` (upload number → the
MAV_MISSION_RESULT its MISSION_ACK carries instead of MAV_MISSION_ACCEPTED), ``refuse_start``
(MAV_CMD_MISSION_START answered MAV_RESULT_DENIED).

:class:`MavlinkVehicleRunner` runs one over a pymavlink link (``udpout:127.0.0.1:14550`` towards a
bridge listening with ``udpin:``), in real time for the protocol and sped up for the motion.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2
from rdflib import Graph, URIRef

from mtrr_kg.bridge.items import MissionItem, item_of_message
from mtrr_kg.model import Vehicle
from mtrr_kg.sim.geo import LocalFrame, heading_deg

VERTICAL_SPEED = 0.5
CRUISE_SPEED = {"AUV": 1.5, "USV": 2.5}
HOTEL_DRAIN = 0.01  # % per simulated second
REQUEST_RETRIES = 5


@dataclass(frozen=True)
class MavlinkFaults:
    lose_items: frozenset[int] = frozenset()
    reject_uploads: Mapping[int, int] = field(default_factory=dict)
    refuse_start: bool = False


@dataclass
class _Receiving:
    count: int
    gcs: tuple[int, int]
    items: list[MissionItem | None]
    expected: int = 0
    deadline: float = 0.0
    retries: int = 0
    lost: set[int] = field(default_factory=set)


class MavlinkVehicle:
    """A USV or AUV at ``home`` (lat, lon), MAVLink system ``system_id``."""

    def __init__(
        self,
        system_id: int,
        kind: str,
        home: tuple[float, float],
        *,
        faults: MavlinkFaults | None = None,
        request_timeout: float = 0.5,
        codename: str = "",
    ) -> None:
        self.codename = codename or f"MAVLINK{system_id}"
        self.system_id = system_id
        self.kind = kind
        self.frame = LocalFrame(*home)
        self.faults = faults or MavlinkFaults()
        self.request_timeout = request_timeout
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.east = self.north = self.depth = 0.0
        self.heading = self.speed = 0.0
        self.cruise = CRUISE_SPEED.get(kind, 1.5)
        self.battery = 100.0
        self.mission: list[MissionItem] = []
        self.current = 0
        self.state = mavlink2.MISSION_STATE_NO_MISSION
        self.paused = False
        self.returning = False
        self.hold_left: float | None = None
        #: Upload transactions begun (a repeated MISSION_COUNT of the same transaction is not one).
        self.uploads = 0
        self.boot = time.monotonic()
        self._rx: _Receiving | None = None
        self._last_count = 0
        #: Every message received, by type (tests check what the bridge sent).
        self.received: dict[str, int] = {}

    # --- position --------------------------------------------------------------------------------

    @property
    def lat_lon(self) -> tuple[float, float]:
        return self.frame.to_geo(self.east, self.north)

    # --- messages in -----------------------------------------------------------------------------

    def handle(self, msg: Any, now: float) -> list[Any]:
        """One message from the ground (the bridge); returns the answers."""
        kind = msg.get_type()
        self.received[kind] = self.received.get(kind, 0) + 1
        if kind == "BAD_DATA" or getattr(msg, "target_system", self.system_id) not in (0, self.system_id):
            return []
        gcs = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "MISSION_COUNT" and msg.mission_type == mavlink2.MAV_MISSION_TYPE_MISSION:
            return self._count(int(msg.count), gcs, now)
        if kind == "MISSION_ITEM_INT" and msg.mission_type == mavlink2.MAV_MISSION_TYPE_MISSION:
            return self._item(msg, gcs, now)
        if kind == "COMMAND_LONG":
            return [self._command(msg, gcs)]
        return []

    def _count(self, count: int, gcs: tuple[int, int], now: float) -> list[Any]:
        if count == 0:
            self.mission, self.state = [], mavlink2.MISSION_STATE_NO_MISSION
            return [self.mav.mission_ack_encode(*gcs, mavlink2.MAV_MISSION_ACCEPTED, 0)]
        rx = self._rx
        if rx is not None and rx.count == count and rx.gcs == gcs and rx.expected == 0:
            return [self._request(now)]  # a repeated MISSION_COUNT: our request was lost
        self.uploads += 1
        self._rx = _Receiving(count, gcs, [None] * count)
        return [self._request(now)]

    def _request(self, now: float) -> Any:
        rx = self._rx
        assert rx is not None
        rx.deadline = now + self.request_timeout
        return self.mav.mission_request_int_encode(*rx.gcs, rx.expected, mavlink2.MAV_MISSION_TYPE_MISSION)

    def _item(self, msg: Any, gcs: tuple[int, int], now: float) -> list[Any]:
        rx = self._rx
        seq = int(msg.seq)
        if rx is None:
            if seq == self._last_count - 1:  # our ACK was lost: the ground repeats the last item
                return [self.mav.mission_ack_encode(*gcs, mavlink2.MAV_MISSION_ACCEPTED, 0)]
            return []
        if seq != rx.expected:
            return [self._request(now)]
        if seq in self.faults.lose_items and seq not in rx.lost:
            rx.lost.add(seq)  # "lost on the radio": no answer; the timeout re-requests it
            return []
        rx.items[seq] = item_of_message(msg)
        rx.expected += 1
        rx.retries = 0
        if rx.expected < rx.count:
            return [self._request(now)]
        self._rx = None
        self._last_count = rx.count
        error = self.faults.reject_uploads.get(self.uploads)
        if error is not None:
            return [self.mav.mission_ack_encode(*gcs, error, 0)]
        self.mission = [i for i in rx.items if i is not None]
        self.current, self.state = 0, mavlink2.MISSION_STATE_NOT_STARTED
        self.hold_left = None
        return [self.mav.mission_ack_encode(*gcs, mavlink2.MAV_MISSION_ACCEPTED, 0)]

    def _command(self, msg: Any, gcs: tuple[int, int]) -> Any:
        cmd = int(msg.command)
        result = mavlink2.MAV_RESULT_ACCEPTED
        if cmd == mavlink2.MAV_CMD_MISSION_START:
            first = int(msg.param1) if 0 <= msg.param1 < len(self.mission) else 0
            if not self.mission or self.faults.refuse_start:
                result = mavlink2.MAV_RESULT_DENIED
            else:
                self.current, self.state = first, mavlink2.MISSION_STATE_ACTIVE
                self.paused = self.returning = False
                self.hold_left = None
        elif cmd == mavlink2.MAV_CMD_DO_PAUSE_CONTINUE:
            self.paused = msg.param1 == 0
            if self.state in (mavlink2.MISSION_STATE_ACTIVE, mavlink2.MISSION_STATE_PAUSED):
                self.state = mavlink2.MISSION_STATE_PAUSED if self.paused else mavlink2.MISSION_STATE_ACTIVE
        elif cmd == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.returning, self.paused = True, False
            if self.state == mavlink2.MISSION_STATE_ACTIVE:
                self.state = mavlink2.MISSION_STATE_PAUSED
        elif cmd == mavlink2.MAV_CMD_DO_CHANGE_SPEED:
            if msg.param2 > 0:
                self.cruise = float(msg.param2)
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        return self.mav.command_ack_encode(cmd, result, 0, 0, gcs[0], gcs[1])

    def tick(self, now: float) -> list[Any]:
        """Protocol time: re-request an item whose MISSION_ITEM_INT did not come."""
        rx = self._rx
        if rx is None or now < rx.deadline:
            return []
        if rx.retries >= REQUEST_RETRIES:
            self._rx = None
            return [self.mav.mission_ack_encode(*rx.gcs, mavlink2.MAV_MISSION_OPERATION_CANCELLED, 0)]
        rx.retries += 1
        return [self._request(now)]

    # --- motion ----------------------------------------------------------------------------------

    def advance(self, dt: float) -> list[Any]:
        """Move on by ``dt`` simulated seconds; returns MISSION_CURRENT / MISSION_ITEM_REACHED."""
        out: list[Any] = []
        self.battery = max(0.0, self.battery - HOTEL_DRAIN * dt)
        if self.returning:
            if self._move_to(0.0, 0.0, 0.0, dt) is not None:
                self.speed = 0.0
            return out
        if self.state != mavlink2.MISSION_STATE_ACTIVE or self.paused:
            self.speed = 0.0
            return out
        budget = dt
        while budget > 1e-9 and self.current < len(self.mission):
            item = self.mission[self.current]
            if not item.is_nav:
                if item.command == mavlink2.MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0:
                    self.cruise = item.param2
                self._next(out)
                continue
            east, north = self._target(item)
            left = self._move_to(east, north, max(0.0, -item.z) if self.kind == "AUV" else 0.0, budget)
            if left is None:
                break
            budget = left
            if item.command == mavlink2.MAV_CMD_NAV_LOITER_TIME:
                if self.hold_left is None:
                    self.hold_left = max(0.0, item.param1)
                held = min(self.hold_left, budget)
                self.hold_left -= held
                budget -= held
                if self.hold_left > 1e-9:
                    break
                self.hold_left = None
            out.append(self.mav.mission_item_reached_encode(self.current))
            self._next(out)
        return out

    def _next(self, out: list[Any]) -> None:
        if self.current + 1 >= len(self.mission):
            self.state = mavlink2.MISSION_STATE_COMPLETE
            self.speed = 0.0
            self.current = len(self.mission) - 1
            out.append(self.mission_current())
            self.current = len(self.mission)  # past the end: nothing left to execute
            return
        self.current += 1
        out.append(self.mission_current())

    def _target(self, item: MissionItem) -> tuple[float, float]:
        if item.lat == 0 and item.lon == 0:
            return self.east, self.north  # "here", as ArduPilot reads a zero position
        return self.frame.to_local(item.lat, item.lon)

    def _move_to(self, east: float, north: float, depth: float, dt: float) -> float | None:
        """Move toward the point for at most ``dt`` s: the time left once there, None if not there."""
        dz = depth - self.depth
        self.depth += max(-VERTICAL_SPEED * dt, min(VERTICAL_SPEED * dt, dz))
        de, dn = east - self.east, north - self.north
        dist = math.hypot(de, dn)
        if dist > 1e-9:
            self.heading = heading_deg(de, dn)
        step = self.cruise * dt
        if dist > step:
            self.east += de / dist * step
            self.north += dn / dist * step
            self.speed = self.cruise
            return None
        self.east, self.north = east, north
        self.speed = dist / dt if dt > 0 else 0.0
        if abs(self.depth - depth) > 0.01:
            return None
        return max(0.0, dt - (dist / self.cruise if self.cruise > 0 else dt))

    # --- telemetry -------------------------------------------------------------------------------

    def mission_current(self) -> Any:
        seq = min(self.current, max(len(self.mission) - 1, 0))
        return self.mav.mission_current_encode(seq, len(self.mission), self.state, 0)

    def heartbeat(self) -> Any:
        mav_type = mavlink2.MAV_TYPE_SUBMARINE if self.kind == "AUV" else mavlink2.MAV_TYPE_SURFACE_BOAT
        mode = mavlink2.MAV_MODE_FLAG_AUTO_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        return self.mav.heartbeat_encode(
            mav_type, mavlink2.MAV_AUTOPILOT_GENERIC, mode, 0, mavlink2.MAV_STATE_ACTIVE
        )

    def telemetry(self, now: float) -> list[Any]:
        """Position, speed, heading, battery and mission progress now."""
        lat, lon = self.lat_lon
        boot_ms = int((now - self.boot) * 1000) % 2**32
        rad = math.radians(self.heading)
        vx, vy = self.speed * math.cos(rad) * 100, self.speed * math.sin(rad) * 100  # north, east cm/s
        battery = round(self.battery)
        out = [
            self.mav.global_position_int_encode(
                boot_ms,
                round(lat * 1e7),
                round(lon * 1e7),
                round(-self.depth * 1000),
                round(-self.depth * 1000),
                round(vx),
                round(vy),
                0,
                round(self.heading * 100) % 36000,
            ),
            self.mav.vfr_hud_encode(0.0, self.speed, round(self.heading) % 360, 0, -self.depth, 0.0),
            self.mav.sys_status_encode(0, 0, 0, 0, 12000, -1, battery, 0, 0, 0, 0, 0, 0),
            self.mav.battery_status_encode(0, 0, 0, 32767, [65535] * 10, -1, -1, -1, battery),
            self.mission_current(),
        ]
        if self.kind == "AUV":
            press = 1013.25 + self.depth * 1025.0 * 9.80665 / 100.0
            out.append(self.mav.scaled_pressure_encode(boot_ms, press, 0.0, 1500))
        return out


class MavlinkVehicleRunner:
    """Runs ``vehicle`` on ``link``: protocol in real time, motion ``speedup`` times faster."""

    def __init__(
        self, vehicle: MavlinkVehicle, link: Any, *, speedup: float = 1.0, rate_hz: float = 2.0
    ) -> None:
        self.vehicle = vehicle
        self.link = link
        self.speedup = speedup
        self.rate_hz = rate_hz
        self.sent = 0
        self._stop = threading.Event()

    def _send(self, msgs: list[Any]) -> None:
        for m in msgs:
            try:
                self.link.mav.send(m)
                self.sent += 1
            except OSError:
                pass  # nobody listening yet (UDP): the next one may get through

    def run(self, duration: float | None = None) -> None:
        """Until :meth:`stop` or ``duration`` real seconds."""
        v = self.vehicle
        start = last = time.monotonic()
        next_beat = next_telemetry = start
        while not self._stop.is_set() and (duration is None or last - start < duration):
            if self.link.select(0.005):
                for _ in range(100):
                    try:
                        msg = self.link.recv_msg()
                    except Exception:  # garbage on the simulator's port is not its problem
                        continue
                    if msg is None:
                        break
                    self._send(v.handle(msg, time.monotonic()))
            now = time.monotonic()
            self._send(v.tick(now))
            self._send(v.advance((now - last) * self.speedup))
            last = now
            if now >= next_beat:
                self._send([v.heartbeat()])
                next_beat = now + 1.0
            if self.rate_hz > 0 and now >= next_telemetry:
                self._send(v.telemetry(now))
                next_telemetry = now + 1.0 / self.rate_hz
        self.link.close()

    def stop(self) -> None:
        self._stop.set()


def parse_rejects(values: tuple[str, ...]) -> dict[int, int]:
    """``N[:RESULT]`` items → {upload number: MAV_MISSION_RESULT}; ConfigError naming the bad item.

    RESULT is a MAV_MISSION_RESULT name (``MAV_MISSION_NO_SPACE``, or just ``NO_SPACE``); the default
    is MAV_MISSION_ERROR.
    """
    from mtrr_kg.errors import ConfigError

    names = {e.name: v for v, e in mavlink2.enums["MAV_MISSION_RESULT"].items()}
    out: dict[int, int] = {}
    for item in values:
        number, _, name = item.partition(":")
        result = mavlink2.MAV_MISSION_ERROR
        if name:
            key = name if name.startswith("MAV_MISSION_") else f"MAV_MISSION_{name}"
            if key not in names or names[key] == mavlink2.MAV_MISSION_ACCEPTED:
                raise ConfigError(
                    f"--mavlink-reject-upload {item!r}: {name!r} is not a MAV_MISSION_RESULT error"
                )
            result = names[key]
        try:
            n = int(number)
            if n < 1:
                raise ValueError
        except ValueError:
            raise ConfigError(
                f"--mavlink-reject-upload {item!r}: expected N[:RESULT], N the upload number from 1"
            ) from None
        out[n] = result
    return out


def parse_specs(values: tuple[str, ...], vehicles: Iterable[Vehicle], fleet_file: object) -> dict[str, str]:
    """``CODENAME=URL`` items → {codename: URL}; ConfigError for a bad item or an unknown codename."""
    from mtrr_kg.errors import ConfigError

    known = {v.codename for v in vehicles}
    out: dict[str, str] = {}
    for item in values:
        codename, sep, url = item.partition("=")
        if not sep or not codename or not url:
            raise ConfigError(f"--mavlink {item!r}: expected CODENAME=URL, e.g. BOAT=udpout:127.0.0.1:14550")
        if codename not in known:
            raise ConfigError(f"--mavlink {item!r}: no vehicle with codename {codename!r} in {fleet_file}")
        out[codename] = url
    return out


def start_for_fleet(
    specs: Mapping[str, str],
    vehicles: Iterable[Vehicle],
    graph: Graph,
    faults: MavlinkFaults,
    *,
    speedup: float,
    rate_hz: float = 2.0,
) -> list[tuple[MavlinkVehicleRunner, threading.Thread]]:
    """Start the fleet's vehicles named in ``specs`` as MAVLink vehicles, each on its own thread.

    System ids come from ``mtrr:mavlinkSystemId`` (else 1, 2, … in codename order); a vehicle starts
    20 m east of the previous one from the trial's reference point, as in :class:`SimFleet`.
    """
    from mtrr_kg import vocab
    from mtrr_kg.bridge.runner import open_link
    from mtrr_kg.errors import ConfigError
    from mtrr_kg.sim.fleet import HOME

    frame = LocalFrame(*HOME)
    out = []
    for i, v in enumerate(vehicles):
        if v.codename not in specs:
            continue
        ids = [str(x) for x in graph.objects(URIRef(v.iri), vocab.mavlinkSystemId)]
        try:
            system_id = int(ids[0]) if ids else i + 1
        except ValueError:
            raise ConfigError(
                f"vehicle {v.codename}: mtrr:mavlinkSystemId {ids[0]!r} is not an integer"
            ) from None
        home = frame.to_geo(20.0 * i, 0.0)
        vehicle = MavlinkVehicle(system_id, v.kind, home, faults=faults, codename=v.codename)
        link = open_link(specs[v.codename], source_system=system_id, source_component=1)
        runner = MavlinkVehicleRunner(vehicle, link, speedup=speedup, rate_hz=rate_hz)
        thread = threading.Thread(target=runner.run, name=f"mavlink-sim-{v.codename}", daemon=True)
        thread.start()
        out.append((runner, thread))
    return out
