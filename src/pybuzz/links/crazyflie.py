"""``CrazyflieLink``: a :class:`~pybuzz.links.base.Link` on the real cflib.

Frames and units: the Crazyflie world frame is already right-handed z-up in
metres, so positions pass through; the generic commander takes yaw in
degrees (converted here), the high-level commander radians.

Two ways to connect:

* ``light=True`` (default; motion-capture swarms): open the link driver and do
  the platform/protocol handshake only — no log/parameter TOC download.  The
  state comes from the positions you feed with :meth:`send_external_position`
  (or :meth:`set_pose`); parameters are written by name
  (``param.set_value_raw``, the firmware's set-by-name), so no TOC is needed.
* ``light=False``: cflib's full connect (TOCs, parameter values); the link
  then streams ``stateEstimate.*`` log blocks into :attr:`state` and uses
  ``param.set_value`` / ``get_value``.

Streaming vs. high level: low-level setpoints (priority 2 in the firmware's
commander) shadow the high-level commander (priority 1).  Before any
high-level command the link therefore sends ``notify_setpoint_stop`` so the
high-level commander takes over at once instead of after the watchdog.

cflib is imported lazily: ``import pybuzz.links.crazyflie`` works without it;
:meth:`CrazyflieLink.open` raises ``ImportError`` naming the extra.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Dict, Optional, Sequence

import numpy as np

from .base import Link, LinkError, LinkTimeout, Setpoint, VehicleState, Vec3, _vec3

__all__ = ["CrazyflieLink", "PARAM_TYPES", "init_cflib"]

logger = logging.getLogger(__name__)

#: types (cflib ParamTocElement codes) of parameters writable in light mode
PARAM_TYPES: Dict[str, int] = {
    "commander.enHighLevel": 0x08, "stabilizer.estimator": 0x08,
    "stabilizer.controller": 0x08, "stabilizer.stop": 0x08,
    "kalman.resetEstimation": 0x08, "kalman.initialX": 0x06, "kalman.initialY": 0x06,
    "kalman.initialZ": 0x06, "kalman.initialYaw": 0x06, "locSrv.extPosStdDev": 0x06,
    "locSrv.extQuatStdDev": 0x06, "posCtlPid.xyVelMax": 0x06, "posCtlPid.zVelMax": 0x06,
    "hlCommander.vtoff": 0x06, "hlCommander.vland": 0x06, "supervisor.tmblChckEn": 0x08,
    "ring.effect": 0x08, "led.bitmask": 0x08,
}

_init_lock = threading.Lock()


def init_cflib(emulator: bool = True) -> None:
    """``cflib.crtp.init_drivers()`` once, plus the ``emu://`` driver if asked."""
    try:
        import cflib.crtp
    except ImportError as exc:  # pragma: no cover - exercised without cflib
        raise ImportError("CrazyflieLink needs cflib: pip install 'pybuzz[crazyflie]'") from exc
    with _init_lock:
        if not cflib.crtp.CLASSES:
            cflib.crtp.init_drivers()
    if emulator:
        from .emulated.driver import register
        register()


class CrazyflieLink(Link):
    """One Crazyflie reached through cflib (``radio://``, ``udp://``, ``emu://`` ...).

    ``rate`` is the setpoint re-send rate (Hz, default 20: well inside the
    firmware's 0.5 s watchdog).  ``takeoff_speed`` / ``land_speed`` / ``speed``
    (m/s) give the durations of high-level commands when none is passed.
    ``auto_stream`` starts the background re-send thread on open.
    """

    @property
    def alive(self) -> bool:
        """Open, heard, and cflib still has its driver (a link error drops it)."""
        cf = getattr(self, "cf", None)
        if cf is None or getattr(cf, "link", None) is None:
            return False
        return super().alive

    DEFAULT_RATE = 20.0

    def __init__(self, uri: str, *, light: bool = True, rate: Optional[float] = None,
                 auto_stream: bool = True, takeoff_speed: float = 0.5,
                 land_speed: float = 0.3, speed: float = 0.5, log_period: float = 0.05,
                 rw_cache: Optional[str] = None) -> None:
        super().__init__(uri, rate=rate)
        self.light = light
        self.auto_stream = auto_stream
        self.takeoff_speed = takeoff_speed
        self.land_speed = land_speed
        self.speed = speed
        self.log_period = log_period
        self._rw_cache = rw_cache
        self.cf: Any = None
        self._state = VehicleState()
        self._state_lock = threading.Lock()
        self._log_conf: Any = None
        self._hl_target_z = 0.0

    # ------------------------------------------------------------------ connect
    def open(self, timeout: float = 5.0) -> None:
        if self._open:
            return
        init_cflib()
        from cflib.crazyflie import Crazyflie
        self.cf = Crazyflie(rw_cache=self._rw_cache)
        done = threading.Event()
        failure: list = []

        def failed(uri: str, msg: str) -> None:
            if self._open:
                # After a light connect cflib never reaches its CONNECTED state, so a
                # link error later is reported as connection_failed, not _lost.
                self._lost(uri, msg)
                return
            failure.append(msg)
            done.set()

        self.cf.connection_failed.add_callback(failed)
        self.cf.connection_lost.add_callback(self._lost)
        try:
            if self.light:
                self._light_connect(done.set, failed)
            else:
                self.cf.connected.add_callback(lambda uri: done.set())
                self.cf.open_link(self.uri)
            if not done.wait(timeout):
                raise LinkTimeout(f"{self.uri}: no answer within {timeout:g} s")
            if failure:
                raise LinkError(f"{self.uri}: connection failed: {failure[0].splitlines()[0]}")
        except BaseException:
            self._teardown(2.0)
            raise
        self._open = True
        with self._state_lock:
            self._state.connected = True
        if not self.light:
            self._start_logging()
        if self.auto_stream:
            self.start_streaming()

    def _light_connect(self, on_done: Any, on_failed: Any) -> None:
        """Driver + platform/protocol handshake only (what cflib's open_link does first)."""
        import cflib.crtp
        from cflib.crazyflie import State
        cf = self.cf
        cf.connection_requested.call(self.uri)
        cf.state = State.INITIALIZED
        cf.link_uri = self.uri
        cf.link = cflib.crtp.get_link_driver(
            self.uri, cf.link_statistics.radio_link_statistics_callback, cf._link_error_cb)
        if cf.link is None:
            on_failed(self.uri, f"No driver found or malformed URI: {self.uri}")
            return
        if not cf.incoming.is_alive():
            cf.incoming.start()
        cf.packet_received.add_callback(cf._check_for_initial_packet_cb)
        cf.platform.fetch_platform_informations(on_done)

    def _lost(self, uri: str, msg: str) -> None:
        logger.warning("%s: connection lost: %s", uri, msg)
        with self._state_lock:
            self._state.connected = False

    def _teardown(self, timeout: float) -> None:
        cf, self.cf = self.cf, None
        if cf is None:
            return
        try:
            if self._log_conf is not None:
                try:
                    self._log_conf.stop()
                except Exception:  # the link may already be gone
                    pass
                self._log_conf = None
            th = threading.Thread(target=cf.close_link, daemon=True)
            th.start()
            th.join(timeout)
            if th.is_alive():
                logger.warning("%s: close_link did not finish in %g s", self.uri, timeout)
        finally:
            with self._state_lock:
                self._state.connected = False

    def _do_close(self, timeout: float) -> None:
        self._teardown(timeout)

    # ------------------------------------------------------------------ telemetry
    def _start_logging(self) -> None:
        from cflib.crazyflie.log import LogConfig
        conf = LogConfig(name="pybuzz_state", period_in_ms=max(10, int(self.log_period * 1000)))
        for v in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z"):
            conf.add_variable(v, "float")
        for v in ("stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz"):
            conf.add_variable(v, "FP16")      # one block must fit 26 bytes
        conf.add_variable("stateEstimate.yaw", "FP16")
        conf.add_variable("supervisor.info", "uint16_t")
        self.cf.log.add_config(conf)
        conf.data_received_cb.add_callback(self._on_log)
        conf.start()
        self._log_conf = conf

    def _on_log(self, timestamp: int, data: Dict[str, float], conf: Any) -> None:
        with self._state_lock:
            s = self._state
            s.position = np.array([data["stateEstimate.x"], data["stateEstimate.y"],
                                   data["stateEstimate.z"]])
            s.velocity = np.array([data["stateEstimate.vx"], data["stateEstimate.vy"],
                                   data["stateEstimate.vz"]])
            s.yaw = math.radians(data["stateEstimate.yaw"])
            bits = int(data["supervisor.info"])
            s.armed = bool(bits & 0b10)
            s.flying = bool(bits & 0b10000)
            s.timestamp = time.monotonic()

    @property
    def state(self) -> VehicleState:
        with self._state_lock:
            return self._state.copy()

    def set_pose(self, position: Vec3, yaw: Optional[float] = None,
                 velocity: Optional[Vec3] = None) -> None:
        """Record a pose measured outside the vehicle (motion capture) as the state."""
        p = _vec3(position, "position")
        with self._state_lock:
            self._state.position = p
            if yaw is not None:
                self._state.yaw = float(yaw)
            if velocity is not None:
                self._state.velocity = _vec3(velocity, "velocity")
            self._state.timestamp = time.monotonic()

    # ------------------------------------------------------------------ commands
    def _cflib(self) -> Any:
        self._require_open()
        cf = self.cf
        if cf is None:
            raise LinkError(f"{self.uri}: link lost")
        return cf

    def arm(self, timeout: float = 2.0) -> None:
        cf = self._cflib()
        cf.supervisor.send_arming_request(True)
        with self._state_lock:
            self._state.armed = True

    def disarm(self, timeout: float = 2.0) -> None:
        cf = self._cflib()
        self.release_setpoint()
        cf.supervisor.send_arming_request(False)
        with self._state_lock:
            self._state.armed = False

    def emergency_stop(self) -> None:
        """Cut the motors at once (the vehicle locks until rebooted / recovered)."""
        self.release_setpoint()
        self._cflib().supervisor.send_emergency_stop()

    def _duration(self, distance: float, speed: float, duration: Optional[float]) -> float:
        if duration is not None:
            if duration <= 0:
                raise ValueError("duration must be > 0")
            return float(duration)
        return max(1.0, abs(distance) / max(speed, 1e-3))

    def takeoff(self, height: float, duration: Optional[float] = None) -> None:
        cf = self._cflib()
        self._end_streaming_for_command()
        z0 = float(self.state.position[2])
        d = self._duration(height - z0, self.takeoff_speed, duration)
        cf.high_level_commander.takeoff(float(height), d)
        self._hl_target_z = float(height)

    def land(self, height: float = 0.0, duration: Optional[float] = None) -> None:
        cf = self._cflib()
        self._end_streaming_for_command()
        z0 = float(self.state.position[2])
        d = self._duration(z0 - height, self.land_speed, duration)
        cf.high_level_commander.land(float(height), d)

    def go_to(self, position: Vec3, yaw: Optional[float] = None,
              duration: Optional[float] = None, relative: bool = False) -> None:
        cf = self._cflib()
        p = _vec3(position, "position")
        self._end_streaming_for_command()
        st = self.state
        dist = float(np.linalg.norm(p if relative else p - st.position))
        d = self._duration(dist, self.speed, duration)
        y = (0.0 if relative else st.yaw) if yaw is None else float(yaw)
        cf.high_level_commander.go_to(float(p[0]), float(p[1]), float(p[2]), y, d,
                                      relative=relative)

    def stop(self) -> None:
        """High-level stop: motors off (use after :meth:`land` has finished)."""
        cf = self._cflib()
        self._end_streaming_for_command()
        cf.high_level_commander.stop()

    def send_external_position(self, position: Vec3,
                               orientation: Optional[Sequence[float]] = None) -> None:
        cf = self._cflib()
        p = _vec3(position, "position")
        if orientation is None:
            cf.extpos.send_extpos(float(p[0]), float(p[1]), float(p[2]))
        else:
            q = [float(c) for c in orientation]
            if len(q) != 4:
                raise ValueError("orientation must be a quaternion x, y, z, w")
            cf.extpos.send_extpose(float(p[0]), float(p[1]), float(p[2]), *q)
            self.set_pose(p, yaw=math.atan2(2 * (q[3] * q[2] + q[0] * q[1]),
                                            1 - 2 * (q[1] * q[1] + q[2] * q[2])))
            return
        self.set_pose(p)

    # ------------------------------------------------------------------ parameters
    def set_param(self, name: str, value: Any, timeout: float = 2.0) -> None:
        cf = self._cflib()
        if self.light:
            t = PARAM_TYPES.get(name)
            if t is None:
                raise LinkError(f"{self.uri}: parameter {name!r} has no known type "
                                "(light connect writes by name; use light=False)")
            v = float(value) if t in (0x05, 0x06, 0x07) else int(value)
            cf.param.set_value_raw(name, t, v)
            return
        done = threading.Event()

        def cb(n: str, v: str) -> None:
            done.set()

        group, _, short = name.partition(".")
        cf.param.add_update_callback(group=group, name=short, cb=cb)
        try:
            try:
                cf.param.set_value(name, str(value))
            except KeyError as exc:
                raise LinkError(f"{self.uri}: unknown parameter {name!r}") from exc
            except AttributeError as exc:
                raise LinkError(f"{self.uri}: parameter {name!r} is read-only") from exc
            if not done.wait(timeout):
                raise LinkTimeout(f"{self.uri}: no confirmation of {name} within {timeout:g} s")
        finally:
            cf.param.remove_update_callback(group=group, name=short, cb=cb)

    def get_param(self, name: str, timeout: float = 2.0) -> Any:
        cf = self._cflib()
        if self.light:
            raise LinkError(f"{self.uri}: reading parameters needs the full connect "
                            "(light=False)")
        if not cf.param._initialized.wait(timeout):
            raise LinkTimeout(f"{self.uri}: parameter values not received in {timeout:g} s")
        group, _, short = name.partition(".")
        try:
            return cf.param.values[group][short]
        except KeyError as exc:
            raise LinkError(f"{self.uri}: unknown parameter {name!r}") from exc

    # ------------------------------------------------------------------ streaming
    def _send_setpoint(self, sp: Setpoint) -> None:
        cf = self.cf
        if cf is None:
            return
        x, y, z = sp.vector
        if sp.kind == "position":
            yaw = self.state.yaw if sp.yaw is None else sp.yaw
            cf.commander.send_position_setpoint(x, y, z, math.degrees(yaw))
        else:
            cf.commander.send_velocity_world_setpoint(x, y, z, math.degrees(sp.yaw_rate))

    def _end_streaming(self) -> None:
        cf = self.cf
        if cf is not None:
            # let the high-level commander (lower priority) take over right away
            cf.commander.send_notify_setpoint_stop()
