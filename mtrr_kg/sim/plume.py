"""A Gaussian plume of salinity (and temperature) anomaly, standing in for the trials' plume simulator.

The SWARMs trials queried a plume simulator for the salinity at each reported vehicle position and
added it to the report (reference paper, section 5.2). This model is the textbook steady-state
Gaussian plume: a source at ``(lat, lon, depth)`` releases water whose salinity differs from the
background by ``anomaly`` PSU; the current carries it along ``direction`` (compass degrees, the way the
water flows). At a point ``x`` metres downstream and ``y`` metres across, ``z`` metres above or below
the source depth::

    sigma_y(x) = sigma0 + spread * x          sigma_z(x) = sigma0_z + spread_z * x        (x > 0)
    c = (sigma0 * sigma0_z) / (sigma_y * sigma_z) * exp(-y²/2sigma_y²) * exp(-z²/2sigma_z²)
    salinity = background + anomaly * c

Upstream of the source (``x <= 0``) the plume is a Gaussian blob of width ``sigma0`` around it. The
concentration factor ``c`` is 1 at the source and decreases away from it in every direction, so the
anomaly is strongest at the source. Temperature follows a simple thermocline plus
``temperature_anomaly * c``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mtrr_kg.sim.geo import LocalFrame


@dataclass(frozen=True)
class GaussianPlume:
    """A steady Gaussian plume; all lengths in metres, salinity in PSU, temperature in °C."""

    lat: float = 63.4440
    lon: float = 10.3560
    depth: float = 10.0
    direction: float = 45.0  # compass degrees the current flows towards
    anomaly: float = -4.0  # fresher water than the background (a river or outfall plume)
    background: float = 33.0
    sigma0: float = 40.0
    spread: float = 0.15
    sigma0_z: float = 4.0
    spread_z: float = 0.01
    surface_temperature: float = 9.0
    deep_temperature: float = 6.5
    thermocline_depth: float = 25.0
    temperature_anomaly: float = 1.0

    def concentration(self, lat: float, lon: float, depth: float) -> float:
        """Relative concentration in [0, 1] at a point (1 at the source)."""
        east, north = LocalFrame(self.lat, self.lon).to_local(lat, lon)
        theta = math.radians(self.direction)
        x = east * math.sin(theta) + north * math.cos(theta)  # downstream
        y = east * math.cos(theta) - north * math.sin(theta)  # across
        z = depth - self.depth
        if x <= 0:
            r2 = x * x + y * y
            return math.exp(-r2 / (2 * self.sigma0**2)) * math.exp(-z * z / (2 * self.sigma0_z**2))
        sy = self.sigma0 + self.spread * x
        sz = self.sigma0_z + self.spread_z * x
        amplitude = (self.sigma0 * self.sigma0_z) / (sy * sz)
        return amplitude * math.exp(-y * y / (2 * sy * sy)) * math.exp(-z * z / (2 * sz * sz))

    def salinity(self, lat: float, lon: float, depth: float) -> float:
        """Salinity (PSU) at a point."""
        return self.background + self.anomaly * self.concentration(lat, lon, depth)

    def temperature(self, lat: float, lon: float, depth: float) -> float:
        """Water temperature (°C) at a point: thermocline plus the plume's warm anomaly."""
        base = self.deep_temperature + (self.surface_temperature - self.deep_temperature) * math.exp(
            -max(depth, 0.0) / self.thermocline_depth
        )
        return base + self.temperature_anomaly * self.concentration(lat, lon, depth)
