"""The ground-station side of a swarm: many Buzz VMs and an emulated radio.

* :class:`CommHub` -- steps N :class:`pybuzz.BuzzVM` robots following the
  per-step life cycle of the reference (neighbours, messages, ``step()``,
  outgoing messages), delivering each robot's messages to the robots in range;
* :class:`ChannelModel` -- packet loss, latency, byte budget and
  range/bearing noise, seeded and reproducible;
* :func:`neighbor_graph` -- robots in range and their distance, azimuth and
  elevation in each robot's frame;
* :class:`HubStats` -- per-step counters.
"""
from __future__ import annotations

from .channel import ChannelModel
from .commhub import CommHub, RobotError
from .geometry import NeighborGraph, neighbor_graph
from .stats import HubStats

__all__ = ["CommHub", "ChannelModel", "HubStats", "NeighborGraph", "RobotError",
           "neighbor_graph"]
