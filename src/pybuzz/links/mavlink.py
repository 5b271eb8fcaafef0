"""``MavlinkLink``: a :class:`~pybuzz.links.base.Link` on pymavlink.

Frames: the link's world frame is ENU (x east, y north, z up); MAVLink's
local frame is NED.  ``ned = (y, x, -z)`` and ``yaw_ned = pi/2 - yaw_enu``
(both conversions are their own inverse in form, see :func:`enu_to_ned`).

Flow: :meth:`open` sends GCS heartbeats until the vehicle's heartbeat arrives
(bounded by ``timeout``), then a reader thread keeps :attr:`state` from
``HEARTBEAT`` (armed, mode), ``LOCAL_POSITION_NED`` and ``ATTITUDE``, and
sends a GCS heartbeat every second.  Every wait is bounded: each receive is a
``recv_match(..., timeout=0.1)`` and each command waits for its
``COMMAND_ACK`` at most ``timeout`` seconds.  The offboard mode is
``GUIDED`` on ArduPilot and ``OFFBOARD`` on PX4 (chosen from the heartbeat's
autopilot field).  Streamed setpoints are ``SET_POSITION_TARGET_LOCAL_NED``.

pymavlink is imported lazily (in :meth:`open`).
"""
from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np

from .base import Link, LinkError, LinkTimeout, Setpoint, VehicleState, Vec3, _vec3, wrap_angle

__all__ = ["MavlinkLink", "enu_to_ned", "ned_to_enu", "yaw_enu_to_ned", "yaw_ned_to_enu"]

logger = logging.getLogger(__name__)

_IGNORE_POS = 0b111
_IGNORE_VEL = 0b111 << 3
_IGNORE_ACC = 0b111 << 6
_IGNORE_YAW = 1 << 10
_IGNORE_YAW_RATE = 1 << 11


def enu_to_ned(v: Sequence[float]) -> Tuple[float, float, float]:
    return float(v[1]), float(v[0]), -float(v[2])


def ned_to_enu(v: Sequence[float]) -> Tuple[float, float, float]:
    return float(v[1]), float(v[0]), -float(v[2])


def yaw_enu_to_ned(yaw: float) -> float:
    return wrap_angle(math.pi / 2.0 - yaw)


def yaw_ned_to_enu(yaw: float) -> float:
    return wrap_angle(math.pi / 2.0 - yaw)


class MavlinkLink(Link):
    """One MAVLink vehicle (``udpout:127.0.0.1:14550``, ``udpin:...``, ``tcp:...``, serial).

    ``rate``: setpoint re-send rate (Hz, default 10; ArduPilot / PX4 want > 2).
    """

    commands_block = True
    reports_disarm = True

    DEFAULT_RATE = 10.0

    def __init__(self, uri: str, *, rate: Optional[float] = None, source_system: int = 255,
                 auto_stream: bool = True) -> None:
        super().__init__(uri, rate=rate)
        self.source_system = source_system
        self.auto_stream = auto_stream
        self.m: Any = None
        self.ml: Any = None
        self.target_system = 0
        self.target_component = 0
        self.autopilot: Optional[int] = None
        self._state = VehicleState()
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._cv = threading.Condition(self._lock)
        self._acks: Dict[int, int] = {}
        self._params: Dict[str, float] = {}
        self._reader: Optional[threading.Thread] = None
        self._reader_stop = threading.Event()
        self._next_hb = 0.0

    # ------------------------------------------------------------------ connect
    def open(self, timeout: float = 5.0) -> None:
        if self._open:
            return
        try:
            from pymavlink import mavutil
        except ImportError as exc:  # pragma: no cover - exercised without pymavlink
            raise ImportError("MavlinkLink needs pymavlink: pip install 'pybuzz[mavlink]'") from exc
        self.ml = mavutil.mavlink
        self._mavutil = mavutil
        try:
            self.m = mavutil.mavlink_connection(self.uri, source_system=self.source_system,
                                                source_component=self.ml.MAV_COMP_ID_MISSIONPLANNER)
        except Exception as exc:
            raise LinkError(f"{self.uri}: cannot open: {exc}") from exc
        end = time.monotonic() + timeout
        hb = None
        try:
            while time.monotonic() < end:
                self._heartbeat()
                msg = self._recv(type="HEARTBEAT", timeout=min(0.25, max(0.0, end - time.monotonic())))
                if msg is not None and msg.type != self.ml.MAV_TYPE_GCS:
                    hb = msg
                    break
        except Exception:
            self.m.close()
            self.m = None
            raise
        if hb is None:
            self.m.close()
            self.m = None
            raise LinkTimeout(f"{self.uri}: no heartbeat within {timeout:g} s")
        self.target_system = hb.get_srcSystem()
        self.target_component = hb.get_srcComponent()
        self.autopilot = int(hb.autopilot)
        self._on_heartbeat(hb)
        self._open = True
        self._reader_stop.clear()
        self._reader = threading.Thread(target=self._read_loop, name=f"mav-{self.uri}",
                                        daemon=True)
        self._reader.start()
        if self.auto_stream:
            self.start_streaming()

    def _recv(self, type: Any = None, timeout: float = 0.1) -> Any:
        try:
            return self.m.recv_match(type=type, blocking=True, timeout=timeout)
        except (ConnectionError, OSError) as exc:   # e.g. ICMP port unreachable on UDP
            logger.debug("%s: receive error: %s", self.uri, exc)
            time.sleep(min(timeout, 0.05))
            return None

    def _heartbeat(self) -> None:
        with self._send_lock:
            self.m.mav.heartbeat_send(self.ml.MAV_TYPE_GCS, self.ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._next_hb = time.monotonic() + 1.0

    def _read_loop(self) -> None:
        while not self._reader_stop.is_set():
            if time.monotonic() >= self._next_hb:
                try:
                    self._heartbeat()
                except OSError as exc:
                    logger.debug("%s: heartbeat failed: %s", self.uri, exc)
            msg = self._recv(timeout=0.1)
            if msg is None:
                continue
            if msg.get_srcSystem() != self.target_system:
                continue
            t = msg.get_type()
            if t == "HEARTBEAT":
                self._on_heartbeat(msg)
            elif t == "LOCAL_POSITION_NED":
                with self._lock:
                    self._state.position = np.array(ned_to_enu((msg.x, msg.y, msg.z)))
                    self._state.velocity = np.array(ned_to_enu((msg.vx, msg.vy, msg.vz)))
                    self._state.timestamp = time.monotonic()
                    self._state.flying = self._state.armed and self._state.position[2] > 0.05
            elif t == "ATTITUDE":
                with self._lock:
                    self._state.yaw = yaw_ned_to_enu(msg.yaw)
            elif t == "COMMAND_ACK":
                with self._cv:
                    self._acks[int(msg.command)] = int(msg.result)
                    self._cv.notify_all()
            elif t == "PARAM_VALUE":
                name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
                with self._cv:
                    self._params[name] = float(msg.param_value)
                    self._cv.notify_all()

    def _on_heartbeat(self, hb: Any) -> None:
        with self._lock:
            self._state.armed = bool(hb.base_mode & self.ml.MAV_MODE_FLAG_SAFETY_ARMED)
            self._state.mode = self._mavutil.mode_string_v10(hb)
            self._state.connected = True
            self._cv.notify_all()

    def _do_close(self, timeout: float) -> None:
        self._reader_stop.set()
        if self._reader is not None:
            self._reader.join(timeout)
            self._reader = None
        if self.m is not None:
            self.m.close()
            self.m = None
        with self._lock:
            self._state.connected = False

    @property
    def state(self) -> VehicleState:
        with self._lock:
            return self._state.copy()

    # ------------------------------------------------------------------ commands
    @property
    def offboard_mode(self) -> str:
        """``OFFBOARD`` on PX4, ``GUIDED`` otherwise."""
        return "OFFBOARD" if self.autopilot == self.ml.MAV_AUTOPILOT_PX4 else "GUIDED"

    def _command(self, command: int, *params: float, timeout: float = 2.0) -> None:
        self._require_open()
        p = list(params) + [0.0] * (7 - len(params))
        with self._cv:
            self._acks.pop(command, None)
        with self._send_lock:
            self.m.mav.command_long_send(self.target_system, self.target_component, command, 0, *p)
        end = time.monotonic() + timeout
        with self._cv:
            while command not in self._acks:
                left = end - time.monotonic()
                if left <= 0:
                    raise LinkTimeout(f"{self.uri}: no COMMAND_ACK for command {command} "
                                      f"within {timeout:g} s")
                self._cv.wait(left)
            result = self._acks.pop(command)
        if result != self.ml.MAV_RESULT_ACCEPTED:
            name = self.ml.enums["MAV_RESULT"][result].name if result in \
                self.ml.enums["MAV_RESULT"] else str(result)
            raise LinkError(f"{self.uri}: command {command} rejected: {name}")

    def _wait_state(self, pred: Any, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        with self._cv:
            while not pred(self._state):
                left = end - time.monotonic()
                if left <= 0:
                    raise LinkTimeout(f"{self.uri}: {what} not confirmed within {timeout:g} s")
                self._cv.wait(left)

    def set_mode(self, mode: str, timeout: float = 2.0) -> None:
        """Switch flight mode by name (``GUIDED``, ``OFFBOARD``, ``LAND`` ...) and wait for it."""
        self._require_open()
        if self.autopilot == self.ml.MAV_AUTOPILOT_PX4:
            mapping = self._mavutil.px4_map
            if mode not in mapping:
                raise LinkError(f"{self.uri}: unknown PX4 mode {mode!r}")
            base, main, sub = mapping[mode]
            self._command(self.ml.MAV_CMD_DO_SET_MODE, base, main, sub, timeout=timeout)
        else:
            mapping = self._mavutil.mode_mapping_byname(self.ml.MAV_TYPE_QUADROTOR)
            if mode not in mapping:
                raise LinkError(f"{self.uri}: unknown mode {mode!r}")
            self._command(self.ml.MAV_CMD_DO_SET_MODE,
                          self.ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mapping[mode],
                          timeout=timeout)
        self._wait_state(lambda s: s.mode == mode, timeout, f"mode {mode}")

    def arm(self, timeout: float = 2.0) -> None:
        self._command(self.ml.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=timeout)
        self._wait_state(lambda s: s.armed, timeout, "arming")

    def disarm(self, timeout: float = 2.0, force: bool = False) -> None:
        self.release_setpoint()
        self._command(self.ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0,
                      timeout=timeout)
        self._wait_state(lambda s: not s.armed, timeout, "disarming")

    def takeoff(self, height: float, duration: Optional[float] = None,
                timeout: float = 2.0) -> None:
        """Offboard mode, arm if needed, ``NAV_TAKEOFF`` to ``height`` m (ArduPilot).

        On PX4 (no take-off in OFFBOARD) a position setpoint above the vehicle
        is streamed and OFFBOARD is entered.  ``duration`` is ignored: the
        vehicle climbs at its own speed.
        """
        self._require_open()
        if self.autopilot == self.ml.MAV_AUTOPILOT_PX4:
            p = self.state.position
            self.set_position_setpoint((p[0], p[1], height))
            if self.state.mode != "OFFBOARD":
                self.set_mode("OFFBOARD", timeout)
            if not self.state.armed:
                self.arm(timeout)
            return
        self._end_streaming_for_command()
        if self.state.mode != "GUIDED":
            self.set_mode("GUIDED", timeout)
        if not self.state.armed:
            self.arm(timeout)
        self._command(self.ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, float(height),
                      timeout=timeout)

    def land(self, height: float = 0.0, duration: Optional[float] = None,
             timeout: float = 2.0) -> None:
        """``LAND`` mode (descends and disarms); ``height > 0`` instead goes down to it."""
        self._require_open()
        if height > 0.0:
            p = self.state.position
            self.go_to((p[0], p[1], height))
            return
        self._end_streaming_for_command()
        self.set_mode("LAND", timeout)

    def go_to(self, position: Vec3, yaw: Optional[float] = None,
              duration: Optional[float] = None, relative: bool = False) -> None:
        """One position target (held by the vehicle); ``duration`` is ignored."""
        self._require_open()
        p = _vec3(position, "position")
        st = self.state
        if relative:
            p = p + st.position
            if yaw is not None:
                yaw = st.yaw + yaw
        self._end_streaming_for_command()
        self._send_setpoint(Setpoint("position", (float(p[0]), float(p[1]), float(p[2])), yaw))

    def send_external_position(self, position: Vec3,
                               orientation: Optional[Sequence[float]] = None) -> None:
        self._require_open()
        n = enu_to_ned(_vec3(position, "position"))
        roll = pitch = 0.0
        yaw = 0.0
        if orientation is not None:
            qx, qy, qz, qw = [float(c) for c in orientation]
            yaw = yaw_enu_to_ned(math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)))
        with self._send_lock:
            self.m.mav.vision_position_estimate_send(int(time.time() * 1e6), n[0], n[1], n[2],
                                                     roll, pitch, yaw)

    def set_param(self, name: str, value: Any, timeout: float = 2.0) -> None:
        self._require_open()
        with self._cv:
            self._params.pop(name, None)
        with self._send_lock:
            self.m.mav.param_set_send(self.target_system, self.target_component, name.encode(),
                                      float(value), self.ml.MAV_PARAM_TYPE_REAL32)
        self._wait_param(name, timeout)

    def get_param(self, name: str, timeout: float = 2.0) -> Any:
        self._require_open()
        with self._cv:
            self._params.pop(name, None)
        with self._send_lock:
            self.m.mav.param_request_read_send(self.target_system, self.target_component,
                                               name.encode(), -1)
        return self._wait_param(name, timeout)

    def _wait_param(self, name: str, timeout: float) -> float:
        end = time.monotonic() + timeout
        with self._cv:
            while name not in self._params:
                left = end - time.monotonic()
                if left <= 0:
                    raise LinkTimeout(f"{self.uri}: no PARAM_VALUE for {name} within {timeout:g} s")
                self._cv.wait(left)
            return self._params[name]

    # ------------------------------------------------------------------ streaming
    def _send_setpoint(self, sp: Setpoint) -> None:
        m = self.m
        if m is None:
            return
        ml = self.ml
        x = y = z = vx = vy = vz = 0.0
        yaw = yaw_rate = 0.0
        mask = _IGNORE_ACC
        if sp.kind == "position":
            x, y, z = enu_to_ned(sp.vector)
            mask |= _IGNORE_VEL | _IGNORE_YAW_RATE
            if sp.yaw is None:
                mask |= _IGNORE_YAW
            else:
                yaw = yaw_enu_to_ned(sp.yaw)
        else:
            vx, vy, vz = enu_to_ned(sp.vector)
            mask |= _IGNORE_POS | _IGNORE_YAW
            yaw_rate = -sp.yaw_rate            # z up -> z down
        with self._send_lock:
            m.mav.set_position_target_local_ned_send(
                0, self.target_system, self.target_component, ml.MAV_FRAME_LOCAL_NED, mask,
                x, y, z, vx, vy, vz, 0.0, 0.0, 0.0, yaw, yaw_rate)

    def _end_streaming(self) -> None:
        """MAVLink vehicles hold their last target; nothing to send."""
