"""A cflib link driver for ``emu://N``: real cflib talks to an in-process emulator.

:func:`register` adds :class:`EmuDriver` to ``cflib.crtp.CLASSES`` (the list
that ``cflib.crtp.get_link_driver`` walks); :func:`attach` makes an
:class:`~pybuzz.links.emulated.crazyflie.EmulatedCrazyflie` reachable as
``emu://<index>``.  cflib is imported only here, lazily.
"""
from __future__ import annotations

import queue
import re
import threading
from typing import Any, Callable, Dict, List, Optional

__all__ = ["register", "attach", "detach", "attached", "EmuDriver", "URI_RE"]

URI_RE = re.compile(r"^emu://(\d+)$")

# The emu:// namespace: cflib instantiates drivers without arguments, so the
# emulators they connect to are found by index in this process-wide table.
_lock = threading.Lock()
_vehicles: Dict[int, Any] = {}
_driver_class: List[type] = []


def attach(vehicle: Any, index: Optional[int] = None) -> str:
    """Make ``vehicle`` reachable as ``emu://index`` (default ``vehicle.index``)."""
    i = vehicle.index if index is None else index
    with _lock:
        _vehicles[i] = vehicle
    return f"emu://{i}"


def detach(index: int) -> None:
    with _lock:
        _vehicles.pop(index, None)


def attached() -> Dict[int, Any]:
    with _lock:
        return dict(_vehicles)


def _make_driver_class() -> type:
    from cflib.crtp.crtpdriver import CRTPDriver
    from cflib.crtp.crtpstack import CRTPPacket
    from cflib.crtp.exceptions import WrongUriType

    class _EmuDriver(CRTPDriver):  # type: ignore[misc]
        """cflib driver whose far end is an in-process EmulatedCrazyflie."""

        def __init__(self) -> None:
            CRTPDriver.__init__(self)
            self.needs_resending = False
            self.uri = ""
            self._vehicle: Any = None
            self._in: "queue.Queue[Any]" = queue.Queue()
            self._error_cb: Optional[Callable[[str], None]] = None

        def connect(self, uri: str, radio_link_statistics_callback: Any,
                    link_error_callback: Any) -> None:
            m = URI_RE.match(uri or "")
            if not m:
                raise WrongUriType("Not an emu:// URI")
            with _lock:
                v = _vehicles.get(int(m.group(1)))
            if v is None:
                raise WrongUriType(f"no emulated Crazyflie at {uri}")
            self.uri = uri
            self._vehicle = v
            self._error_cb = link_error_callback
            v.transmit = self._receive_from_vehicle

        def _receive_from_vehicle(self, hdr: int, data: bytes) -> None:
            self._in.put(CRTPPacket(header=hdr, data=data))

        def send_packet(self, pk: Any) -> None:
            v = self._vehicle
            if v is not None:
                v.handle_packet(pk.header, bytes(pk.data))

        def receive_packet(self, wait: float = 0) -> Any:
            try:
                if wait == 0:
                    return self._in.get(False)
                if wait < 0:
                    return self._in.get(True)
                return self._in.get(True, wait)
            except queue.Empty:
                return None

        def get_status(self) -> str:
            return "Emulated Crazyflie"

        def get_name(self) -> str:
            return "emu"

        def scan_interface(self, address: Any = None) -> List[List[str]]:
            return [[f"emu://{i}", ""] for i in sorted(attached())]

        def close(self) -> None:
            v = self._vehicle
            if v is not None and getattr(v, "transmit", None) == self._receive_from_vehicle:
                v.transmit = None
            self._vehicle = None
            self._in.put(None)       # wake a blocked receive_packet: close_link joins its reader

        def pause(self) -> None:
            pass

        def restart(self) -> None:
            pass

    return _EmuDriver


def register() -> type:
    """Add the emu:// driver to cflib's driver list (idempotent); return its class."""
    import cflib.crtp

    with _lock:
        if not _driver_class:
            _driver_class.append(_make_driver_class())
        cls = _driver_class[0]
    if cls not in cflib.crtp.CLASSES:
        cflib.crtp.CLASSES.insert(0, cls)
    return cls


def __getattr__(name: str) -> Any:
    if name == "EmuDriver":
        return register()
    raise AttributeError(name)
