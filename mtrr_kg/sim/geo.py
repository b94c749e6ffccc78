"""Local flat-earth coordinates for the simulator: metres east/north of an origin.

An equirectangular projection about the origin's latitude: within a few kilometres (a trial area)
its error is far below a vehicle's navigation error. WKT coordinates are ``lon lat`` (CRS84 order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shapely.geometry import LineString, Polygon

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


def lawn_mower(frame: LocalFrame, polygon: Polygon, spacing: float) -> list[tuple[float, float]]:
    """Lanes ``spacing`` metres apart across ``polygon`` (lon/lat), as local (east, north) waypoints.

    East-west lanes over the polygon's bounding box, clipped to the polygon, alternating direction;
    a polygon too small for one lane gives its centroid.
    """
    local = Polygon([frame.to_local(lat, lon) for lon, lat in polygon.exterior.coords])
    minx, miny, maxx, maxy = local.bounds
    lanes: list[tuple[float, float]] = []
    y, flip = miny + spacing / 2, False
    while y < maxy:
        cut = local.intersection(LineString([(minx - 1, y), (maxx + 1, y)]))
        if not cut.is_empty:
            lo, _, hi, _ = cut.bounds
            a, b = (hi, lo) if flip else (lo, hi)
            lanes += [(a, y), (b, y)]
            flip = not flip
        y += spacing
    if not lanes:
        c = local.centroid
        lanes = [(c.x, c.y)]
    return lanes
