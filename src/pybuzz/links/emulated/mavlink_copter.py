"""An emulated MAVLink copter (ArduCopter-style) on loopback UDP.

It uses pymavlink's own connection and message classes, so what it accepts is
what real pymavlink code, MAVProxy and QGroundControl send.

Links: the copter listens on ``udpin:127.0.0.1:port`` (clients connect with
``udpout:127.0.0.1:port`` and must send first; every client heard in the last
few seconds gets the telemetry) and, for each of ``outputs``
(``udpout:HOST:PORT``), also pushes everything to a listening ground station
and accepts its replies.  Replies go to every link.

Telemetry: ``HEARTBEAT`` (1 Hz, quadrotor / ArduPilot, armed flag, custom
mode), ``SYS_STATUS`` (sensors healthy, 12.6 V battery), ``GPS_RAW_INT``
(3D fix), ``GLOBAL_POSITION_INT`` (latitude/longitude from the home position
and the local offset), ``LOCAL_POSITION_NED``, ``ATTITUDE``, ``VFR_HUD`` and
``EXTENDED_SYS_STATE`` (landed state) at ``telemetry_rate``; ``HOME_POSITION``
and ``GPS_GLOBAL_ORIGIN`` every 5 s and on request.

Accepted: ``COMMAND_LONG`` / ``COMMAND_INT`` (``DO_SET_MODE``,
``COMPONENT_ARM_DISARM``, ``NAV_TAKEOFF``, ``NAV_LAND``,
``NAV_RETURN_TO_LAUNCH``, ``DO_REPOSITION``, ``CONDITION_YAW``,
``DO_CHANGE_SPEED``, ``SET_MESSAGE_INTERVAL``, ``REQUEST_MESSAGE``,
``REQUEST_AUTOPILOT_CAPABILITIES``, ``GET_HOME_POSITION``), each answered
with ``COMMAND_ACK``; ``SET_MODE``; ``SET_POSITION_TARGET_LOCAL_NED`` (local,
local-offset and body-offset frames) and ``SET_POSITION_TARGET_GLOBAL_INT``
in GUIDED; a guided "fly to" ``MISSION_ITEM(_INT)`` with ``current=2``;
``MISSION_REQUEST_LIST`` (answered with an empty mission -- flight is
mission-free); ``REQUEST_DATA_STREAM``; ``PARAM_REQUEST_LIST`` /
``PARAM_REQUEST_READ`` / ``PARAM_SET``; ``VISION_POSITION_ESTIMATE``
(counted); MAVLink-FTP requests are refused (``NAK``, file not found), so
ground stations read parameters with the parameter protocol.

Rules follow ArduCopter: take-off needs GUIDED and armed; position targets are
obeyed in GUIDED only; LAND descends and disarms on the ground; RTL climbs to
``RTL_ALT`` (cm), flies home and lands.  Dynamics: velocity follows the
commanded velocity with a first-order lag, speed capped (a kinematic
multicopter).  Frames: ``origin`` (latitude, longitude, altitude) is the
local NED origin (``GPS_GLOBAL_ORIGIN``); the copter starts ``start_east``
metres east of it and its home is where it starts.  The copters of
``pybuzz emulate mavlink`` share copter 0's origin, so their
``LOCAL_POSITION_NED`` are in one frame (copter ``k`` starts at
``(0, k * spacing, 0)``), and each has its own ``HOME_POSITION``.

pymavlink is imported when an :class:`EmulatedCopter` is created.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

__all__ = ["EmulatedCopter", "COPTER_MODES", "DEFAULT_HOME", "ned_to_global"]

logger = logging.getLogger(__name__)

#: ArduCopter custom mode numbers used here
COPTER_MODES: Dict[str, int] = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4,
                                "LOITER": 5, "RTL": 6, "LAND": 9, "POSHOLD": 16, "BRAKE": 17}
#: modes in which the emulated copter holds its position when nothing else applies
_HOLD_MODES = ("ALT_HOLD", "LOITER", "POSHOLD", "BRAKE", "STABILIZE", "AUTO")

#: latitude, longitude (degrees) and altitude (m above sea level) of the
#: default home: the site ArduPilot's simulator starts at
DEFAULT_HOME: Tuple[float, float, float] = (-35.363261, 149.165230, 584.0)
_EARTH_RADIUS = 6378137.0

_IGNORE_POS = 0b111
_IGNORE_VEL = 0b111000
_IGNORE_YAW = 1 << 10
_IGNORE_YAW_RATE = 1 << 11

# MAV_FRAME values
_FRAME_GLOBAL = 0
_FRAME_LOCAL_NED = 1
_FRAME_GLOBAL_RELATIVE_ALT = 3
_FRAME_LOCAL_OFFSET_NED = 7
_FRAME_BODY_NED = 8
_FRAME_BODY_OFFSET_NED = 9
_FRAME_GLOBAL_INT = 5
_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
_FRAME_GLOBAL_TERRAIN_ALT = 10
_FRAME_GLOBAL_TERRAIN_ALT_INT = 11
_RELATIVE_FRAMES = (_FRAME_GLOBAL_RELATIVE_ALT, _FRAME_GLOBAL_RELATIVE_ALT_INT,
                    _FRAME_GLOBAL_TERRAIN_ALT, _FRAME_GLOBAL_TERRAIN_ALT_INT)


def ned_to_global(home: Sequence[float],
                  ned: "Sequence[float] | np.ndarray") -> Tuple[float, float, float]:
    """Latitude, longitude (degrees) and altitude (m) of a NED offset from ``home``.

    A flat-earth approximation, accurate to centimetres over a few kilometres.
    """
    lat0, lon0, alt0 = home
    lat = lat0 + math.degrees(ned[0] / _EARTH_RADIUS)
    lon = lon0 + math.degrees(ned[1] / (_EARTH_RADIUS * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - ned[2]


def global_to_ned(home: Sequence[float], lat: float, lon: float, alt: float) -> np.ndarray:
    """The NED offset from ``home`` of a latitude/longitude/altitude (inverse of the above)."""
    lat0, lon0, alt0 = home
    n = math.radians(lat - lat0) * _EARTH_RADIUS
    e = math.radians(lon - lon0) * _EARTH_RADIUS * math.cos(math.radians(lat0))
    return np.array([n, e, alt0 - alt])


class EmulatedCopter:
    """A copter at ``udpin:127.0.0.1:port`` (``port=0`` picks a free port).

    Attributes (NED from the local origin, as on board): ``position``,
    ``velocity``, ``yaw``; ``armed``, ``mode``; ``received`` counts messages
    by type; ``origin`` and ``home`` are (lat, lon, alt), ``home_local`` the
    home's NED position.
    """

    def __init__(self, port: int = 0, *, system_id: int = 1, host: str = "127.0.0.1",
                 dt: float = 0.02, telemetry_rate: float = 20.0, max_speed: float = 3.0,
                 climb_rate: float = 1.5, responsive: bool = True,
                 origin: Sequence[float] = DEFAULT_HOME, start_east: float = 0.0,
                 outputs: Sequence[str] = (), client_timeout: float = 5.0) -> None:
        from pymavlink import mavutil
        if not host.startswith("127.") and host != "localhost":
            raise ValueError("the emulator serves loopback addresses only")
        self._mavutil = mavutil
        self.m = mavutil.mavlink_connection(f"udpin:{host}:{port}", source_system=system_id,
                                            source_component=1, udp_timeout=client_timeout)
        self.links: List[Any] = [self.m]
        try:
            for out in outputs:
                if not out.startswith("udpout:"):
                    raise ValueError(f"output {out!r}: expected udpout:HOST:PORT")
                self.links.append(mavutil.mavlink_connection(
                    out, source_system=system_id, source_component=1))
        except BaseException:
            for link in self.links:
                link.close()
            raise
        self.port: int = self.m.port.getsockname()[1]
        self.uri = f"udpout:{host}:{self.port}"
        self.system_id = system_id
        self.dt = dt
        self.telemetry_period = 1.0 / telemetry_rate
        self.max_speed = max_speed
        self.climb_rate = climb_rate
        self.responsive = responsive
        self.origin: Tuple[float, float, float] = (float(origin[0]), float(origin[1]),
                                                   float(origin[2]))
        self.home_local = np.array([0.0, float(start_east), 0.0])
        self.home: Tuple[float, float, float] = ned_to_global(self.origin, self.home_local)
        self.position = self.home_local.copy()
        self.velocity = np.zeros(3)
        self.yaw = 0.0
        self.armed = False
        self.mode = "STABILIZE"
        self.params: Dict[str, float] = {"WPNAV_SPEED": 500.0, "WPNAV_SPEED_UP": 250.0,
                                         "WPNAV_SPEED_DN": 150.0, "ARMING_CHECK": 1.0,
                                         "LAND_SPEED": 50.0, "RTL_ALT": 1500.0,
                                         "SYSID_THISMAV": float(system_id),
                                         "FRAME_CLASS": 1.0, "FRAME_TYPE": 1.0,
                                         "BATT_CAPACITY": 3300.0}
        self.received: Dict[str, int] = {}
        self.time = 0.0
        self._pos_target: Optional[np.ndarray] = None
        self._vel_target: Optional[np.ndarray] = None
        self._yaw_target: Optional[float] = None
        self._speed_limit: Optional[float] = None
        self._rtl_stage = ""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._next_hb = 0.0
        self._next_tel = 0.0
        self._next_home = 0.0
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
        for link in self.links:
            link.close()

    def __enter__(self) -> "EmulatedCopter":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # ------------------------------------------------------------------ loop
    def _loop(self) -> None:
        nxt = time.monotonic()
        while not self._stop.is_set():
            for link in self.links:
                for _ in range(200):            # bounded: never starve the physics
                    try:
                        msg = link.recv_msg()
                    except (ConnectionError, OSError):
                        msg = None
                    if msg is None:
                        break
                    if self.responsive:
                        try:
                            self._handle(msg)
                        except Exception:       # one odd message must not kill the vehicle
                            logger.exception("copter %d: handling %s failed",
                                             self.system_id, msg.get_type())
            with self._lock:
                self._physics(self.dt)
                self.time += self.dt
            if self.responsive and self._has_peer():
                self._telemetry()
            nxt += self.dt
            delay = nxt - time.monotonic()
            if delay < -0.25:
                nxt = time.monotonic()
            self._stop.wait(max(0.0, delay))

    def _has_peer(self) -> bool:
        return bool(getattr(self.m, "clients", None)) or len(self.links) > 1

    def _send(self, name: str, *args: Any) -> None:
        """Encode ``name`` (e.g. ``heartbeat``) once per link and send it on each."""
        for link in self.links:
            getattr(link.mav, f"{name}_send")(*args)

    def _ms(self) -> int:
        return int((time.monotonic() - self._boot) * 1000) & 0xFFFFFFFF

    @property
    def landed(self) -> bool:
        return self.position[2] >= -0.05 and not (self.armed and self.velocity[2] < -0.05)

    def _telemetry(self) -> None:
        ml = self._mavutil.mavlink
        if self.time >= self._next_hb:
            self._next_hb = self.time + 1.0
            base = ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | ml.MAV_MODE_FLAG_STABILIZE_ENABLED
            if self.mode == "GUIDED":
                base |= ml.MAV_MODE_FLAG_GUIDED_ENABLED
            if self.armed:
                base |= ml.MAV_MODE_FLAG_SAFETY_ARMED
            self._send("heartbeat", ml.MAV_TYPE_QUADROTOR, ml.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                       COPTER_MODES[self.mode],
                       ml.MAV_STATE_ACTIVE if self.armed else ml.MAV_STATE_STANDBY)
            sensors = (ml.MAV_SYS_STATUS_SENSOR_3D_GYRO | ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | ml.MAV_SYS_STATUS_SENSOR_3D_MAG | ml.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | ml.MAV_SYS_STATUS_SENSOR_GPS | ml.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                       | ml.MAV_SYS_STATUS_SENSOR_BATTERY)
            # the fence bit is healthy (not breached) though no fence is fitted, as
            # ArduPilot reports it; ground stations announce a breach otherwise
            health = sensors | ml.MAV_SYS_STATUS_GEOFENCE
            self._send("sys_status", sensors, sensors, health, 200, 12600,
                       1000 if self.armed else 0, 95, 0, 0, 0, 0, 0, 0)
            self._send("gps_raw_int", int(time.time() * 1e6), 3, *self._global_int(),
                       80, 120, int(math.hypot(*self.velocity[:2]) * 100), 65535, 12)
        if self.time >= self._next_home:
            self._next_home = self.time + 5.0
            self._home_position()
        if self.time >= self._next_tel:
            self._next_tel = self.time + self.telemetry_period
            p, v = self.position, self.velocity
            ms = self._ms()
            lat, lon, alt = self._global_int()
            hdg = int(math.degrees(self.yaw) % 360 * 100)
            self._send("global_position_int", ms, lat, lon, alt,
                       int((self.home_local[2] - p[2]) * 1000),
                       int(v[0] * 100), int(v[1] * 100), int(v[2] * 100), hdg)
            self._send("local_position_ned", ms, p[0], p[1], p[2], v[0], v[1], v[2])
            self._send("attitude", ms, 0.0, 0.0, self.yaw, 0.0, 0.0, 0.0)
            self._send("vfr_hud", float(math.hypot(*v[:2])), float(math.hypot(*v[:2])),
                       int(math.degrees(self.yaw) % 360), 50 if self.armed else 0,
                       float(self.origin[2] - p[2]), float(-v[2]))
            landed = (ml.MAV_LANDED_STATE_ON_GROUND if self.landed else
                      ml.MAV_LANDED_STATE_IN_AIR)
            self._send("extended_sys_state", ml.MAV_VTOL_STATE_UNDEFINED, landed)

    def _global_int(self) -> Tuple[int, int, int]:
        lat, lon, alt = ned_to_global(self.origin, self.position)
        return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000))

    def _home_position(self) -> None:
        def e7(pos: Sequence[float]) -> Tuple[int, int, int]:
            return int(round(pos[0] * 1e7)), int(round(pos[1] * 1e7)), int(round(pos[2] * 1000))
        h = self.home_local
        self._send("home_position", *e7(self.home), float(h[0]), float(h[1]), float(h[2]),
                   [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        self._send("gps_global_origin", *e7(self.origin))

    def _ack(self, command: int, result: int) -> None:
        self._send("command_ack", command, result)

    def _handle(self, msg: Any) -> None:
        t = msg.get_type()
        if t == "BAD_DATA":
            return
        self.received[t] = self.received.get(t, 0) + 1
        target = getattr(msg, "target_system", self.system_id)
        if target not in (0, self.system_id):
            return
        with self._lock:
            if t in ("COMMAND_LONG", "COMMAND_INT"):
                self._command(msg, t == "COMMAND_INT")
            elif t == "SET_MODE":
                self._set_mode_number(int(msg.custom_mode))
            elif t == "SET_POSITION_TARGET_LOCAL_NED":
                self._local_target(msg)
            elif t == "SET_POSITION_TARGET_GLOBAL_INT":
                self._global_target(msg)
            elif t in ("MISSION_ITEM", "MISSION_ITEM_INT"):
                self._mission_item(msg, t == "MISSION_ITEM_INT")
            elif t == "MISSION_REQUEST_LIST":
                self._send("mission_count", msg.get_srcSystem(), msg.get_srcComponent(), 0,
                           getattr(msg, "mission_type", 0))
            elif t == "PARAM_SET":
                name = self._param_name(msg.param_id)
                if name in self.params:
                    self.params[name] = float(msg.param_value)
                    self._param_value(name)
            elif t == "PARAM_REQUEST_READ":
                names = sorted(self.params)
                name = self._param_name(msg.param_id)
                if not name and 0 <= msg.param_index < len(names):
                    name = names[msg.param_index]
                if name in self.params:
                    self._param_value(name)
            elif t == "PARAM_REQUEST_LIST":
                for name in sorted(self.params):
                    self._param_value(name)
            elif t == "REQUEST_DATA_STREAM":
                pass                        # telemetry streams are always on
            elif t == "FILE_TRANSFER_PROTOCOL":
                self._ftp_nak(msg)

    def _ftp_nak(self, msg: Any) -> None:
        """Refuse every MAVLink-FTP request (no files here), so a ground station
        falls back to the parameter protocol at once instead of timing out."""
        req = bytes(msg.payload)
        if len(req) < 12:
            return
        seq = (req[0] | (req[1] << 8)) + 1
        nak = bytearray(251)
        nak[0:2] = (seq & 0xFFFF).to_bytes(2, "little")
        nak[2] = req[2]                     # session
        nak[3] = 129                        # NAK
        nak[4] = 1                          # one data byte: the error
        nak[5] = req[3]                     # the refused opcode
        nak[12] = 10                        # FileNotFound
        self._send("file_transfer_protocol", 0, msg.get_srcSystem(), msg.get_srcComponent(),
                   list(nak))

    @staticmethod
    def _param_name(raw: Any) -> str:
        name = raw if isinstance(raw, str) else raw.decode("latin-1")
        return name.rstrip("\0")

    def _param_value(self, name: str) -> None:
        names = sorted(self.params)
        self._send("param_value", name.encode(), self.params[name],
                   self._mavutil.mavlink.MAV_PARAM_TYPE_REAL32, len(names), names.index(name))

    def _set_mode_number(self, number: int) -> bool:
        for name, n in COPTER_MODES.items():
            if n == number:
                if name != self.mode:
                    self.mode = name
                    self._pos_target = self._vel_target = None
                    self._yaw_target = None
                    if name in ("LOITER", "POSHOLD", "BRAKE", "ALT_HOLD", "GUIDED"):
                        self._pos_target = self.position.copy()
                    self._rtl_stage = "climb" if name == "RTL" else ""
                return True
        return False

    def _set_armed(self, arm: bool) -> None:
        self.armed = arm
        self._pos_target = self.position.copy() if arm and self.mode == "GUIDED" else None
        self._vel_target = None
        self._yaw_target = None

    # -- guided targets ---------------------------------------------------------------
    def _local_target(self, msg: Any) -> None:
        if self.mode != "GUIDED":
            return
        frame = int(msg.coordinate_frame)
        mask = int(msg.type_mask)
        pos = None if mask & _IGNORE_POS == _IGNORE_POS else np.array([msg.x, msg.y, msg.z])
        vel = None if mask & _IGNORE_VEL == _IGNORE_VEL else np.array([msg.vx, msg.vy, msg.vz])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        body = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        if frame == _FRAME_LOCAL_NED:
            pass
        elif frame == _FRAME_LOCAL_OFFSET_NED:
            pos = None if pos is None else self.position + pos
        elif frame in (_FRAME_BODY_NED, _FRAME_BODY_OFFSET_NED):
            if pos is not None:
                pos = self.position + body @ pos
            if vel is not None:
                vel = body @ vel
        else:
            return
        self._pos_target, self._vel_target = pos, vel
        self._yaw_target = None if mask & _IGNORE_YAW else float(msg.yaw)

    def _global_target(self, msg: Any) -> None:
        if self.mode != "GUIDED":
            return
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        pos = None
        if mask & _IGNORE_POS != _IGNORE_POS:
            pos = self._global_point(msg.lat_int / 1e7, msg.lon_int / 1e7, float(msg.alt), frame)
        vel = None if mask & _IGNORE_VEL == _IGNORE_VEL else np.array([msg.vx, msg.vy, msg.vz])
        self._pos_target, self._vel_target = pos, vel
        self._yaw_target = None if mask & _IGNORE_YAW else float(msg.yaw)

    def _global_point(self, lat: float, lon: float, alt: float, frame: int) -> np.ndarray:
        """NED point of a global position; relative frames measure alt from home."""
        absolute = alt if frame not in _RELATIVE_FRAMES else self.home[2] + alt
        return global_to_ned(self.origin, lat, lon, absolute)

    def _mission_item(self, msg: Any, is_int: bool) -> None:
        """A guided-mode "fly to" (``current == 2``); real missions are not supported."""
        ml = self._mavutil.mavlink
        if int(msg.current) != 2:
            self._send("mission_ack", msg.get_srcSystem(), msg.get_srcComponent(),
                       ml.MAV_MISSION_UNSUPPORTED, getattr(msg, "mission_type", 0))
            return
        ok = self.mode == "GUIDED" and self.armed
        if ok:
            lat = msg.x / 1e7 if is_int else float(msg.x)
            lon = msg.y / 1e7 if is_int else float(msg.y)
            self._pos_target = self._global_point(lat, lon, float(msg.z), int(msg.frame))
            self._vel_target = None
        self._send("mission_ack", msg.get_srcSystem(), msg.get_srcComponent(),
                   ml.MAV_MISSION_ACCEPTED if ok else ml.MAV_MISSION_ERROR,
                   getattr(msg, "mission_type", 0))

    # -- commands -------------------------------------------------------------------
    def _command(self, msg: Any, is_int: bool) -> None:
        ml = self._mavutil.mavlink
        c = int(msg.command)
        ok, denied, failed = (ml.MAV_RESULT_ACCEPTED, ml.MAV_RESULT_DENIED,
                              ml.MAV_RESULT_FAILED)
        if c == ml.MAV_CMD_DO_SET_MODE:
            self._ack(c, ok if self._set_mode_number(int(msg.param2)) else failed)
        elif c == ml.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 >= 0.5:
                self._set_armed(True)
                self._ack(c, ok)
            elif self.position[2] < -0.05 and int(msg.param2) != 21196:   # airborne, not forced
                self._ack(c, denied)
            else:
                self._set_armed(False)
                self._ack(c, ok)
        elif c == ml.MAV_CMD_NAV_TAKEOFF:
            if self.mode != "GUIDED" or not self.armed:
                self._ack(c, failed)
            else:
                self._pos_target = np.array([self.position[0], self.position[1],
                                             -float(msg.z if is_int else msg.param7)])
                self._vel_target = None
                self._ack(c, ok)
        elif c == ml.MAV_CMD_NAV_LAND:
            self._set_mode_number(COPTER_MODES["LAND"])
            self._ack(c, ok)
        elif c == ml.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._set_mode_number(COPTER_MODES["RTL"])
            self._ack(c, ok)
        elif c == ml.MAV_CMD_DO_REPOSITION:
            if not self.armed:
                self._ack(c, failed)
                return
            self._set_mode_number(COPTER_MODES["GUIDED"])
            lat, lon = ((msg.x / 1e7, msg.y / 1e7) if is_int
                        else (float(msg.param5), float(msg.param6)))
            frame = int(msg.frame) if is_int else _FRAME_GLOBAL
            self._pos_target = self._global_point(lat, lon, float(msg.z if is_int else
                                                                  msg.param7), frame)
            self._vel_target = None
            if msg.param1 > 0:
                self._speed_limit = float(msg.param1)
            self._ack(c, ok)
        elif c == ml.MAV_CMD_CONDITION_YAW:
            angle = math.radians(float(msg.param1))
            if msg.param4 >= 0.5:                  # relative, direction in param3
                angle = self.yaw + angle * (-1.0 if msg.param3 < 0 else 1.0)
            self._yaw_target = angle
            self._ack(c, ok)
        elif c == ml.MAV_CMD_DO_CHANGE_SPEED:
            if msg.param2 > 0:
                self._speed_limit = float(msg.param2)
            self._ack(c, ok)
        elif c == ml.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(c, ok)                       # telemetry rates are fixed
        elif c == ml.MAV_CMD_GET_HOME_POSITION:
            self._ack(c, ok)
            self._home_position()
        elif c == ml.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(c, ok)
            self._autopilot_version()
        elif c == ml.MAV_CMD_REQUEST_MESSAGE:
            self._request_message(c, int(msg.param1))
        else:
            self._ack(c, ml.MAV_RESULT_UNSUPPORTED)

    def _request_message(self, c: int, msg_id: int) -> None:
        ml = self._mavutil.mavlink
        senders = {ml.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
                   ml.MAVLINK_MSG_ID_HOME_POSITION: self._home_position}
        fn = senders.get(msg_id)
        if fn is None and msg_id in (ml.MAVLINK_MSG_ID_HEARTBEAT, ml.MAVLINK_MSG_ID_SYS_STATUS,
                                     ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                     ml.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                     ml.MAVLINK_MSG_ID_ATTITUDE):
            self._next_hb = self._next_tel = self.time       # sent with the next step
            self._ack(c, ml.MAV_RESULT_ACCEPTED)
            return
        self._ack(c, ml.MAV_RESULT_ACCEPTED if fn else ml.MAV_RESULT_UNSUPPORTED)
        if fn:
            fn()

    def _autopilot_version(self) -> None:
        ml = self._mavutil.mavlink
        caps = (ml.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | ml.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | ml.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | ml.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | ml.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)
        self._send("autopilot_version", caps, 0x04050000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                   0, 0, self.system_id)

    # ------------------------------------------------------------------ dynamics
    def _physics(self, dt: float) -> None:
        on_ground = self.position[2] >= -1e-3
        if not self.armed:
            self.velocity[:] = 0.0
            return
        v_cmd = np.zeros(3)
        mode = self.mode
        if mode == "RTL":
            v_cmd = self._rtl()
            mode = "LAND" if self._rtl_stage == "land" else "RTL"
        if mode == "LAND":
            v_cmd = np.array([0.0, 0.0, self.params["LAND_SPEED"] / 100.0])
            if on_ground and self.velocity[2] >= 0:
                self._set_armed(False)
                self.velocity[:] = 0.0
                self.position[2] = 0.0
                return
        elif mode in ("GUIDED",) + _HOLD_MODES:
            if self._vel_target is not None:
                v_cmd = self._vel_target.copy()
            if self._pos_target is not None:
                v_cmd = v_cmd + 1.2 * (self._pos_target - self.position)
        if self._yaw_target is not None:
            e = (self._yaw_target - self.yaw + math.pi) % (2 * math.pi) - math.pi
            self.yaw += max(-1.5 * dt, min(1.5 * dt, 2.0 * e * dt))
            self.yaw = (self.yaw + math.pi) % (2 * math.pi) - math.pi
        cap = self.max_speed if self._speed_limit is None else min(self.max_speed,
                                                                   self._speed_limit)
        h = math.hypot(v_cmd[0], v_cmd[1])
        if h > cap:
            v_cmd[:2] *= cap / h
        v_cmd[2] = max(-self.climb_rate, min(self.climb_rate, v_cmd[2]))
        self.velocity += (v_cmd - self.velocity) * min(1.0, dt / 0.3)
        self.position += self.velocity * dt
        if self.position[2] > 0.0:           # the ground (NED: z down)
            self.position[2] = 0.0
            self.velocity[2] = min(self.velocity[2], 0.0)
            self.velocity[:2] = 0.0

    def _rtl(self) -> np.ndarray:
        """Velocity command of RTL: climb to RTL_ALT, fly home, then land."""
        rtl_alt = self.params["RTL_ALT"] / 100.0
        if self._rtl_stage == "climb":
            target_z = -max(rtl_alt, -self.position[2])
            if self.position[2] <= target_z + 0.1:
                self._rtl_stage = "return"
            return 1.2 * (np.array([self.position[0], self.position[1], target_z])
                          - self.position)
        if self._rtl_stage == "return":
            goal = np.array([self.home_local[0], self.home_local[1], self.position[2]])
            if float(np.linalg.norm(goal - self.position)) < 0.2:
                self._rtl_stage = "land"
            return 1.2 * (goal - self.position)
        return np.zeros(3)

    def position_enu(self) -> np.ndarray:
        """Position in the world frame (z up)."""
        with self._lock:
            p = self.position
            return np.array([p[1], p[0], -p[2]])
