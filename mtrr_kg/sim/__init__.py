"""Simulated vehicles that speak the same protocol as real ones (docs/simulator.md).

- :mod:`mtrr_kg.sim.vehicle`: one vehicle's kinematics, battery and task handling;
- :mod:`mtrr_kg.sim.plume`: the Gaussian salinity plume of the trials;
- :mod:`mtrr_kg.sim.fleet`: the fleet on a transport, steppable, with fault injection;
- :mod:`mtrr_kg.sim.mavlink_vehicle`: a vehicle that speaks MAVLink instead, to test the bridge.
"""

from mtrr_kg.sim.fleet import Faults, LogEntry, SimFleet
from mtrr_kg.sim.geo import LocalFrame
from mtrr_kg.sim.plume import GaussianPlume
from mtrr_kg.sim.vehicle import SimVehicle

__all__ = ["Faults", "GaussianPlume", "LocalFrame", "LogEntry", "SimFleet", "SimVehicle"]
