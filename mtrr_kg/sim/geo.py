"""Local flat-earth coordinates for the simulator: metres east/north of an origin.

An equirectangular projection about the origin's latitude: within a few kilometres (a trial area)
its error is far below a vehicle's navigation error. WKT coordinates are ``lon lat`` (CRS84 order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_371_000.0


@dataclass(frozen=True)
class LocalFrame:
    """Converts between (lat, lon) degrees and (east, north) metres about ``(lat0, lon0)``."""

    lat0: float
    lon0: float

    def to_local(self, lat: float, lon: float) -> tuple[float, float]:
        """(east, north) in metres of a point given in degrees."""
        k = math.pi / 180 * EARTH_RADIUS_M
        return (lon - self.lon0) * k * math.cos(math.radians(self.lat0)), (lat - self.lat0) * k

    def to_geo(self, east: float, north: float) -> tuple[float, float]:
        """(lat, lon) in degrees of a point given in local metres."""
        k = math.pi / 180 * EARTH_RADIUS_M
        return self.lat0 + north / k, self.lon0 + east / (k * math.cos(math.radians(self.lat0)))


def heading_deg(de: float, dn: float) -> float:
    """Compass heading (0 = north, clockwise, in [0, 360)) of a displacement (east, north)."""
    return math.degrees(math.atan2(de, dn)) % 360.0
