"""Serve emulated Crazyflies on loopback UDP, one CRTP packet per datagram.

This is the wire format of cflib's ``udp://`` driver (cflib >= 0.1.32):
byte 0 the CRTP header, then the payload, no checksum.  Vehicle ``k`` listens
on ``127.0.0.1:base_port + k`` and answers the last address that wrote to it.
"""
from __future__ import annotations

import logging
import selectors
import socket
import threading
from typing import Any, Dict, List, Optional, Sequence, Tuple

__all__ = ["UdpCrazyflieServer"]

logger = logging.getLogger(__name__)


class UdpCrazyflieServer:
    """One loopback UDP socket per vehicle, served by a single selector thread."""

    def __init__(self, vehicles: Sequence[Any], base_port: int = 19850,
                 host: str = "127.0.0.1") -> None:
        if host not in ("127.0.0.1", "localhost", "::1") and not host.startswith("127."):
            raise ValueError("the emulator serves loopback addresses only")
        self.vehicles = list(vehicles)
        self.host = host
        self.base_port = base_port
        self._sel = selectors.DefaultSelector()
        self._socks: List[socket.socket] = []
        self._peers: Dict[int, Optional[Tuple[str, int]]] = {}
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None

    def uri(self, k: int) -> str:
        return f"udp://{self.host}:{self.ports[k]}"

    @property
    def ports(self) -> List[int]:
        return [s.getsockname()[1] for s in self._socks]

    def start(self) -> "UdpCrazyflieServer":
        if self._thread is not None:
            return self
        try:
            for k, v in enumerate(self.vehicles):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind((self.host, 0 if self.base_port == 0 else self.base_port + k))
                s.setblocking(False)
                self._socks.append(s)
                self._peers[k] = None
                self._sel.register(s, selectors.EVENT_READ, k)
                v.transmit = self._make_tx(k, s)
        except OSError:
            self._close_sockets()
            raise
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="cf-udp-server", daemon=True)
        self._thread.start()
        return self

    def _make_tx(self, k: int, s: socket.socket) -> Any:
        def tx(hdr: int, data: bytes) -> None:
            peer = self._peers.get(k)
            if peer is not None:
                try:
                    s.sendto(bytes([hdr]) + data, peer)
                except OSError as exc:
                    logger.debug("udp send to %s failed: %s", peer, exc)
        return tx

    def _loop(self) -> None:
        while not self._stop.is_set():
            for key, _ev in self._sel.select(timeout=0.1):
                s: socket.socket = key.fileobj  # type: ignore[assignment]
                k: int = key.data
                try:
                    pkt, addr = s.recvfrom(64)
                except (BlockingIOError, ConnectionError, OSError):
                    continue
                if not pkt:
                    continue
                self._peers[k] = addr
                self.vehicles[k].handle_packet(pkt[0], pkt[1:])

    def _close_sockets(self) -> None:
        for s in self._socks:
            try:
                self._sel.unregister(s)
            except (KeyError, ValueError):
                pass
            s.close()
        self._socks.clear()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        for v in self.vehicles:
            v.transmit = None
        self._close_sockets()

    def __enter__(self) -> "UdpCrazyflieServer":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()
