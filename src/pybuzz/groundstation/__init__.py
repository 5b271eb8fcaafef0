"""Ground station: fly one Buzz script on Crazyflies / MAVLink vehicles / emulators.

* :class:`GroundStation` -- the fixed-rate loop positions -> CommHub -> VMs -> links;
* :class:`MarkerTracker` -- identities of unlabeled mocap markers;
* :class:`SafetyConfig` / :class:`SafetyFilter` -- geofence, speed clamp,
  separation, battery and link checks;
* :mod:`.hooks` -- the Buzz hooks of docs/hooks.md.
"""
from __future__ import annotations

from .clock import Clock, VirtualClock, WallClock
from .hooks import Command, HookRecorder, publish_state, register_hooks
from .mocap import IdentityLost, MarkerTracker, SimulatedMocap
from .safety import SafetyConfig, SafetyFilter
from .station import GroundStation, GroundStationError, Vehicle

__all__ = ["GroundStation", "GroundStationError", "Vehicle", "MarkerTracker", "IdentityLost",
           "SimulatedMocap", "SafetyConfig", "SafetyFilter", "Command", "HookRecorder",
           "publish_state", "register_hooks", "Clock", "VirtualClock", "WallClock"]
