"""Ground station: fly one Buzz script on Crazyflies / MAVLink vehicles / emulators.

* :class:`GroundStation` -- the fixed-rate loop positions -> CommHub -> VMs -> links;
* :class:`MarkerTracker` -- identities of unlabeled mocap markers;
* :class:`SafetyConfig` / :class:`SafetyFilter` -- geofence, speed clamp,
  separation, battery and link checks;
* the Buzz hooks of docs/hooks.md are the robot I/O contract of
  :mod:`pybuzz.robot`, recorded by the hub.
"""
from __future__ import annotations

from .clock import Clock, VirtualClock, WallClock
from .mocap import IdentityLost, MarkerTracker, SimulatedMocap
from .safety import SafetyConfig, SafetyFilter
from .station import FlightReport, GroundStation, GroundStationError, Vehicle, VehicleStatus

__all__ = ["GroundStation", "GroundStationError", "Vehicle", "VehicleStatus", "FlightReport",
           "MarkerTracker", "IdentityLost", "SimulatedMocap", "SafetyConfig", "SafetyFilter",
           "Clock", "VirtualClock", "WallClock"]
