"""An emulated MAVLink copter (ArduCopter-style) on loopback UDP.

It uses pymavlink's own connection and message classes, so what it accepts is
what real pymavlink code sends: ``HEARTBEAT`` (1 Hz, quadrotor / ArduPilot,
armed flag and custom mode), ``COMMAND_LONG`` (``DO_SET_MODE``,
``COMPONENT_ARM_DISARM``, ``NAV_TAKEOFF``, ``NAV_LAND``) answered with
``COMMAND_ACK``, ``SET_MODE``, ``SET_POSITION_TARGET_LOCAL_NED`` (position
and/or velocity, in GUIDED), ``VISION_POSITION_ESTIMATE``, ``PARAM_SET`` /
``PARAM_REQUEST_READ``; it reports ``LOCAL_POSITION_NED`` and ``ATTITUDE``
at ``telemetry_rate``.  Rules follow ArduCopter: take-off needs GUIDED and
armed; position targets are obeyed in GUIDED only; LAND descends and disarms
on the ground.  Dynamics: velocity follows the commanded velocity with a
first-order lag, speed capped (a kinematic multicopter).

pymavlink is imported when an :class:`EmulatedCopter` is created.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Dict, List, Optional

import numpy as np

__all__ = ["EmulatedCopter", "COPTER_MODES"]

logger = logging.getLogger(__name__)

#: ArduCopter custom mode numbers used here
COPTER_MODES: Dict[str, int] = {"STABILIZE": 0, "GUIDED": 4, "LOITER": 5, "RTL": 6,
                                "LAND": 9, "BRAKE": 17}

_IGNORE_POS = 0b111
_IGNORE_VEL = 0b111000
_IGNORE_YAW = 1 << 10
_IGNORE_YAW_RATE = 1 << 11


class EmulatedCopter:
    """A copter at ``udpin:127.0.0.1:port`` (``port=0`` picks a free port).

    Attributes (NED, as on board): ``position``, ``velocity``, ``yaw``;
    ``armed``, ``mode``; ``received`` counts messages by type.
    """

    def __init__(self, port: int = 0, *, system_id: int = 1, host: str = "127.0.0.1",
                 dt: float = 0.02, telemetry_rate: float = 20.0, max_speed: float = 3.0,
                 climb_rate: float = 1.5, responsive: bool = True) -> None:
        from pymavlink import mavutil
        if not host.startswith("127.") and host != "localhost":
            raise ValueError("the emulator serves loopback addresses only")
        self._mavutil = mavutil
        self.m = mavutil.mavlink_connection(f"udpin:{host}:{port}", source_system=system_id,
                                            source_component=1)
        self.port: int = self.m.port.getsockname()[1]
        self.uri = f"udpout:{host}:{self.port}"
        self.system_id = system_id
        self.dt = dt
        self.telemetry_period = 1.0 / telemetry_rate
        self.max_speed = max_speed
        self.climb_rate = climb_rate
        self.responsive = responsive
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.yaw = 0.0
        self.armed = False
        self.mode = "STABILIZE"
        self.params: Dict[str, float] = {"WPNAV_SPEED": 500.0, "ARMING_CHECK": 1.0,
                                         "LAND_SPEED": 50.0}
        self.received: Dict[str, int] = {}
        self.time = 0.0
        self._pos_target: Optional[np.ndarray] = None
        self._vel_target: Optional[np.ndarray] = None
        self._yaw_target: Optional[float] = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._next_hb = 0.0
        self._next_tel = 0.0
        self._boot = time.monotonic()

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "EmulatedCopter":
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="mav-copter", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        self.m.close()

    def __enter__(self) -> "EmulatedCopter":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # ------------------------------------------------------------------ loop
    def _loop(self) -> None:
        nxt = time.monotonic()
        while not self._stop.is_set():
            while True:
                try:
                    msg = self.m.recv_msg()
                except (ConnectionError, OSError):
                    msg = None
                if msg is None:
                    break
                if self.responsive:
                    self._handle(msg)
            with self._lock:
                self._physics(self.dt)
                self.time += self.dt
            if self.responsive and getattr(self.m, "clients", None):
                self._telemetry()
            nxt += self.dt
            self._stop.wait(max(0.0, nxt - time.monotonic()))

    def _ms(self) -> int:
        return int((time.monotonic() - self._boot) * 1000) & 0xFFFFFFFF

    def _telemetry(self) -> None:
        mav = self.m.mav
        ml = self._mavutil.mavlink
        if self.time >= self._next_hb:
            self._next_hb = self.time + 1.0
            base = ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self.armed:
                base |= ml.MAV_MODE_FLAG_SAFETY_ARMED
            mav.heartbeat_send(ml.MAV_TYPE_QUADROTOR, ml.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                               COPTER_MODES[self.mode],
                               ml.MAV_STATE_ACTIVE if self.armed else ml.MAV_STATE_STANDBY)
        if self.time >= self._next_tel:
            self._next_tel = self.time + self.telemetry_period
            p, v = self.position, self.velocity
            mav.local_position_ned_send(self._ms(), p[0], p[1], p[2], v[0], v[1], v[2])
            mav.attitude_send(self._ms(), 0.0, 0.0, self.yaw, 0.0, 0.0, 0.0)

    def _ack(self, command: int, result: int) -> None:
        self.m.mav.command_ack_send(command, result)

    def _handle(self, msg: Any) -> None:
        t = msg.get_type()
        if t == "BAD_DATA":
            return
        self.received[t] = self.received.get(t, 0) + 1
        ml = self._mavutil.mavlink
        target = getattr(msg, "target_system", self.system_id)
        if target not in (0, self.system_id):
            return
        with self._lock:
            if t == "COMMAND_LONG":
                self._command(msg)
            elif t == "SET_MODE":
                self._set_mode_number(int(msg.custom_mode))
            elif t == "SET_POSITION_TARGET_LOCAL_NED":
                if self.mode != "GUIDED" or msg.coordinate_frame != ml.MAV_FRAME_LOCAL_NED:
                    return
                mask = int(msg.type_mask)
                self._pos_target = (None if mask & _IGNORE_POS == _IGNORE_POS
                                    else np.array([msg.x, msg.y, msg.z]))
                self._vel_target = (None if mask & _IGNORE_VEL == _IGNORE_VEL
                                    else np.array([msg.vx, msg.vy, msg.vz]))
                self._yaw_target = None if mask & _IGNORE_YAW else float(msg.yaw)
            elif t == "VISION_POSITION_ESTIMATE":
                pass                        # counted in self.received
            elif t == "PARAM_SET":
                name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
                if name in self.params:
                    self.params[name] = float(msg.param_value)
                    self._param_value(name)
            elif t == "PARAM_REQUEST_READ":
                name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
                if name in self.params:
                    self._param_value(name)

    def _param_value(self, name: str) -> None:
        names = sorted(self.params)
        self.m.mav.param_value_send(name.encode(), self.params[name],
                                    self._mavutil.mavlink.MAV_PARAM_TYPE_REAL32,
                                    len(names), names.index(name))

    def _set_mode_number(self, number: int) -> bool:
        for name, n in COPTER_MODES.items():
            if n == number:
                if name != self.mode:
                    self.mode = name
                    self._pos_target = self._vel_target = None
                return True
        return False

    def _command(self, msg: Any) -> None:
        ml = self._mavutil.mavlink
        c = int(msg.command)
        ok, denied, failed = (ml.MAV_RESULT_ACCEPTED, ml.MAV_RESULT_DENIED,
                              ml.MAV_RESULT_FAILED)
        if c == ml.MAV_CMD_DO_SET_MODE:
            self._ack(c, ok if self._set_mode_number(int(msg.param2)) else failed)
        elif c == ml.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 >= 0.5:
                self.armed = True
                self._ack(c, ok)
            else:
                if self.position[2] < -0.05 and msg.param2 != 21196:   # airborne, not forced
                    self._ack(c, denied)
                else:
                    self.armed = False
                    self._ack(c, ok)
        elif c == ml.MAV_CMD_NAV_TAKEOFF:
            if self.mode != "GUIDED" or not self.armed:
                self._ack(c, failed)
            else:
                self._pos_target = np.array([self.position[0], self.position[1], -float(msg.param7)])
                self._vel_target = None
                self._ack(c, ok)
        elif c == ml.MAV_CMD_NAV_LAND:
            self.mode = "LAND"
            self._ack(c, ok)
        else:
            self._ack(c, ml.MAV_RESULT_UNSUPPORTED)

    # ------------------------------------------------------------------ dynamics
    def _physics(self, dt: float) -> None:
        on_ground = self.position[2] >= -1e-3
        if not self.armed:
            self.velocity[:] = 0.0
            return
        v_cmd = np.zeros(3)
        if self.mode == "LAND":
            v_cmd = np.array([0.0, 0.0, self.params["LAND_SPEED"] / 100.0])
            if on_ground and self.velocity[2] >= 0:
                self.armed = False
                self.velocity[:] = 0.0
                self.position[2] = 0.0
                return
        elif self.mode == "GUIDED":
            if self._vel_target is not None:
                v_cmd = self._vel_target.copy()
            if self._pos_target is not None:
                v_cmd = v_cmd + 1.2 * (self._pos_target - self.position)
            if self._yaw_target is not None:
                e = (self._yaw_target - self.yaw + math.pi) % (2 * math.pi) - math.pi
                self.yaw += max(-1.5 * dt, min(1.5 * dt, 2.0 * e * dt))
        h = math.hypot(v_cmd[0], v_cmd[1])
        if h > self.max_speed:
            v_cmd[:2] *= self.max_speed / h
        v_cmd[2] = max(-self.climb_rate, min(self.climb_rate, v_cmd[2]))
        self.velocity += (v_cmd - self.velocity) * min(1.0, dt / 0.3)
        self.position += self.velocity * dt
        if self.position[2] > 0.0:           # the ground (NED: z down)
            self.position[2] = 0.0
            self.velocity[2] = min(self.velocity[2], 0.0)
            self.velocity[:2] = 0.0

    def position_enu(self) -> np.ndarray:
        """Position in the world frame (z up)."""
        with self._lock:
            p = self.position
            return np.array([p[1], p[0], -p[2]])
