"""MAVLink telemetry → the manager's state vector (docs/bridges.md, "Telemetry → state vector").

:class:`Telemetry` keeps the latest value of each field from the messages it is fed and builds a
:class:`~mtrr_kg.model.StateVector` from them:

- lat, lon: GLOBAL_POSITION_INT lat, lon (degE7);
- depth: for an AUV −GLOBAL_POSITION_INT.relative_alt (mm), or with ``depth_source="pressure"``
  SCALED_PRESSURE(2).press_abs (hPa) above the surface pressure, in the configured fluid; a USV: 0;
- altitude (above the seabed): DISTANCE_SENSOR pointing down (MAV_SENSOR_ROTATION_PITCH_270), cm;
  else 0;
- speed: GLOBAL_POSITION_INT √(vx² + vy²) (cm/s); else VFR_HUD.groundspeed;
- heading: GLOBAL_POSITION_INT.hdg (cdeg) unless unknown (65535); else VFR_HUD.heading; else
  ATTITUDE.yaw;
- battery: BATTERY_STATUS.battery_remaining (battery 0); else SYS_STATUS.battery_remaining; −1 is
  unknown and left out.

No state vector exists before the first GLOBAL_POSITION_INT: the bridge never invents a position.
Values are clamped to the protocol's ranges (a NaN or infinite value is ignored), so a state vector
the bridge sends always passes the manager's schema.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from mtrr_kg.model import StateVector

G = 9.80665
UNKNOWN_HEADING = 65535
SENSOR_DOWN = 25  # MAV_SENSOR_ROTATION_PITCH_270

#: Message types the mapping reads.
TELEMETRY_TYPES = frozenset(
    {
        "GLOBAL_POSITION_INT",
        "VFR_HUD",
        "ATTITUDE",
        "BATTERY_STATUS",
        "SYS_STATUS",
        "SCALED_PRESSURE",
        "SCALED_PRESSURE2",
        "DISTANCE_SENSOR",
    }
)


def _finite(value: Any) -> float | None:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@dataclass
class Telemetry:
    """The latest telemetry of one vehicle of class ``kind`` (``AUV`` or ``USV``)."""

    kind: str = "USV"
    depth_source: str = "altitude"
    fluid_density: float = 1025.0
    surface_pressure_hpa: float = 1013.25
    lat: float | None = None
    lon: float | None = None
    relative_alt: float | None = None  # metres, up positive
    velocity_speed: float | None = None
    hud_speed: float | None = None
    position_heading: float | None = None
    hud_heading: float | None = None
    yaw_heading: float | None = None
    battery_status: float | None = None
    sys_battery: float | None = None
    pressure_depth: float | None = None
    seabed_altitude: float | None = None

    def update(self, msg: Any) -> bool:
        """Take one message; True when it was a position (GLOBAL_POSITION_INT)."""
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            lat, lon = _finite(msg.lat), _finite(msg.lon)
            if lat is None or lon is None or abs(lat) > 90e7 or abs(lon) > 180e7:
                return False
            self.lat, self.lon = lat / 1e7, lon / 1e7
            self.relative_alt = msg.relative_alt / 1000.0
            self.velocity_speed = math.hypot(msg.vx, msg.vy) / 100.0
            self.position_heading = None if msg.hdg == UNKNOWN_HEADING else msg.hdg / 100.0
            return True
        if kind == "VFR_HUD":
            self.hud_speed = _finite(msg.groundspeed)
            self.hud_heading = _finite(msg.heading)
        elif kind == "ATTITUDE":
            yaw = _finite(msg.yaw)
            self.yaw_heading = None if yaw is None else math.degrees(yaw) % 360.0
        elif kind == "BATTERY_STATUS":
            if msg.id == 0:
                self.battery_status = None if msg.battery_remaining < 0 else float(msg.battery_remaining)
        elif kind == "SYS_STATUS":
            self.sys_battery = None if msg.battery_remaining < 0 else float(msg.battery_remaining)
        elif kind in ("SCALED_PRESSURE", "SCALED_PRESSURE2"):
            press = _finite(msg.press_abs)
            if press is not None:
                pascal = (press - self.surface_pressure_hpa) * 100.0
                self.pressure_depth = pascal / (self.fluid_density * G)
        elif kind == "DISTANCE_SENSOR" and msg.orientation == SENSOR_DOWN:
            self.seabed_altitude = msg.current_distance / 100.0
        return False

    @property
    def has_position(self) -> bool:
        return self.lat is not None and self.lon is not None

    def depth(self) -> float:
        if self.kind == "USV":
            return 0.0
        if self.depth_source == "pressure" and self.pressure_depth is not None:
            return self.pressure_depth
        return -(self.relative_alt or 0.0)

    def state_vector(self, codename: str, time: datetime, msg_id: str) -> StateVector | None:
        """The state vector now, or None before the first position."""
        if self.lat is None or self.lon is None:
            return None
        speed = self.velocity_speed if self.velocity_speed is not None else (self.hud_speed or 0.0)
        heading = next(
            (h for h in (self.position_heading, self.hud_heading, self.yaw_heading) if h is not None), 0.0
        )
        battery = self.battery_status if self.battery_status is not None else self.sys_battery
        return StateVector(
            vehicle=codename,
            time=time,
            lat=_clamp(self.lat, -90.0, 90.0),
            lon=_clamp(self.lon, -180.0, 180.0),
            depth=round(_clamp(self.depth(), -50.0, 11000.0), 3),
            altitude=round(_clamp(self.seabed_altitude or 0.0, -50.0, 100000.0), 3),
            speed=round(_clamp(speed, 0.0, 100.0), 3),
            heading=round(heading % 360.0, 2) % 360.0,
            msg_id=msg_id,
            battery=None if battery is None else _clamp(battery, 0.0, 100.0),
        )
