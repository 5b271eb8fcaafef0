"""Emulated vehicles that real, unmodified vehicle libraries drive.

* :class:`EmulatedCrazyflie` — CRTP firmware services + ``CrazyflieBody``
  dynamics; reachable from cflib as ``emu://N`` (:func:`driver.register`,
  :func:`driver.attach`) or ``udp://127.0.0.1:19850+N``
  (:class:`UdpCrazyflieServer`);
  with the memory subsystem (:mod:`.memory`), uploaded trajectories
  (:mod:`.trajectory`) and expansion decks (:mod:`.decks`);
* :class:`EmulatedCopter` — a MAVLink copter (ArduCopter-style GUIDED mode)
  on loopback UDP, using pymavlink's message classes.

``pybuzz emulate crazyflie|mavlink`` serves both (see ``docs/emulators.md``).

Nothing here imports cflib or pymavlink at module import time.
"""
from __future__ import annotations

from typing import Any

from .crazyflie import EmulatedCrazyflie
from .runner import EmulatorRunner
from .udp_server import UdpCrazyflieServer

__all__ = ["EmulatedCrazyflie", "EmulatorRunner", "UdpCrazyflieServer", "EmulatedCopter"]


def __getattr__(name: str) -> Any:
    if name == "EmulatedCopter":
        from .mavlink_copter import EmulatedCopter
        return EmulatedCopter
    raise AttributeError(name)
