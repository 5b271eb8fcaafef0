"""``GroundStation``: fly one Buzz script on a swarm of real or emulated vehicles.

>>> gs = GroundStation(script="formation.bzz", comm_range=2.0, rate_hz=20)  # doctest: +SKIP
>>> gs.add_crazyflie("emu://1", start=(0, 0, 0))                            # doctest: +SKIP
>>> gs.add_mavlink("udpout:127.0.0.1:14551")                                # doctest: +SKIP
>>> gs.run(duration=30)                                                     # doctest: +SKIP

One fixed-rate loop (``rate_hz``) does, every tick:

1. **sense** -- :class:`~pybuzz.groundstation.localisation.Localisation`:
   positions from the motion-capture frames (unlabeled markers given
   identities by :class:`~pybuzz.groundstation.mocap.MarkerTracker`), or
   from the links' telemetry (MAVLink, full-connect Crazyflies); an
   ``emu://`` Crazyflie created here is seen through a simulated mocap of
   its emulator;
2. **check** -- per vehicle: link lost, stale telemetry, low battery,
   geofence breach, identity lost -> that vehicle lands and leaves the
   swarm, the others carry on;
3. **feed** -- each mocap-localised vehicle gets its position
   (``send_external_position``);
4. **think** -- one :meth:`pybuzz.CommHub.step` (neighbours, messages, the
   sensor globals ``pose`` / ``flying`` / ``armed``, ``step()``), each
   robot's step supervised (instruction budget, wall-time watchdog);
5. **act** -- the commands of the robot I/O contract (:mod:`pybuzz.robot`)
   each VM gave in that step become setpoints, through the
   :class:`~pybuzz.groundstation.safety.SafetyFilter`, and every flying
   vehicle gets its streamed setpoint (one per vehicle per tick, also for a
   vehicle whose script failed: it holds its position, then lands).

Only two things cross to a vehicle: its position (external position feed)
and the setpoints derived from its VM's hook calls (plus the take-off and
landing the station itself commands).

Hook semantics (docs/hooks.md, the same as under ``pybuzz swarm``):
``goto(dx, dy[, dz])`` is a *target* offset from the current position in
the robot's frame, flown as a streamed position setpoint (ARGoS scripts call
it every step; re-planning an on-board ``go_to`` 20 times a second would
restart each plan from rest); its vertical offset is taken from the held
altitude, so 2-D scripts keep their height.  ``goto_abs`` / ``navigation``
are absolute targets (world frame), streamed the same way;
``set_velocity`` / ``velocity`` (robot frame; with two arguments the
altitude is held) and ``hover`` velocity setpoints; ``takeoff`` / ``land``
/ ``arm`` / ``disarm`` on-board commands.

Time: with only emulators created by the station the loop runs on a
:class:`~pybuzz.groundstation.clock.VirtualClock` (the emulators are
stepped instead of sleeping: fast and deterministic); otherwise in wall
clock time.  ``KeyboardInterrupt`` (Ctrl-C) during :meth:`run` lands every
vehicle before it propagates.
"""
from __future__ import annotations

import enum
import logging
import math
from concurrent.futures import Future, ThreadPoolExecutor
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import BuzzError
from ..links.base import Link, LinkError
from ..loader import load_module
from ..robot import Command
from .clock import Clock, VirtualClock, WallClock
from .localisation import Localisation
from .mocap import TRACKING, IdentityLost, MarkerTracker
from .safety import SafetyConfig, SafetyFilter

__all__ = ["GroundStation", "Vehicle", "VehicleStatus", "FlightReport", "GroundStationError"]

logger = logging.getLogger(__name__)

class VehicleStatus(str, enum.Enum):
    """Where a vehicle is in its life cycle (the station's state machine).

    ``idle`` -> ``connected`` -> ``taking off`` -> ``flying`` -> ``landing``
    -> ``landed``; ``lost`` (link dead: left to its own failsafe),
    ``failed`` (never flew: no position, script error at start-up) and
    ``timeout`` (did not answer at connect) end it early.  The values are
    plain strings, so ``v.status == "flying"`` works.
    """

    IDLE = "idle"
    CONNECTED = "connected"
    TAKING_OFF = "taking off"
    FLYING = "flying"
    LANDING = "landing"
    LANDED = "landed"
    LOST_LINK = "lost"
    FAILED = "failed"
    TIMEOUT = "timeout"

    def __str__(self) -> str:
        return self.value


IDLE = VehicleStatus.IDLE
CONNECTED = VehicleStatus.CONNECTED
TAKING_OFF = VehicleStatus.TAKING_OFF
FLYING = VehicleStatus.FLYING
LANDING = VehicleStatus.LANDING
LANDED = VehicleStatus.LANDED
LOST_LINK = VehicleStatus.LOST_LINK
FAILED = VehicleStatus.FAILED
TIMEOUT = VehicleStatus.TIMEOUT

_AIRBORNE = (TAKING_OFF, FLYING, LANDING)

#: default instruction budget of one robot's call into its VM (a formation
#: step takes a few thousand instructions)
DEFAULT_BUDGET = 5_000_000
#: the longest a whole tick may spend in the VMs (s): each robot's watchdog
#: is this shared among the vehicles, so the setpoint stream keeps its pace
#: whatever one script does
VM_TIME_PER_TICK = 0.1


class GroundStationError(BuzzError):
    """The ground station cannot go on (no vehicle connected, bad configuration)."""


@dataclass
class Vehicle:
    """One vehicle of the ground station (read its fields; do not write them)."""

    robot_id: int
    uri: str
    kind: str                                  # "crazyflie", "mavlink" or "link"
    link: Optional[Link] = None
    start: Optional[NDArray[np.float64]] = None
    source: str = "link"                       # "mocap" or "link"
    emulator: Any = None
    owns_emulator: bool = False
    status: str = IDLE
    reason: str = ""
    position: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    identity: str = "n/a"                      # mocap track status, or "n/a"
    mocap_index: Optional[int] = None
    vm: Any = None
    in_hub: bool = False
    flew: bool = False                         # reached "flying" at least once
    script_error: Optional[BaseException] = None  # why its VM stopped
    hold_until: Optional[float] = None         # loop time its script-error hold ends
    history: List[Command] = field(default_factory=list)  # commands applied (bounded)
    mode: Optional[str] = None                 # None, "position" or "velocity"
    setpoint: Optional[NDArray[np.float64]] = None   # last position setpoint sent
    target: Optional[NDArray[np.float64]] = None     # position goal asked by the VM
    target_yaw: Optional[float] = None
    velocity_cmd: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    yaw_rate: float = 0.0
    altitude: float = 0.0                      # held altitude for 2-D gotos
    last_update: float = -math.inf             # loop time of the last position update
    last_stamp: float = 0.0                    # the link's timestamp of that update
    status_changed: float = 0.0                # loop time of the last status change
    commands: int = 0                          # hook calls turned into setpoints
    executor: Optional[ThreadPoolExecutor] = None  # blocking commands (MAVLink)
    pending: Optional[Future] = None           # the command running on it

    @property
    def name(self) -> str:
        return f"R{self.robot_id} {self.uri}"

    @property
    def airborne(self) -> bool:
        return self.status in _AIRBORNE

    def status_text(self) -> str:
        p = self.position
        pos = ("(   ?,    ?,    ?)" if not np.all(np.isfinite(p))
               else f"({p[0]:+.2f},{p[1]:+.2f},{p[2]:+.2f})")
        extra = f" mocap={self.identity}" if self.source == "mocap" else ""
        why = f" [{self.reason}]" if self.reason and self.status in (
            LANDING, LANDED, LOST_LINK, FAILED, TIMEOUT) else ""
        return f"R{self.robot_id} {self.status.value:<10} {pos}{extra}{why}"

    @property
    def ok(self) -> bool:
        """True when the vehicle flew its behaviour and landed on request,
        with no failure of its link, its position or its script."""
        return (self.flew and self.status == LANDED and self.script_error is None
                and self.reason in ("", "landing requested", "script"))


@dataclass(frozen=True)
class FlightReport:
    """What :meth:`GroundStation.run` returns: one outcome per vehicle.

    ``outcomes``: ``{robot id: (status, reason)}`` at the end;
    ``failed``: ids of the vehicles that did not fly their behaviour to a
    requested landing (script error, lost link or marker, timeout...).
    ``bool(report)`` is true when every vehicle succeeded.
    """

    outcomes: Dict[int, Tuple[str, str]]
    failed: Tuple[int, ...]

    def __bool__(self) -> bool:
        return not self.failed

    def __str__(self) -> str:
        return "; ".join(f"R{rid} {st}" + (f" ({why})" if why else "")
                         for rid, (st, why) in self.outcomes.items())


OnIdentityLost = Union[str, Callable[[Vehicle], None]]


class GroundStation:
    """Runs one Buzz script on every vehicle through a :class:`pybuzz.CommHub`.

    Parameters
    ----------
    script:
        Anything :func:`pybuzz.load_module` takes (a ``.bzz`` / ``.bo`` path,
        Buzz source text, bytecode, a :class:`pybuzz.BuzzModule`); compiled
        once, at construction (a compile error or a missing file raises here).
    comm_range:
        Emulated communication range (m) of the hub.
    rate_hz:
        Loop rate: positions, VM steps and setpoints per second.
    clock:
        ``"auto"`` (virtual when every vehicle is an emulator created by the
        station, else wall), ``"wall"``, ``"virtual"`` or a
        :class:`~pybuzz.groundstation.clock.Clock`.
    safety:
        A :class:`SafetyConfig` (geofence, speed clamp, separation, battery,
        link timeout).
    takeoff_height, takeoff_timeout, land_timeout:
        Take-off height (m) and the longest waits (s, loop time) for
        take-off and landing.
    connect_timeout:
        Seconds each link may take to answer in :meth:`connect`.
    on_connect_error:
        ``"raise"`` (close everything, re-raise the link error) or
        ``"skip"`` (fly without that vehicle).
    mocap:
        Unlabeled marker source for vehicles localised by motion capture:
        an object with ``frame(t) -> (M, 3)`` or a callable ``f(t)``.
    mocap_gate, mocap_max_missing:
        Tracker gating distance (m) and frames of coasting before an
        identity is lost.
    mocap_noise:
        Noise (m) of the simulated mocap of the station's emulators.
    on_identity_lost:
        ``"land"`` (that vehicle lands, the others carry on), ``"raise"``
        (land all, raise :class:`IdentityLost` from :meth:`run`), or
        ``callable(vehicle)`` (called, then the vehicle lands).
    status:
        ``callable(station)`` after every tick (the CLI's status line).
    log:
        ``log(robot_id, line)`` for the scripts' ``log()``; default: printed
        on standard output as ``[R<id>] line``.
    vm_kwargs:
        More arguments for every :class:`pybuzz.BuzzVM` (``memory_limit``,
        ``max_depth`` ...).
    globals:
        Globals set in every VM before its ``init()`` (script parameters).
    hooks:
        More host functions, ``{name: callable}``, registered in every VM
        (sensors of your own...).  An exception raised by one stops that
        robot's script like any script error; the others fly on.
    budget, watchdog:
        Supervision of every robot's step: at most ``budget`` instructions
        per call into its VM, and ``watchdog`` seconds of wall time (default:
        0.1 s shared among the vehicles, at most 50 ms each), so the
        setpoint stream keeps its pace whatever one script does.
        ``budget=None`` and ``watchdog=0`` turn them off.
    on_script_error:
        What a vehicle whose script fails (error, runaway loop or recursion,
        memory cap, watchdog) does: ``"land"`` (hold its position for
        ``error_hold`` seconds, then land; the default) or ``"hold"`` (hold
        its position until the others land).  It leaves the swarm at once;
        the error is logged once with its script position.
    altitude_gain:
        Vertical speed per metre of altitude error (1/s) that holds the
        altitude of a two-argument ``set_velocity`` / ``velocity``.
    """

    def __init__(self, script: Union[str, bytes, os.PathLike], *, comm_range: float = 2.0,
                 rate_hz: float = 20.0, clock: Union[str, Clock] = "auto",
                 safety: Optional[SafetyConfig] = None, takeoff_height: float = 0.5,
                 takeoff_timeout: float = 10.0, land_timeout: float = 10.0,
                 connect_timeout: float = 5.0, on_connect_error: str = "raise",
                 mocap: Any = None, mocap_gate: float = 0.15, mocap_max_missing: int = 5,
                 mocap_noise: float = 0.0, on_identity_lost: OnIdentityLost = "land",
                 channel: Any = None, include_path: Optional[Sequence[str]] = None,
                 status: Optional[Callable[["GroundStation"], None]] = None,
                 log: Optional[Callable[[int, str], None]] = None,
                 vm_kwargs: Optional[Dict[str, Any]] = None,
                 globals: Optional[Dict[str, Any]] = None,
                 hooks: Optional[Dict[str, Callable[..., Any]]] = None,
                 budget: Optional[int] = DEFAULT_BUDGET, watchdog: Optional[float] = None,
                 on_script_error: str = "land", error_hold: float = 1.0,
                 altitude_gain: float = 1.0) -> None:
        if not rate_hz > 0:
            raise ValueError("rate_hz must be > 0")
        if rate_hz < 5.0:
            logger.warning("rate_hz=%g: Crazyflies level off after 0.5 s without a setpoint",
                           rate_hz)
        if on_connect_error not in ("raise", "skip"):
            raise ValueError("on_connect_error must be 'raise' or 'skip'")
        if not (on_identity_lost in ("land", "raise") or callable(on_identity_lost)):
            raise ValueError("on_identity_lost must be 'land', 'raise' or a callable")
        if isinstance(clock, str) and clock not in ("auto", "wall", "virtual"):
            raise ValueError("clock must be 'auto', 'wall', 'virtual' or a Clock")
        if on_script_error not in ("land", "hold"):
            raise ValueError("on_script_error must be 'land' or 'hold'")
        if budget is not None and budget < 1:
            raise ValueError("budget must be >= 1 instruction or None")
        if watchdog is not None and not watchdog >= 0:
            raise ValueError("watchdog must be >= 0 seconds (0: off) or None (default)")
        if not error_hold >= 0:
            raise ValueError("error_hold must be >= 0 seconds")
        self.include_path = list(include_path) if include_path else None
        self.module = load_module(script, include_path=self.include_path)
        self.bytecode: bytes = self.module.bytecode
        self.globals = dict(globals or {})
        self.hooks = dict(hooks or {})
        for name, fn in self.hooks.items():
            if not callable(fn):
                raise TypeError(f"hook {name!r} is not callable")
        self.budget = budget
        self.watchdog = watchdog
        self.on_script_error = on_script_error
        self.error_hold = float(error_hold)
        self.altitude_gain = float(altitude_gain)
        self.comm_range = float(comm_range)
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self._clock_choice = clock
        self.clock: Optional[Clock] = clock if isinstance(clock, Clock) else None
        self.safety = SafetyFilter(safety if safety is not None else SafetyConfig())
        self.takeoff_height = float(takeoff_height)
        self.takeoff_timeout = float(takeoff_timeout)
        self.land_timeout = float(land_timeout)
        self.connect_timeout = float(connect_timeout)
        self.on_connect_error = on_connect_error
        #: where each vehicle is (motion capture or telemetry)
        self.localisation = Localisation(mocap, gate=mocap_gate, max_missing=mocap_max_missing,
                                         noise=mocap_noise)
        #: the simulated mocap of the station's emulators (``hide`` a marker...)
        self.sim_mocap = self.localisation.sim_mocap
        self.on_identity_lost = on_identity_lost
        self.channel = channel
        self.status_cb = status
        self.log = log
        self.vm_kwargs = dict(vm_kwargs or {})
        self.vehicles: List[Vehicle] = []
        self.hub: Any = None
        self.ticks = 0
        self.phase = "idle"           # idle, connected, takeoff, flying, landing, closed
        self._runner: Any = None
        self._next_tick = 0.0
        self._pending_error: Optional[BaseException] = None
        self._hub_errors = 0
        self._close_pairs: set = set()
        self._t0 = 0.0

    # ------------------------------------------------------------------ setup
    def _next_id(self, robot_id: Optional[int], uri: str = "") -> int:
        used = {v.robot_id for v in self.vehicles}
        if any(v.uri == uri for v in self.vehicles) and uri:
            raise ValueError(f"{uri} is already a vehicle of this station")
        if robot_id is None:
            from ..links.emulated.driver import URI_RE

            m = URI_RE.match(uri)
            rid = int(m.group(1)) if m and int(m.group(1)) not in used else len(self.vehicles)
            while rid in used:
                rid += 1
        else:
            rid = int(robot_id)
        if rid in used:
            raise ValueError(f"robot id {rid} is already used")
        if not 0 <= rid <= 0xFFFF:
            raise ValueError(f"robot id {rid} is not in 0..65535")
        return rid

    def _add(self, v: Vehicle) -> Vehicle:
        if self.phase != "idle":
            raise GroundStationError("vehicles must be added before connect()")
        self.vehicles.append(v)
        return v

    def add_crazyflie(self, uri: str, *, robot_id: Optional[int] = None,
                      start: Optional[ArrayLike] = None, light: Optional[bool] = None,
                      **link_kwargs: Any) -> Vehicle:
        """Add a Crazyflie (``radio://``, ``udp://``, ``emu://N`` ...) through cflib.

        ``emu://N``: the emulator attached as ``emu://N`` is used, or one is
        created at ``start`` (default the origin) and stepped by the station;
        it is localised by a simulated mocap of the emulator.  Other
        Crazyflies (and emulators, when a ``mocap`` source is given) are
        localised by the ``mocap`` source (``light`` connect;
        ``start`` is then required, for the marker assignment) or, without a
        mocap source, by the on-board estimate (``light=False``, log blocks).
        """
        from ..links.crazyflie import CrazyflieLink
        from ..links.emulated.driver import URI_RE

        rid = self._next_id(robot_id, uri)
        st = None if start is None else np.asarray(start, dtype=float).reshape(3)
        emulator, owns = None, False
        m = URI_RE.match(uri)
        if m:
            from ..links.crazyflie import init_cflib
            from ..links.emulated import EmulatedCrazyflie
            from ..links.emulated import driver

            init_cflib()
            index = int(m.group(1))
            emulator = driver.attached().get(index)
            if emulator is None:
                emulator = EmulatedCrazyflie(index, position=tuple(st) if st is not None
                                             else (0.0, 0.0, 0.0))
                driver.attach(emulator)
                owns = True
            if st is None:
                st = emulator.position
        if light is None:
            light = emulator is not None or self.localisation.mocap is not None
        source = "mocap" if light else "link"
        if source == "mocap" and st is None:
            raise ValueError(f"{uri}: a mocap-localised Crazyflie needs its start position")
        link_kwargs.setdefault("auto_stream", False)
        link = CrazyflieLink(uri, light=light, **link_kwargs)
        v = Vehicle(rid, uri, "crazyflie", link, st, source, emulator, owns)
        if emulator is not None and self.localisation.mocap is None:
            em = emulator
            v.mocap_index = self.localisation.add_emulator(lambda: em.position)
        return self._add(v)

    def add_mavlink(self, uri: str, *, robot_id: Optional[int] = None,
                    start: Optional[ArrayLike] = None, use_mocap: bool = False,
                    **link_kwargs: Any) -> Vehicle:
        """Add a MAVLink vehicle (``udpout:127.0.0.1:14551``, ``udpin:``, ``tcp:``, serial)
        through pymavlink; localised by its telemetry, or by ``mocap`` (then fed
        as ``VISION_POSITION_ESTIMATE``) when ``use_mocap``."""
        from ..links.mavlink import MavlinkLink

        rid = self._next_id(robot_id, uri)
        link_kwargs.setdefault("auto_stream", False)
        link = MavlinkLink(uri[len("mavlink+"):] if uri.startswith("mavlink+") else uri,
                           **link_kwargs)
        st = None if start is None else np.asarray(start, dtype=float).reshape(3)
        if use_mocap and (self.localisation.mocap is None or st is None):
            raise ValueError(f"{uri}: use_mocap needs a mocap source and a start position")
        return self._add(Vehicle(rid, uri, "mavlink", link, st,
                                 "mocap" if use_mocap else "link"))

    def add_link(self, link: Link, *, robot_id: Optional[int] = None,
                 start: Optional[ArrayLike] = None, source: str = "link") -> Vehicle:
        """Add any (not yet opened) :class:`~pybuzz.links.Link`."""
        if source not in ("link", "mocap"):
            raise ValueError("source must be 'link' or 'mocap'")
        st = None if start is None else np.asarray(start, dtype=float).reshape(3)
        if source == "mocap" and st is None:
            raise ValueError("a mocap-localised vehicle needs its start position")
        return self._add(Vehicle(self._next_id(robot_id, link.uri), link.uri, "link", link, st,
                                 source))

    def vehicle(self, robot_id: int) -> Vehicle:
        for v in self.vehicles:
            if v.robot_id == robot_id:
                return v
        raise KeyError(robot_id)

    # ------------------------------------------------------------------ connect
    def _pick_clock(self) -> Clock:
        if self.clock is not None:
            return self.clock
        choice = self._clock_choice
        if choice == "auto":
            virtual = bool(self.vehicles) and all(v.owns_emulator for v in self.vehicles)
            choice = "virtual" if virtual else "wall"
        if choice == "virtual":
            clk = VirtualClock()
            for v in self.vehicles:
                if v.owns_emulator:
                    clk.add(v.emulator.step)
            return clk
        return WallClock()

    def connect(self) -> None:
        """Open every link, start the emulators, load one VM per vehicle, acquire positions.

        A link that does not answer within ``connect_timeout`` is reported
        (status ``timeout``) and, by ``on_connect_error``, re-raised after
        closing everything, or skipped.
        """
        if self.phase != "idle":
            return
        if not self.vehicles:
            raise GroundStationError("no vehicle: add some with add_crazyflie / add_mavlink")
        self._check_starts()
        try:
            self._connect()
        except BaseException:
            if self.phase != "closed":
                self.close()
            raise

    def _check_starts(self) -> None:
        """Refuse vehicles whose start positions are closer than the minimum
        separation (two vehicles at one spot: one marker, one collision)."""
        dmin = self.safety.config.min_separation or 0.0
        known = [v for v in self.vehicles if v.start is not None]
        for a in range(len(known)):
            for b in range(a + 1, len(known)):
                va, vb = known[a], known[b]
                assert va.start is not None and vb.start is not None
                d = float(np.linalg.norm(va.start - vb.start))
                if d < max(dmin, 1e-6):
                    p = va.start
                    raise GroundStationError(
                        f"{va.name} and {vb.name} start {d:.2f} m apart, near "
                        f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}): give each vehicle its own "
                        f"start= (at least {dmin:.2f} m apart, the minimum separation)")

    def _connect(self) -> None:
        self.clock = self._pick_clock()
        owned = [v.emulator for v in self.vehicles if v.owns_emulator]
        if owned and not self.clock.virtual:
            from ..links.emulated import EmulatorRunner
            self._runner = EmulatorRunner(owned).start()
        for v in self.vehicles:
            assert v.link is not None
            t0 = time.monotonic()
            try:
                v.link.open(self.connect_timeout)
            except (LinkError, OSError) as exc:
                v.status = TIMEOUT if isinstance(exc, TimeoutError) else FAILED
                v.reason = str(exc)
                logger.error("%s: %s", v.name, exc)
                if self.on_connect_error == "raise":
                    raise
                continue
            v.status = CONNECTED
            logger.info("%s: connected in %.2f s", v.name, time.monotonic() - t0)
        if not any(v.status == CONNECTED for v in self.vehicles):
            raise GroundStationError("no vehicle connected")
        self._setup_tracker()
        self._next_tick = self._t0 = self.clock.now()
        self._wait_telemetry()
        self._sense()
        for v in self.vehicles:
            if v.status == CONNECTED and not np.all(np.isfinite(v.position)):
                v.status = FAILED
                v.reason = ("no marker near its start position" if v.source == "mocap"
                            else "no position telemetry")
                logger.error("%s: %s", v.name, v.reason)
        self._setup_hub()
        self.phase = "connected"

    def _wait_telemetry(self) -> None:
        """Wait (wall time, at most ``connect_timeout``) for the first position
        of every telemetry-localised vehicle."""
        waiting = [v for v in self.vehicles if v.status == CONNECTED and v.source == "link"]
        end = time.monotonic() + self.connect_timeout
        while waiting and time.monotonic() < end:
            waiting = [v for v in waiting if v.link is not None and v.link.state.timestamp <= 0]
            if waiting:
                time.sleep(0.01)

    def _setup_tracker(self) -> None:
        self.localisation.start([v for v in self.vehicles
                                 if v.source == "mocap" and v.status == CONNECTED])

    @property
    def tracker(self) -> Optional[MarkerTracker]:
        """The marker tracker of the mocap-localised vehicles (None: none)."""
        return self.localisation.tracker

    def _setup_hub(self) -> None:
        from .._bvm import BuzzVM
        from ..hub import CommHub

        n = sum(v.status == CONNECTED for v in self.vehicles)
        watchdog: Optional[float] = self.watchdog
        if watchdog is None:
            watchdog = min(0.05, VM_TIME_PER_TICK / max(n, 1))
        elif watchdog == 0:
            watchdog = None
        self.hub = CommHub(self.comm_range, self.channel, budget=self.budget,
                           watchdog=watchdog)
        for v in self.vehicles:
            if v.status != CONNECTED:
                continue
            kw = dict(self.vm_kwargs)
            kw.setdefault("log", self._logger_for(v.robot_id))
            vm = BuzzVM(robot_id=v.robot_id, budget=self.budget, watchdog=watchdog, **kw)
            v.vm = vm
            for name, fn in self.hooks.items():
                vm.register(name, fn)
            try:
                vm.load(self.module)
                for name, value in self.globals.items():
                    vm.globals[name] = value
            except BuzzError as exc:           # the top level failed on this robot
                v.script_error = exc
                self._set_status(v, FAILED, f"script error: {exc}")
                logger.error("%s: %s", v.name, v.reason)
                continue
            self.hub.add(vm)                   # the contract's hooks, then init()
            v.in_hub = True
            self._check_hub_errors()

    def _logger_for(self, rid: int) -> Callable[[str], None]:
        user = self.log
        if user is not None:
            return lambda line: user(rid, line)
        prefix = f"[R{rid}] "          # as CommHub and pybuzz fly print them
        return lambda line: sys.stdout.write(prefix + line + "\n")

    # ------------------------------------------------------------------ sensing
    def _sense(self) -> None:
        assert self.clock is not None
        for v in self.localisation.update(self.vehicles, self.clock.now()):
            self._identity_lost(v)

    def _identity_lost(self, v: Vehicle) -> None:
        loc = self.localisation
        err = IdentityLost(loc.tracked.index(v), v.name, loc.max_missing + 1)
        policy = self.on_identity_lost
        if policy == "raise":
            self._pending_error = err
        elif callable(policy):
            policy(v)
        if v.airborne and v.status != LANDING:
            self._land(v, "mocap identity lost")
        elif not v.airborne and v.status in (CONNECTED, LANDED):
            v.reason = "mocap identity lost"

    # ------------------------------------------------------------------ checks
    def _check(self) -> None:
        assert self.clock is not None
        wall = self.clock.now()
        for v in self.vehicles:
            if v.status not in (CONNECTED, TAKING_OFF, FLYING, LANDING):
                continue
            if v.link is None or not v.link.alive:
                self._lose(v, "link lost")
                continue
            if not v.airborne or v.status == LANDING:
                continue
            st = None
            try:
                st = v.link.state if v.link is not None else None
            except LinkError:
                pass
            age = None
            if v.source == "link" and math.isfinite(v.last_update):
                age = wall - v.last_update
            problem = self.safety.vehicle_problem(
                position=v.position, connected=True,
                battery=None if st is None else st.battery, age=age)
            if problem:
                self._land(v, problem)
        flying = [v for v in self.vehicles if v.status == FLYING]
        if len(flying) > 1:
            pos = np.array([v.position for v in flying])
            close = set()
            for i, j, d in self.safety.close_pairs(pos):
                pair = (flying[i].robot_id, flying[j].robot_id)
                close.add(pair)
                if pair not in self._close_pairs:       # once per pair and approach
                    logger.warning("separation: %s and %s are %.3f m apart (< %.3f m); "
                                   "their setpoints are deflected", flying[i].name,
                                   flying[j].name, d, self.safety.config.min_separation)
            self._close_pairs = close

    # ------------------------------------------------------------------ actions
    def _set_status(self, v: Vehicle, status: str, reason: str = "") -> None:
        v.status = status
        v.reason = reason
        v.status_changed = self.clock.now() if self.clock is not None else 0.0

    def _leave_hub(self, v: Vehicle) -> None:
        if v.in_hub and self.hub is not None:
            self.hub.remove(v.robot_id)
            v.in_hub = False

    def _land(self, v: Vehicle, reason: str) -> None:
        """Land one vehicle (safety or request); it leaves the swarm unless the
        script asked for it."""
        if reason not in ("script", "landing requested"):
            logger.warning("%s: landing: %s", v.name, reason)
        if reason != "script":
            self._leave_hub(v)
        v.mode = None
        assert v.link is not None
        if self._command(v, "land", v.link.land):
            self._set_status(v, LANDING, reason)

    def _command(self, v: Vehicle, what: str, fn: Callable[..., Any], *args: Any) -> bool:
        """Run an on-board command: inline (Crazyflie commands do not wait for
        answers; virtual time must stay deterministic), or on the vehicle's
        worker thread when it blocks on acknowledgements (MAVLink), so the
        loop keeps streaming to the others.  False if it failed at once."""
        assert v.link is not None
        if not v.link.commands_block or (self.clock is not None and self.clock.virtual):
            try:
                fn(*args)
            except LinkError as exc:
                self._lose(v, f"{what} failed: {exc}")
                return False
            return True
        if v.executor is None:
            v.executor = ThreadPoolExecutor(max_workers=1,
                                            thread_name_prefix=f"gs-R{v.robot_id}")
        v.pending = v.executor.submit(fn, *args)
        v.pending.what = what  # type: ignore[attr-defined]
        return True

    def _check_pending(self, v: Vehicle) -> None:
        fut = v.pending
        if fut is None or not fut.done():
            return
        v.pending = None
        exc = fut.exception()
        if exc is not None and v.status not in (LOST_LINK, FAILED):
            self._lose(v, f"{getattr(fut, 'what', 'command')} failed: {exc}")

    def _lose(self, v: Vehicle, reason: str) -> None:
        """The link is dead: stop talking to the vehicle (its own failsafe
        lands or stops it), take it out of the swarm."""
        logger.error("%s: %s; the vehicle is left to its failsafe, the others carry on",
                     v.name, reason)
        self._leave_hub(v)
        v.mode = None
        link = v.link
        if link is not None:
            name = v.name

            def give_up() -> None:
                try:
                    link.land()          # best effort: it may still get through
                except Exception as exc:  # noqa: BLE001 - any failure of a dead link
                    logger.debug("%s: land on a lost link: %s", name, exc)
                try:
                    link.close(timeout=0.5)
                except Exception as exc:  # noqa: BLE001
                    logger.debug("%s: close: %s", name, exc)

            if link.commands_block and not (self.clock is not None and self.clock.virtual):
                # its commands wait for acknowledgements: never block the loop on them
                if v.executor is None:
                    v.executor = ThreadPoolExecutor(max_workers=1,
                                                    thread_name_prefix=f"gs-R{v.robot_id}")
                v.pending = None
                v.executor.submit(give_up)
            else:
                give_up()
        self._set_status(v, LOST_LINK, reason)

    def _feed(self) -> None:
        for v in self.vehicles:
            if v.source != "mocap" or v.link is None or not v.link.is_open:
                continue
            if v.status in (LOST_LINK, FAILED, TIMEOUT) or v.identity != TRACKING:
                continue
            try:
                v.link.send_external_position(v.position)
            except LinkError as exc:
                self._lose(v, f"position feed failed: {exc}")

    def _think(self) -> None:
        hub = self.hub
        if hub is None or len(hub) == 0:
            return
        members = [self.vehicle(rid) for rid in hub.ids]
        # an unknown position stays unknown (NaN): nobody's neighbour, pose nil
        pos = np.array([v.position for v in members], dtype=float).reshape(-1, 3)
        yaw = np.array([v.yaw for v in members])
        vel = np.array([v.velocity for v in members], dtype=float).reshape(-1, 3)
        status = np.zeros((len(members), 2))
        for k, v in enumerate(members):
            flying = v.status in _AIRBORNE
            armed = flying
            if not armed and v.link is not None and v.link.is_open:
                try:
                    armed = bool(v.link.state.armed)
                except LinkError:
                    pass
            status[k] = (flying, armed)
        hub.step(pos, yaw, velocities=vel, status=status)
        self._check_hub_errors()

    def _check_hub_errors(self) -> None:
        hub = self.hub
        while self._hub_errors < len(hub.errors):
            err = hub.errors[self._hub_errors]
            self._hub_errors += 1
            v = self.vehicle(err.robot_id)
            v.script_error = err.error
            self._leave_hub(v)
            if v.status == FLYING:
                assert self.clock is not None
                hold = (math.inf if self.on_script_error == "hold"
                        else self.clock.now() + self.error_hold)
                logger.error("%s: script error, isolated (%s): %s", v.name,
                             "holding position" if hold == math.inf
                             else f"holding {self.error_hold:g} s, then landing", err)
                v.hold_until = hold
                v.target = v.position.copy() if np.all(np.isfinite(v.position)) else v.setpoint
                v.target_yaw = None
                v.mode = "position"
                v.reason = f"script error: {err.error}"
            elif v.airborne and v.status != LANDING:
                logger.error("%s: script error: %s", v.name, err)
                self._land(v, f"script error: {err.error}")
            elif v.status in (CONNECTED, IDLE):
                logger.error("%s: script error: %s", v.name, err)
                self._set_status(v, FAILED, f"script error: {err.error}")

    def _to_world(self, v: Vehicle, x: float, y: float) -> Tuple[float, float]:
        """A robot-frame horizontal vector in world axes (rotated by the yaw)."""
        c, s_ = math.cos(v.yaw), math.sin(v.yaw)
        return c * x - s_ * y, s_ * x + c * y

    def _apply(self, v: Vehicle, cmds: List[Command]) -> None:
        """Turn one step's commands (the robot I/O contract) into the vehicle's
        held goal."""
        assert v.link is not None
        for c in cmds:
            a = c.args
            v.commands += 1
            v.history.append(c)
            if len(v.history) > 1000:
                del v.history[:500]
            if c.name == "goto":
                dx, dy = self._to_world(v, a[0], a[1])
                dz = a[2] if len(a) > 2 else 0.0
                v.target = np.array([v.position[0] + dx, v.position[1] + dy,
                                     v.altitude + dz])
                v.target_yaw = None
                v.mode = "position"
            elif c.name in ("goto_abs", "navigation"):
                v.target = np.array(a[:3])
                v.target_yaw = a[3] if len(a) > 3 else None
                v.mode = "position"
            elif c.name == "set_velocity":
                vx, vy = self._to_world(v, a[0], a[1])
                if len(a) > 2:
                    vz = a[2]
                else:                          # two arguments: hold the altitude
                    vz = self.altitude_gain * (v.altitude - float(v.position[2]))
                v.velocity_cmd = np.array([vx, vy, vz])
                v.yaw_rate = a[3] if len(a) > 3 else 0.0
                v.mode = "velocity"
            elif c.name == "hover":
                v.velocity_cmd = np.zeros(3)
                v.yaw_rate = 0.0
                v.mode = "velocity"
            elif c.name == "takeoff":
                h = a[0] if a else 1.0
                if v.status == FLYING:
                    v.target = np.array([v.position[0], v.position[1], h])
                    v.target_yaw = None
                    v.mode = "position"
                elif self._command(v, "take-off", v.link.takeoff, h):
                    v.mode = None
                    self._set_status(v, TAKING_OFF, "script")
                v.altitude = h
            elif c.name == "land":
                if v.status in (FLYING, TAKING_OFF):
                    self._land(v, "script")
            elif c.name == "arm":
                self._command(v, "arm", v.link.arm)
            elif c.name == "disarm":
                if v.airborne:
                    logger.warning("%s: disarm refused while airborne", v.name)
                else:
                    self._command(v, "disarm", v.link.disarm)

    def _act(self) -> None:
        """Apply this step's commands, then stream one setpoint to every
        flying vehicle -- also to those whose script failed (they hold)."""
        assert self.clock is not None
        now = self.clock.now()
        known = np.array([v.position for v in self.vehicles]).reshape(-1, 3)
        for k, v in enumerate(self.vehicles):
            if v.link is None:
                continue
            if v.in_hub and v.status in (FLYING, TAKING_OFF, LANDING, LANDED, CONNECTED):
                try:
                    self._apply(v, self.hub.commands(v.robot_id))
                except LinkError as exc:
                    self._lose(v, f"command failed: {exc}")
                    continue
            elif v.hold_until is not None and v.status == FLYING and now >= v.hold_until:
                v.hold_until = None
                self._land(v, v.reason or "script error")
                continue
            if v.status != FLYING or v.mode is None:
                continue
            try:
                if v.mode == "position":
                    goal = v.target if v.target is not None else v.setpoint
                    if goal is None:
                        goal = v.position
                    # clear of the others' positions and of where they are told to go
                    goal = self.safety.separate(k, goal, known)
                    goal = self.safety.separate(k, goal, self._setpoints())
                    prev = v.setpoint if v.setpoint is not None else v.position
                    if not np.all(np.isfinite(goal)):      # position unknown: hold
                        goal = prev
                    if not np.all(np.isfinite(prev)):
                        continue
                    sp = self.safety.position_setpoint(prev, goal, self.dt)
                    v.setpoint = sp
                    v.link.set_position_setpoint(sp, v.target_yaw)
                else:
                    others = np.delete(known, k, axis=0)
                    cmd = v.velocity_cmd
                    if not np.all(np.isfinite(v.position)):  # position unknown: hover
                        cmd = np.zeros(3)
                    vel = self.safety.velocity_setpoint(np.nan_to_num(cmd), v.position, others)
                    v.setpoint = None
                    v.link.set_velocity_setpoint(vel, v.yaw_rate)
            except LinkError as exc:
                self._lose(v, f"setpoint failed: {exc}")

    def _setpoints(self) -> NDArray[np.float64]:
        """(N, 3) position setpoints of the flying vehicles (NaN for the others)."""
        out = np.full((len(self.vehicles), 3), np.nan)
        for k, v in enumerate(self.vehicles):
            if v.status == FLYING and v.mode == "position" and v.setpoint is not None:
                out[k] = v.setpoint
        return out

    def _progress(self) -> None:
        """Take-off and landing completion."""
        assert self.clock is not None
        now = self.clock.now()
        for v in self.vehicles:
            self._check_pending(v)
            z = v.position[2]
            if (v.status == TAKING_OFF and np.isfinite(z) and abs(z - v.altitude) < 0.05
                    and abs(v.velocity[2]) < 0.1):
                self._set_status(v, FLYING)
                v.flew = True
                v.setpoint = v.position.copy()
                v.setpoint[2] = v.altitude
                v.target = v.setpoint.copy()
                v.mode = "position"
                logger.info("%s: airborne at %.2f m", v.name, z)
            elif (v.status == TAKING_OFF and v.pending is None
                  and now - v.status_changed > self.takeoff_timeout):
                self._land(v, "take-off timeout")
            elif v.status == LANDING and v.pending is None:
                armed = False
                if v.link is not None and v.link.reports_disarm:
                    try:
                        armed = v.link.state.armed
                    except LinkError:
                        armed = False
                if np.isfinite(z) and z < 0.05 and abs(v.velocity[2]) < 0.05 and not armed:
                    self._set_status(v, LANDED, v.reason)
                    logger.info("%s: landed", v.name)
                elif now - v.status_changed > self.land_timeout:
                    logger.error("%s: landing not confirmed after %.0f s", v.name,
                                 self.land_timeout)
                    self._set_status(v, LANDED, f"{v.reason}; landing not confirmed")

    # ------------------------------------------------------------------ the loop
    def tick(self) -> None:
        """One loop iteration (sense, check, feed, think, act), then wait for the next."""
        assert self.clock is not None
        self._sense()
        self._check()
        self._feed()
        if self.phase == "flying":
            self._think()
            self._act()
        else:
            for v in self.vehicles:      # hold the hover setpoints of those already up
                if v.status == FLYING and v.setpoint is not None and v.link is not None:
                    try:
                        v.link.set_position_setpoint(v.setpoint, v.target_yaw)
                    except LinkError as exc:
                        self._lose(v, f"setpoint failed: {exc}")
        self._progress()
        self.ticks += 1
        if self.status_cb is not None:
            self.status_cb(self)
        if self._pending_error is not None:
            err, self._pending_error = self._pending_error, None
            raise err
        self._next_tick += self.dt
        now = self.clock.now()
        if self._next_tick < now - 5 * self.dt:      # fell behind: do not catch up
            logger.warning("loop overrun: %.0f ms behind", (now - self._next_tick) * 1000)
            self._next_tick = now
        self.clock.sleep_until(self._next_tick)

    def takeoff(self, height: Optional[float] = None) -> None:
        """Every connected vehicle takes off to ``height`` and hovers (loop keeps going)."""
        self.connect()
        h = self.takeoff_height if height is None else float(height)
        self.phase = "takeoff"
        for v in self.vehicles:
            if v.status != CONNECTED or v.link is None:
                continue
            v.altitude = h
            if self._command(v, "take-off", v.link.takeoff, h):
                self._set_status(v, TAKING_OFF)
        self._next_tick = self.clock.now() if self.clock is not None else 0.0
        while any(v.status == TAKING_OFF for v in self.vehicles):
            self.tick()

    def fly(self, duration: float) -> None:
        """Run the Buzz behaviour for ``duration`` seconds (loop time)."""
        assert self.clock is not None
        self.phase = "flying"
        self._next_tick = self.clock.now()
        end = self.clock.now() + float(duration)
        while self.clock.now() < end - 1e-9:
            if not any(v.in_hub for v in self.vehicles):
                logger.warning("no vehicle left in the swarm: the behaviour stops early")
                break
            self.tick()

    def land_all(self) -> None:
        """Land every airborne vehicle and wait (bounded) until they are down."""
        if self.clock is None:
            return
        self.phase = "landing"
        for v in self.vehicles:
            if v.status in (TAKING_OFF, FLYING):
                self._land(v, "landing requested" if not v.reason else v.reason)
        while any(v.status == LANDING for v in self.vehicles):
            self.tick()

    def run(self, duration: float = 30.0) -> FlightReport:
        """Connect, take off, fly the behaviour for ``duration`` s, land, close.

        Returns a :class:`FlightReport` (one outcome per vehicle; false when
        a vehicle failed).  Raises :class:`GroundStationError` when no
        vehicle flew at all.  Ctrl-C (``KeyboardInterrupt``) or any error
        lands every vehicle first, then propagates.
        """
        if not duration >= 0:
            raise ValueError("duration must be >= 0 seconds")
        try:
            self.connect()
            self.takeoff()
            self.fly(duration)
        except KeyboardInterrupt:
            logger.warning("interrupted: landing every vehicle")
            self._emergency_landing()
            raise
        except BaseException:
            self._emergency_landing()
            raise
        else:
            self.land_all()
        finally:
            self.close()
        report = self.report()
        if not any(v.flew for v in self.vehicles):
            raise GroundStationError(f"no vehicle flew: {report}")
        for rid in report.failed:
            logger.error("%s: %s", self.vehicle(rid).name, self.vehicle(rid).status_text())
        return report

    def report(self) -> FlightReport:
        """The outcome of every vehicle so far."""
        return FlightReport({v.robot_id: (v.status.value, v.reason) for v in self.vehicles},
                            tuple(v.robot_id for v in self.vehicles if not v.ok))

    def _emergency_landing(self) -> None:
        try:
            self.land_all()
        except BaseException as exc:  # noqa: BLE001 - a second Ctrl-C: land without waiting
            logger.error("landing interrupted (%s): sending land to every vehicle",
                         type(exc).__name__)
            for v in self.vehicles:
                if v.airborne and v.link is not None:
                    try:
                        v.link.land()
                    except Exception:  # noqa: BLE001
                        pass

    def close(self) -> None:
        """Close every link and VM, stop the emulators the station started."""
        for v in self.vehicles:
            if v.executor is not None:
                v.executor.shutdown(wait=False, cancel_futures=True)
                v.executor = None
        self._close_links()
        self._stop_emulators()
        if self.hub is not None:
            self.hub.close()
        for v in self.vehicles:
            if v.vm is not None and not v.vm.closed:
                v.vm.close()
            v.in_hub = False
        self.phase = "closed"

    def _close_links(self) -> None:
        """Close the open links in parallel (each close is bounded by 1 s)."""
        def close(v: Vehicle) -> None:
            assert v.link is not None
            try:
                v.link.close(timeout=1.0)
            except Exception as exc:  # noqa: BLE001 - report, close the others
                logger.warning("%s: close failed: %s", v.name, exc)

        threads = [threading.Thread(target=close, args=(v,), daemon=True,
                                    name=f"gs-close-R{v.robot_id}")
                   for v in self.vehicles if v.link is not None and v.link.is_open]
        for th in threads:
            th.start()
        for th in threads:
            th.join(2.0)

    def _stop_emulators(self) -> None:
        if self._runner is not None:
            self._runner.stop()
            self._runner = None
        from ..links.emulated import driver
        for v in self.vehicles:
            if v.owns_emulator and v.emulator is not None:
                driver.detach(v.emulator.index)

    def __enter__(self) -> "GroundStation":
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.phase not in ("idle", "closed"):
            self._emergency_landing()
        self.close()

    # ------------------------------------------------------------------ status
    @property
    def elapsed(self) -> float:
        """Loop time (s) since :meth:`connect`."""
        return self.clock.now() - self._t0 if self.clock is not None else 0.0

    def status_line(self) -> str:
        """One line: loop time, then ``R<id> status (x,y,z)`` per vehicle."""
        return f"t={self.elapsed:6.2f}s " + " | ".join(v.status_text() for v in self.vehicles)

    def positions(self) -> NDArray[np.float64]:
        """(N, 3) latest known positions, in the order of :attr:`vehicles`."""
        return np.array([v.position for v in self.vehicles]).reshape(-1, 3)
