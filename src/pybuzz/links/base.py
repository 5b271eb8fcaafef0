"""The vehicle-independent ``Link`` interface.

Every link speaks the same world frame: right-handed, z up (ENU-like: x east /
forward, y north / left, z up), metres, metres per second, yaw in radians
counter-clockwise about +z.  Each concrete link converts to its vehicle's
units and frame (degrees for the Crazyflie commander, NED for MAVLink).

Streamed setpoints (:meth:`Link.set_position_setpoint`,
:meth:`Link.set_velocity_setpoint`) are *held*: the link re-sends the latest
one at its own rate (:attr:`Link.rate`), because vehicles stop trusting a
setpoint that is not refreshed (the Crazyflie commander levels the vehicle
after 0.5 s without setpoints and cuts the motors after 2 s).  Re-sending
happens in :meth:`Link.update`; a fixed-rate loop (a ground station) calls
``update()`` on N links each tick, or a link runs its own background thread
with :meth:`Link.start_streaming`.

The high-level commands (:meth:`takeoff`, :meth:`land`, :meth:`go_to`) are
executed on board; issuing one ends streaming.
"""
from __future__ import annotations

import abc
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence, Tuple

import numpy as np

from ..errors import BuzzError

__all__ = [
    "LinkError", "LinkTimeout", "LinkClosedError",
    "VehicleState", "Setpoint", "Link", "wrap_angle",
]

logger = logging.getLogger(__name__)

Vec3 = Sequence[float]


class LinkError(BuzzError):
    """A vehicle link failed (refused connection, lost link, rejected command)."""


class LinkTimeout(LinkError, TimeoutError):
    """A vehicle did not answer within the allotted time."""


class LinkClosedError(LinkError):
    """An operation needs an open link."""


def wrap_angle(a: float) -> float:
    """Wrap an angle in radians to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _vec3(v: Vec3, what: str) -> np.ndarray:
    arr = np.asarray(v, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be 3 finite numbers, got {v!r}")
    return arr


@dataclass
class VehicleState:
    """Last known state of a vehicle, in the world frame (z up, metres, radians)."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    armed: bool = False
    flying: bool = False
    connected: bool = False
    battery: Optional[float] = None   # volts, when known
    mode: str = ""                    # vehicle flight mode name, when known
    timestamp: float = 0.0            # time.monotonic() of the last update

    def copy(self) -> "VehicleState":
        return VehicleState(self.position.copy(), self.velocity.copy(), self.yaw,
                            self.armed, self.flying, self.connected, self.battery,
                            self.mode, self.timestamp)


@dataclass(frozen=True)
class Setpoint:
    """A held streaming setpoint: ``kind`` is ``"position"`` or ``"velocity"``."""

    kind: str
    vector: Tuple[float, float, float]
    yaw: Optional[float] = None      # position: absolute yaw (None = keep)
    yaw_rate: float = 0.0            # velocity: rad/s


class Link(abc.ABC):
    """One vehicle.  Subclasses implement the ``_send_*`` / ``_do_*`` hooks.

    Thread safety: every public method may be called from any thread; the
    streamed setpoint is protected by a lock.
    """

    #: default setpoint re-send rate in Hz
    DEFAULT_RATE = 20.0
    #: on-board commands (take-off, land, arm) wait for the vehicle's
    #: acknowledgement: a ground station runs them off its loop thread
    commands_block = False
    #: the vehicle reports when its motors are disarmed (``state.armed``), so
    #: a landing is confirmed only once it has disarmed
    reports_disarm = False

    def __init__(self, uri: str, *, rate: Optional[float] = None) -> None:
        self.uri = uri
        self.rate = float(rate if rate is not None else self.DEFAULT_RATE)
        if not self.rate > 0:
            raise ValueError("rate must be > 0")
        self._sp_lock = threading.RLock()
        self._setpoint: Optional[Setpoint] = None
        self._last_sent = -math.inf
        self._stream_thread: Optional[threading.Thread] = None
        self._stream_stop = threading.Event()
        self._open = False

    # -- lifecycle --------------------------------------------------------
    @abc.abstractmethod
    def open(self, timeout: float = 5.0) -> None:
        """Connect; raise :class:`LinkTimeout` if the vehicle does not answer in time."""

    @abc.abstractmethod
    def _do_close(self, timeout: float) -> None:
        """Vehicle-specific part of :meth:`close`."""

    def close(self, timeout: float = 2.0) -> None:
        """Stop streaming and disconnect (idempotent, bounded by ``timeout``)."""
        self.stop_streaming()
        with self._sp_lock:
            self._setpoint = None
        if self._open:
            self._open = False
            self._do_close(timeout)

    @property
    def is_open(self) -> bool:
        return self._open

    @property
    def alive(self) -> bool:
        """True while the link is open and the vehicle is heard."""
        if not self._open:
            return False
        try:
            return bool(self.state.connected)
        except LinkError:
            return False

    def __enter__(self) -> "Link":
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _require_open(self) -> None:
        if not self._open:
            raise LinkClosedError(f"link {self.uri} is not open")

    # -- commands -----------------------------------------------------------
    @abc.abstractmethod
    def arm(self, timeout: float = 2.0) -> None:
        """Arm the motors (a no-op where the vehicle arms itself)."""

    @abc.abstractmethod
    def disarm(self, timeout: float = 2.0) -> None:
        """Disarm; motors stop."""

    @abc.abstractmethod
    def takeoff(self, height: float, duration: Optional[float] = None) -> None:
        """Climb vertically to ``height`` metres (absolute z); ends streaming."""

    @abc.abstractmethod
    def land(self, height: float = 0.0, duration: Optional[float] = None) -> None:
        """Descend vertically and stop the motors; ends streaming."""

    @abc.abstractmethod
    def go_to(self, position: Vec3, yaw: Optional[float] = None,
              duration: Optional[float] = None, relative: bool = False) -> None:
        """Fly on board to ``position`` (absolute, or an offset if ``relative``)."""

    @abc.abstractmethod
    def send_external_position(self, position: Vec3,
                               orientation: Optional[Sequence[float]] = None) -> None:
        """Feed a motion-capture position (and quaternion x,y,z,w) to the estimator."""

    @abc.abstractmethod
    def set_param(self, name: str, value: Any, timeout: float = 2.0) -> None:
        """Set a vehicle parameter by its vehicle-side name."""

    @abc.abstractmethod
    def get_param(self, name: str, timeout: float = 2.0) -> Any:
        """Read a vehicle parameter."""

    @property
    @abc.abstractmethod
    def state(self) -> VehicleState:
        """A copy of the last known :class:`VehicleState`."""

    # -- streaming ------------------------------------------------------------
    def set_position_setpoint(self, position: Vec3, yaw: Optional[float] = None) -> None:
        """Hold an absolute position setpoint, re-sent at :attr:`rate`."""
        self._require_open()
        p = _vec3(position, "position")
        self._hold(Setpoint("position", (float(p[0]), float(p[1]), float(p[2])),
                            None if yaw is None else float(yaw)))

    def set_velocity_setpoint(self, velocity: Vec3, yaw_rate: float = 0.0) -> None:
        """Hold a world-frame velocity setpoint (m/s, yaw rate rad/s)."""
        self._require_open()
        v = _vec3(velocity, "velocity")
        self._hold(Setpoint("velocity", (float(v[0]), float(v[1]), float(v[2])),
                            None, float(yaw_rate)))

    @property
    def setpoint(self) -> Optional[Setpoint]:
        """The held streaming setpoint, or None when not streaming."""
        with self._sp_lock:
            return self._setpoint

    def _hold(self, sp: Setpoint) -> None:
        with self._sp_lock:
            self._setpoint = sp
            self._send_setpoint(sp)
            self._last_sent = time.monotonic()

    def release_setpoint(self) -> None:
        """Stop re-sending the streamed setpoint and hand priority back to the vehicle."""
        with self._sp_lock:
            had = self._setpoint is not None
            self._setpoint = None
            if had and self._open:
                self._end_streaming()

    def update(self, now: Optional[float] = None) -> bool:
        """Re-send the held setpoint if one is due; return True if one was sent.

        Meant for a fixed-rate loop that drives many links.
        """
        t = time.monotonic() if now is None else now
        sent = False
        with self._sp_lock:
            sp = self._setpoint
            if sp is not None and self._open and t - self._last_sent >= 1.0 / self.rate - 1e-4:
                self._send_setpoint(sp)
                self._last_sent = t
                sent = True
        if self._open:
            self._on_update(t)
        return sent

    def _on_update(self, now: float) -> None:
        """Hook for per-tick work (heartbeats...)."""

    def start_streaming(self) -> None:
        """Run :meth:`update` in a daemon thread at :attr:`rate` until :meth:`stop_streaming`."""
        if self._stream_thread is not None:
            return
        self._stream_stop.clear()

        def loop() -> None:
            period = 1.0 / self.rate
            nxt = time.monotonic()
            while not self._stream_stop.is_set():
                try:
                    self.update()
                except LinkError as exc:   # keep streaming on transient errors
                    logger.warning("%s: streaming error: %s", self.uri, exc)
                nxt += period
                self._stream_stop.wait(max(0.0, nxt - time.monotonic()))

        self._stream_thread = threading.Thread(target=loop, name=f"stream-{self.uri}",
                                               daemon=True)
        self._stream_thread.start()

    def stop_streaming(self) -> None:
        """Stop the background thread started by :meth:`start_streaming`."""
        th = self._stream_thread
        if th is None:
            return
        self._stream_stop.set()
        if th is not threading.current_thread():
            th.join(timeout=2.0)
        self._stream_thread = None

    @abc.abstractmethod
    def _send_setpoint(self, sp: Setpoint) -> None:
        """Transmit one streamed setpoint (called with the setpoint lock held)."""

    @abc.abstractmethod
    def _end_streaming(self) -> None:
        """Tell the vehicle streaming ended (called with the setpoint lock held)."""

    def _end_streaming_for_command(self) -> None:
        """Drop the held setpoint before an on-board command."""
        with self._sp_lock:
            if self._setpoint is not None:
                self._setpoint = None
                self._end_streaming()

    def wait_until(self, predicate: Any, timeout: float, poll: float = 0.02) -> bool:
        """Poll ``predicate(state)`` until true or ``timeout``; return the outcome."""
        end = time.monotonic() + timeout
        while True:
            if predicate(self.state):
                return True
            if time.monotonic() >= end:
                return False
            time.sleep(poll)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.uri} {'open' if self._open else 'closed'}>"
