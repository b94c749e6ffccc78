"""Coordinates as the planning tools write them: degree-minute-second strings and metric offsets.

Neptus writes a latitude as ``41N11'4.882484644516627''`` (degrees, hemisphere, minutes, seconds)
and may displace a point by offsets in metres; QGroundControl writes decimal degrees. Offsets and
survey rows are laid out on a local tangent plane (a sphere of the WGS 84 equatorial radius): over
the few hundred metres of a maneuver the error against the ellipsoid is below a decimetre.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

__all__ = [
    "EARTH_RADIUS_M",
    "Position",
    "bearing_deg",
    "displace",
    "distance_m",
    "format_dms",
    "offsets",
    "parse_angle",
]

#: WGS 84 equatorial radius (m).
EARTH_RADIUS_M = 6378137.0

_DMS = re.compile(
    r"""^\s*(?P<deg>\d+(?:\.\d+)?)\s*(?P<hem>[NSEWnsew])\s*
        (?P<min>\d+(?:\.\d+)?)\s*'\s*
        (?P<sec>\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)\s*(?:''|")\s*$""",
    re.VERBOSE,
)
_DECIMAL = re.compile(r"^\s*[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?\s*$")


@dataclass(frozen=True)
class Position:
    """A WGS 84 position in decimal degrees."""

    lat: float
    lon: float

    def wkt(self) -> str:
        """``POINT(lon lat)``, shortest round-tripping decimals."""
        return f"POINT({_num(self.lon)} {_num(self.lat)})"


def _num(value: float) -> str:
    text = repr(float(value))
    return "0" if text in ("0.0", "-0.0") else text


def parse_angle(text: str, axis: str) -> float:
    """A latitude (``axis="lat"``) or longitude (``"lon"``) in decimal degrees.

    Accepts Neptus' degree-minute-second form (``41N11'4.88''``, ``8W42'21.9''``) and plain decimal
    degrees. Raises ValueError with a sentence saying what is wrong (the caller adds where).
    """
    if axis not in ("lat", "lon"):
        raise ValueError(f"unknown axis {axis!r}")
    limit = 90.0 if axis == "lat" else 180.0
    name = "latitude" if axis == "lat" else "longitude"
    match = _DMS.match(text)
    if match:
        hem = match["hem"].upper()
        if (axis == "lat") != (hem in "NS"):
            raise ValueError(
                f"{name} {text!r} has hemisphere {hem}, expected {'N or S' if axis == 'lat' else 'E or W'}"
            )
        minutes, seconds = float(match["min"]), float(match["sec"])
        if minutes >= 60 or seconds >= 60:
            raise ValueError(f"{name} {text!r}: minutes and seconds must be below 60")
        value = float(match["deg"]) + minutes / 60 + seconds / 3600
        if hem in "SW":
            value = -value
    elif _DECIMAL.match(text):
        value = float(text)
    else:
        raise ValueError(
            f"{name} {text!r} is neither degrees-minutes-seconds (like 41N11'4.88'') nor decimal degrees"
        )
    if not math.isfinite(value) or abs(value) > limit:
        raise ValueError(f"{name} {text!r} is outside ±{limit:g}°")
    return value


def format_dms(value: float, axis: str) -> str:
    """``value`` degrees as Neptus writes them (``41N11'4.88248''``); inverse of :func:`parse_angle`."""
    if axis == "lat":
        hem = "N" if value >= 0 else "S"
    elif axis == "lon":
        hem = "E" if value >= 0 else "W"
    else:
        raise ValueError(f"unknown axis {axis!r}")
    rest = abs(value)
    degrees = math.floor(rest)
    rest = (rest - degrees) * 60
    minutes = math.floor(rest)
    seconds = (rest - minutes) * 60
    # Float noise can carry the seconds to 60: fold them back so the text stays valid DMS.
    if seconds >= 60:
        seconds = 0.0
        minutes += 1
    if minutes >= 60:
        minutes = 0
        degrees += 1
    return f"{degrees}{hem}{minutes}'{seconds!r}''"


def displace(origin: Position, north_m: float, east_m: float) -> Position:
    """The position ``north_m`` metres north and ``east_m`` metres east of ``origin``."""
    lat = origin.lat + math.degrees(north_m / EARTH_RADIUS_M)
    lon = origin.lon + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(origin.lat))))
    return Position(lat, lon)


def offsets(origin: Position, to: Position) -> tuple[float, float]:
    """(north, east) metres from ``origin`` to ``to`` on the local plane; inverse of :func:`displace`."""
    north = math.radians(to.lat - origin.lat) * EARTH_RADIUS_M
    east = math.radians(to.lon - origin.lon) * EARTH_RADIUS_M * math.cos(math.radians(origin.lat))
    return north, east


def distance_m(a: Position, b: Position) -> float:
    """Distance in metres on the local plane (good for the few hundred metres of a maneuver)."""
    north, east = offsets(a, b)
    return math.hypot(north, east)


def bearing_deg(a: Position, b: Position) -> float:
    """Bearing from ``a`` to ``b`` in degrees clockwise from north, in [0, 360)."""
    north, east = offsets(a, b)
    return math.degrees(math.atan2(east, north)) % 360.0
