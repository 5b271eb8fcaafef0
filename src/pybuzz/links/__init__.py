"""Vehicle links: one :class:`Link` interface over cflib (Crazyflie) and pymavlink.

World frame for every link: right-handed, z up, metres, yaw in radians.
cflib and pymavlink are optional (``pip install 'pybuzz[crazyflie]'`` /
``'pybuzz[mavlink]'``) and imported only when a link opens.
"""
from __future__ import annotations

from typing import Any

from .base import Link, LinkClosedError, LinkError, LinkTimeout, Setpoint, VehicleState

__all__ = ["Link", "LinkError", "LinkTimeout", "LinkClosedError", "VehicleState", "Setpoint",
           "CrazyflieLink", "MavlinkLink", "open_link"]


def __getattr__(name: str) -> Any:
    if name == "CrazyflieLink":
        from .crazyflie import CrazyflieLink
        return CrazyflieLink
    if name == "MavlinkLink":
        from .mavlink import MavlinkLink
        return MavlinkLink
    raise AttributeError(name)


def open_link(uri: str, timeout: float = 5.0, **kwargs: Any) -> Link:
    """Make and open the link for ``uri``: ``radio://``, ``udp://``, ``emu://``,
    ``usb://`` ... are Crazyflies; ``mavlink+udpout:...`` (or ``udpin:``,
    ``udpout:``, ``tcp:``, ``serial:``) are MAVLink vehicles."""
    link: Link
    if uri.startswith("mavlink+"):
        from .mavlink import MavlinkLink
        link = MavlinkLink(uri[len("mavlink+"):], **kwargs)
    elif uri.split(":", 1)[0] in ("udpin", "udpout", "udp", "tcp", "serial") and "://" not in uri:
        from .mavlink import MavlinkLink
        link = MavlinkLink(uri, **kwargs)
    else:
        from .crazyflie import CrazyflieLink
        link = CrazyflieLink(uri, **kwargs)
    link.open(timeout)
    return link
