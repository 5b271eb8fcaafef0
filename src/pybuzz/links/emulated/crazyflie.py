"""An emulated Crazyflie 2.x: the firmware's CRTP services over a simulated body.

:class:`EmulatedCrazyflie` answers exactly the packets that unmodified cflib
sends to connect (link-control source, platform protocol version, log and
parameter TOCs, the memory TOC and the decks' 1-wire memories, parameter
values), decodes its commands (generic commander incl. legacy encodings,
legacy RPYT, notify-setpoint-stop, high-level commander incl. uploaded
trajectories, external position/pose, parameter writes incl. set-by-name,
supervisor arming) and streams log blocks with the firmware's variable names
(``stateEstimate.x`` ...).

Memories (:mod:`.memory`): configuration EEPROM, trajectory memory (4 KiB,
what ``TrajectoryMemory.write_data`` fills), deck-memory block.
``define_trajectory`` / ``start_trajectory`` fly the Poly4D or compressed
pieces found there (:mod:`.trajectory`).  ``decks`` (:mod:`.decks`) sets the
``deck.*`` parameters and how the position estimate behaves.

Commander model (as in the firmware's commander.c): CRTP setpoints have
priority 2, the high-level commander 1; a source may only replace a setpoint
of equal or lower priority.  A CRTP setpoint older than 0.5 s is *levelled*
(horizontal control off, attitude level, height held) and its priority
dropped; older than 2 s it becomes the null setpoint (motors off).
``notify_setpoint_stop`` relaxes the priority so the high-level commander
takes over.  The dynamics are :class:`pybuzz.physics.uav.CrazyflieBody`;
``external_force`` (N, world frame) acts on it (payloads, tethers).

Time is the emulator's own clock (:attr:`EmulatedCrazyflie.time`), advanced by
:meth:`step`; a :class:`~pybuzz.links.emulated.runner.EmulatorRunner` steps it
in real time.  Packets go out through :attr:`transmit` (set by the transport).
"""
from __future__ import annotations

import logging
import math
import struct
import threading
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from . import crtp
from .crtp import Port
from .decks import DECK_PARAMS, DECKS
from .memory import TYPE_TRAJ, MemorySubsystem, OneWireMemory, default_memories
from .trajectory import PiecewiseTrajectory, parse_compressed, parse_poly4d

__all__ = ["EmulatedCrazyflie", "LOG_VARIABLES", "PARAMETERS"]

logger = logging.getLogger(__name__)

#: trajectory definitions the high-level commander holds (ids 0..9)
NUM_TRAJECTORY_DEFINITIONS = 10
TRAJECTORY_LOCATION_MEM = 1
TRAJECTORY_TYPE_POLY4D = 0

PRIORITY_DISABLE = 0
PRIORITY_HIGHLEVEL = 1
PRIORITY_CRTP = 2
WDT_STABILIZE = 0.5
WDT_SHUTDOWN = 2.0

# log types (LogTocElement.types) and param types (ParamTocElement.types)
LOG_UINT8, LOG_UINT16, LOG_UINT32, LOG_INT8, LOG_INT16, LOG_INT32, LOG_FLOAT, LOG_FP16 = \
    1, 2, 3, 4, 5, 6, 7, 8
_LOG_FMT = {1: "<B", 2: "<H", 3: "<L", 4: "<b", 5: "<h", 6: "<i", 7: "<f", 8: "<e"}
P_UINT8, P_UINT16, P_UINT32, P_INT8, P_INT16, P_INT32, P_FLOAT = 0x08, 0x09, 0x0A, 0x00, 0x01, 0x02, 0x06
P_RO = 0x40
_PARAM_FMT = {0x08: "<B", 0x09: "<H", 0x0A: "<L", 0x0B: "<Q", 0x00: "<b", 0x01: "<h",
              0x02: "<i", 0x03: "<q", 0x05: "<e", 0x06: "<f", 0x07: "<d"}

#: log TOC: (group, name, type); values come from :meth:`EmulatedCrazyflie._log_value`
LOG_VARIABLES: List[Tuple[str, str, int]] = [
    ("stateEstimate", "x", LOG_FLOAT), ("stateEstimate", "y", LOG_FLOAT),
    ("stateEstimate", "z", LOG_FLOAT), ("stateEstimate", "vx", LOG_FLOAT),
    ("stateEstimate", "vy", LOG_FLOAT), ("stateEstimate", "vz", LOG_FLOAT),
    ("stateEstimate", "roll", LOG_FLOAT), ("stateEstimate", "pitch", LOG_FLOAT),
    ("stateEstimate", "yaw", LOG_FLOAT),
    ("stateEstimate", "qx", LOG_FLOAT), ("stateEstimate", "qy", LOG_FLOAT),
    ("stateEstimate", "qz", LOG_FLOAT), ("stateEstimate", "qw", LOG_FLOAT),
    ("kalman", "stateX", LOG_FLOAT), ("kalman", "stateY", LOG_FLOAT),
    ("kalman", "stateZ", LOG_FLOAT),
    ("kalman", "varPX", LOG_FLOAT), ("kalman", "varPY", LOG_FLOAT),
    ("kalman", "varPZ", LOG_FLOAT),
    ("stabilizer", "roll", LOG_FLOAT), ("stabilizer", "pitch", LOG_FLOAT),
    ("stabilizer", "yaw", LOG_FLOAT), ("stabilizer", "thrust", LOG_FLOAT),
    ("locSrv", "x", LOG_FLOAT), ("locSrv", "y", LOG_FLOAT), ("locSrv", "z", LOG_FLOAT),
    ("pm", "vbat", LOG_FLOAT), ("pm", "state", LOG_INT8),
    ("supervisor", "info", LOG_UINT16),
    ("range", "zrange", LOG_UINT16),
    ("range", "front", LOG_UINT16), ("range", "back", LOG_UINT16),
    ("range", "left", LOG_UINT16), ("range", "right", LOG_UINT16),
    ("range", "up", LOG_UINT16),
]

#: what a multiranger sensor reads with nothing in range (mm); cflib's
#: Multiranger helper reports readings of 8000 mm and more as "nothing seen"
RANGE_NOTHING_SEEN = 8190

#: parameter TOC: (group, name, type, default)
PARAMETERS: List[Tuple[str, str, int, float]] = [
    ("commander", "enHighLevel", P_UINT8, 1),
    ("stabilizer", "estimator", P_UINT8, 2),
    ("stabilizer", "controller", P_UINT8, 1),
    ("stabilizer", "stop", P_UINT8, 0),
    ("kalman", "resetEstimation", P_UINT8, 0),
    ("kalman", "initialX", P_FLOAT, 0.0), ("kalman", "initialY", P_FLOAT, 0.0),
    ("kalman", "initialZ", P_FLOAT, 0.0), ("kalman", "initialYaw", P_FLOAT, 0.0),
    ("locSrv", "extPosStdDev", P_FLOAT, 0.01), ("locSrv", "extQuatStdDev", P_FLOAT, 4.5e-3),
    ("posCtlPid", "xyVelMax", P_FLOAT, 1.0), ("posCtlPid", "zVelMax", P_FLOAT, 1.0),
    ("hlCommander", "vtoff", P_FLOAT, 0.5), ("hlCommander", "vland", P_FLOAT, 0.2),
    ("supervisor", "tmblChckEn", P_UINT8, 1),
    ("ring", "effect", P_UINT8, 6),
    ("led", "bitmask", P_UINT8, 0),
    *[("deck", name, P_UINT8 | P_RO, 0) for name in DECK_PARAMS],
    ("firmware", "revision0", P_UINT32 | P_RO, 0),
]


def _toc_crc(entries: Sequence[Tuple[Any, ...]]) -> int:
    text = ";".join(f"{e[0]}.{e[1]}:{e[2]}" for e in entries)
    return zlib.crc32(text.encode()) & 0xFFFFFFFF


def _smooth(tau: float) -> Tuple[float, float]:
    """Minimum-jerk profile s(tau) and ds/dtau, tau in [0, 1]."""
    t = min(max(tau, 0.0), 1.0)
    s = t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
    ds = 30.0 * t * t * (1.0 - t) * (1.0 - t)
    return s, ds


@dataclass
class _Plan:
    """A high-level commander segment from p0/yaw0 to p1/yaw1 over duration."""

    kind: str
    t0: float
    duration: float
    p0: np.ndarray
    p1: np.ndarray
    yaw0: float
    yaw1: float

    def sample(self, t: float) -> Tuple[np.ndarray, np.ndarray, float, bool]:
        d = max(self.duration, 1e-6)
        tau = (t - self.t0) / d
        s, ds = _smooth(tau)
        pos = self.p0 + (self.p1 - self.p0) * s
        vel = (self.p1 - self.p0) * ds / d if tau < 1.0 else np.zeros(3)
        dyaw = (self.yaw1 - self.yaw0 + math.pi) % (2 * math.pi) - math.pi
        return pos, vel, self.yaw0 + dyaw * s, tau >= 1.0


@dataclass
class _TrajectoryPlan:
    """A high-level commander plan that follows an uploaded trajectory."""

    trajectory: PiecewiseTrajectory
    kind: str = "trajectory"

    def sample(self, t: float) -> Tuple[np.ndarray, np.ndarray, float, bool]:
        return self.trajectory.sample(t)


@dataclass
class _Setpoint:
    kind: str                      # position, velocity, hover, level, null, stop, trajectory
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: Optional[float] = None    # rad
    yaw_rate: float = 0.0          # rad/s
    timestamp: float = 0.0


@dataclass
class _LogBlock:
    ident: int
    variables: List[Tuple[int, int]]   # (toc index, fetch type)
    period: float = 0.0
    running: bool = False
    next_time: float = 0.0


def _default_body(position: Sequence[float], yaw: float) -> Any:
    from ...physics.uav import CrazyflieBody
    return CrazyflieBody(position=tuple(position), yaw=yaw)


class EmulatedCrazyflie:
    """One emulated Crazyflie (thread-safe: packets and steps take :attr:`lock`)."""

    def __init__(self, index: int = 0, position: Sequence[float] = (0.0, 0.0, 0.0),
                 yaw: float = 0.0, *, protocol_version: int = crtp.PROTOCOL_VERSION,
                 auto_arm: bool = True, responsive: bool = True, decks: Sequence[str] = (),
                 body_factory: Optional[Callable[[Sequence[float], float], Any]] = None) -> None:
        if not 4 <= protocol_version <= 12:
            raise ValueError("protocol_version must be in 4..12")
        unknown = [d for d in decks if d not in DECKS]
        if unknown:
            raise ValueError(f"unknown deck {unknown[0]!r}")
        self.decks: Tuple[str, ...] = tuple(decks)
        self.index = index
        self.protocol_version = protocol_version
        self.responsive = responsive
        self.auto_arm = auto_arm
        self.lock = threading.RLock()
        self.body = (body_factory or _default_body)(position, yaw)
        self.time = 0.0
        self.external_force = np.zeros(3)
        self.transmit: Optional[Callable[[int, bytes], None]] = None
        self.armed = False
        self.locked = False               # emergency stop: motors off until recovered
        self.bias = np.zeros(3)           # estimate - truth
        self.extpos: Optional[np.ndarray] = None
        self.extpos_time = -math.inf
        self.extpos_count = 0
        self.priority = PRIORITY_DISABLE
        self.setpoint = _Setpoint("null", timestamp=-math.inf)
        self.plan: Optional[Any] = None   # _Plan or _TrajectoryPlan
        self.memory = MemorySubsystem(default_memories(
            [OneWireMemory(DECKS[d].pid, DECKS[d].board) for d in self.decks]))
        #: define_trajectory table: id -> (type, offset, n_pieces)
        self.trajectories: Dict[int, Tuple[int, int, int]] = {}
        self.hl_group_mask = 0
        self.watchdog = "ok"              # ok | level | shutdown
        self.decoded: List[Any] = []      # last decoded commands (bounded), for tests
        self.unknown_packets = 0
        self.params: Dict[str, float] = {f"{g}.{n}": d for g, n, _t, d in PARAMETERS}
        for d in self.decks:
            self.params[f"deck.{DECKS[d].param}"] = 1
        self._ranging = any(DECKS[d].ranging for d in self.decks)
        self._multiranger = "multiranger" in self.decks
        self._absolute = any(DECKS[d].absolute for d in self.decks)
        self._param_names = [f"{g}.{n}" for g, n, _t, _d in PARAMETERS]
        self._param_types = [t for _g, _n, t, _d in PARAMETERS]
        self._log_names = [f"{g}.{n}" for g, n, _t in LOG_VARIABLES]
        self._log_blocks: Dict[int, _LogBlock] = {}
        self._level_velocity = np.zeros(3)
        self._level_z = 0.0

    # ------------------------------------------------------------------ I/O
    def _send(self, port: int, channel: int, data: bytes) -> None:
        if len(data) > crtp.MAX_DATA_SIZE:
            raise ValueError("CRTP payload over 30 bytes")
        tx = self.transmit
        if tx is not None:
            tx(crtp.header(port, channel), bytes(data))

    def _record(self, item: Any) -> None:
        self.decoded.append(item)
        if len(self.decoded) > 200:
            del self.decoded[:100]

    def handle_packet(self, hdr: int, data: bytes) -> None:
        """Process one packet from the ground (header byte and payload)."""
        if not self.responsive:
            return
        data = bytes(data)
        port, ch = crtp.split_header(hdr)
        with self.lock:
            try:
                if hdr == 0xFF and not data:      # null packet (UDP scan probe)
                    tx = self.transmit
                    if tx is not None:
                        tx(0xFF, b"")
                elif port == Port.LINKCTRL:
                    self._linkctrl(ch, data)
                elif port == Port.PLATFORM:
                    self._platform(ch, data)
                elif port == Port.LOGGING:
                    self._logging(ch, data)
                elif port == Port.PARAM:
                    self._param(ch, data)
                elif port == Port.MEM:
                    self._mem(ch, data)
                elif port == Port.COMMANDER_GENERIC:
                    self._generic(ch, data)
                elif port == Port.COMMANDER:
                    sp = crtp.decode_rpyt(data)
                    self._record(sp)
                    self._crtp_setpoint(sp)
                elif port == Port.SETPOINT_HL:
                    self._high_level(crtp.decode_high_level(data))
                elif port == Port.LOCALIZATION:
                    self._localization(ch, data)
                elif port == Port.SUPERVISOR:
                    self._supervisor(ch, data)
                else:
                    self.unknown_packets += 1
            except (ValueError, struct.error, IndexError) as exc:
                self.unknown_packets += 1
                logger.warning("emulated cf %d: bad packet port %d ch %d: %s",
                               self.index, port, ch, exc)

    # -- connection services ---------------------------------------------------
    def _linkctrl(self, ch: int, data: bytes) -> None:
        if ch == 0:                  # echo (link statistics pings)
            self._send(Port.LINKCTRL, 0, data)
        elif ch == 1:                # source: identify as a Crazyflie
            self._send(Port.LINKCTRL, 1, crtp.MAGIC)

    def _platform(self, ch: int, data: bytes) -> None:
        if ch == 1 and data:         # version command
            if data[0] == 0:
                self._send(Port.PLATFORM, 1, bytes([0, self.protocol_version]))
            elif data[0] == 1:
                self._send(Port.PLATFORM, 1, b"\x01pybuzz-emu")
        elif ch == 0 and data:       # platform command (legacy arming)
            if data[0] == 1 and len(data) >= 2:
                self._set_armed(bool(data[1]))
            elif data[0] == 2:
                self.locked = False

    def _toc(self, port: int, data: bytes, entries: List[Tuple[str, str, int]]) -> None:
        cmd = data[0]
        if cmd == 3:                 # TOC info v2: count, crc (+ log limits)
            extra = bytes([16, 128]) if port == Port.LOGGING else b""
            self._send(port, 0, struct.pack("<BHI", 3, len(entries), _toc_crc(entries)) + extra)
        elif cmd == 2 and len(data) >= 3:
            i = data[1] | (data[2] << 8)
            if i < len(entries):
                g, n, t = entries[i][:3]
                self._send(port, 0, struct.pack("<BHB", 2, i, t) + g.encode() + b"\0"
                           + n.encode() + b"\0")

    def _logging(self, ch: int, data: bytes) -> None:
        if ch == 0:
            self._toc(Port.LOGGING, data, LOG_VARIABLES)
            return
        if ch != 1 or not data:
            return
        cmd = data[0]
        if cmd == 5:                                   # reset
            self._log_blocks.clear()
            self._send(Port.LOGGING, 1, bytes([5, 0, 0]))
            return
        bid = data[1]
        err = 0
        if cmd in (6, 7):                              # create / append (v2)
            items = []
            body = data[2:]
            if len(body) % 3:
                err = 7                                # E2BIG-ish: malformed
            for k in range(0, len(body) - 2, 3):
                ftype, idx = body[k] & 0x0F, body[k + 1] | (body[k + 2] << 8)
                if idx >= len(LOG_VARIABLES) or ftype not in _LOG_FMT:
                    err = 2                            # ENOENT
                    break
                items.append((idx, ftype))
            if cmd == 6:
                if bid in self._log_blocks:
                    err = 17                           # EEXIST
                elif not err:
                    self._log_blocks[bid] = _LogBlock(bid, items)
            else:
                blk = self._log_blocks.get(bid)
                if blk is None:
                    err = 2
                elif not err:
                    blk.variables.extend(items)
            if not err:
                blk = self._log_blocks[bid]
                size = sum(struct.calcsize(_LOG_FMT[t]) for _i, t in blk.variables)
                if size > 26:
                    err = 7                            # E2BIG
                    del self._log_blocks[bid]
        elif cmd == 3:                                 # start
            blk = self._log_blocks.get(bid)
            if blk is None:
                err = 2
            else:
                blk.period = max(data[2] * 0.01, 0.01) if len(data) > 2 else 0.1
                blk.running = True
                blk.next_time = self.time
        elif cmd == 4:                                 # stop
            blk = self._log_blocks.get(bid)
            if blk is None:
                err = 2
            else:
                blk.running = False
        elif cmd == 2:                                 # delete
            if self._log_blocks.pop(bid, None) is None:
                err = 2
        else:
            err = 8                                    # ENOEXEC
        self._send(Port.LOGGING, 1, bytes([cmd, bid, err]))

    def _mem(self, ch: int, data: bytes) -> None:
        reply = self.memory.handle(ch, data)
        if reply is not None:
            self._send(Port.MEM, ch, reply)

    @property
    def trajectory_memory(self) -> bytearray:
        """The bytes of the trajectory memory (what cflib's TrajectoryMemory writes)."""
        return self.memory.of_type(TYPE_TRAJ)[0].data  # type: ignore[attr-defined, no-any-return]

    # -- parameters --------------------------------------------------------------
    def _param_bytes(self, i: int) -> bytes:
        fmt = _PARAM_FMT[self._param_types[i] & 0x0F]
        v = self.params[self._param_names[i]]
        return struct.pack(fmt, float(v) if fmt in ("<f", "<d", "<e") else int(v))

    def _param(self, ch: int, data: bytes) -> None:
        if ch == 0:
            self._toc(Port.PARAM, data, [(g, n, t) for g, n, t, _d in PARAMETERS])
        elif ch == 1 and len(data) >= 2:               # read
            i = data[0] | (data[1] << 8)
            if i < len(self._param_names):
                self._send(Port.PARAM, 1, bytes(data[:2]) + b"\0" + self._param_bytes(i))
        elif ch == 2 and len(data) >= 3:               # write (reply: echo)
            i = data[0] | (data[1] << 8)
            if i < len(self._param_names) and not self._param_types[i] & P_RO:
                fmt = _PARAM_FMT[self._param_types[i] & 0x0F]
                (v,) = struct.unpack(fmt, data[2:2 + struct.calcsize(fmt)])
                self._write_param(self._param_names[i], v)
                self._send(Port.PARAM, 2, bytes(data[:2]) + self._param_bytes(i))
        elif ch == 3 and data and data[0] == 0:        # set by name
            rest = data[1:]
            try:
                z1 = rest.index(0)
                z2 = rest.index(0, z1 + 1)
            except ValueError:
                return
            name = rest[:z1].decode("latin-1") + "." + rest[z1 + 1:z2].decode("latin-1")
            ptype = rest[z2 + 1]
            err = 2
            if name in self.params:
                i = self._param_names.index(name)
                if self._param_types[i] & P_RO:
                    err = 1                            # EACCES-ish
                elif (self._param_types[i] & 0x0F) != ptype:
                    err = 22                           # EINVAL: type mismatch
                else:
                    fmt = _PARAM_FMT[ptype]
                    (v,) = struct.unpack(fmt, rest[z2 + 2:z2 + 2 + struct.calcsize(fmt)])
                    self._write_param(name, v)
                    err = 0
            self._send(Port.PARAM, 3, bytes(data[:z2 + 2]) + bytes([err]))

    def _write_param(self, name: str, value: float) -> None:
        self.params[name] = value
        self._record(("param", name, value))
        if name == "kalman.resetEstimation" and value:
            init = np.array([self.params["kalman.initialX"], self.params["kalman.initialY"],
                             self.params["kalman.initialZ"]])
            self._set_bias(init - self.body.position)
            self.params[name] = 0
        elif name == "stabilizer.stop" and value:
            self._shutdown()

    # -- commander -----------------------------------------------------------------
    def _generic(self, ch: int, data: bytes) -> None:
        if ch == 1:
            ms = crtp.decode_notify_stop(data)
            if ms is not None:
                self._record(("notify_stop", ms))
                setback = min(WDT_SHUTDOWN - ms / 1000.0, self.time)
                self.setpoint.timestamp = self.time - setback
                self.priority = PRIORITY_DISABLE
            return
        sp = crtp.decode_generic_setpoint(data)
        self._record(sp)
        self._crtp_setpoint(sp)

    def _crtp_setpoint(self, sp: crtp.GenericSetpoint) -> None:
        if PRIORITY_CRTP < self.priority:
            return
        self.priority = PRIORITY_CRTP
        # as commander.c: an accepted low-level setpoint sends the high-level
        # planner to idle, so it starts over from the current state next time
        self.plan = None
        yaw_rate = math.radians(sp.yaw_rate)
        if sp.kind == "position":
            new = _Setpoint("position", np.array([sp.x, sp.y, sp.z]), yaw=math.radians(sp.yaw))
        elif sp.kind == "full_state":
            new = _Setpoint("position", np.array([sp.x, sp.y, sp.z]),
                            np.array([sp.vx, sp.vy, sp.vz]))
        elif sp.kind == "velocity_world":
            new = _Setpoint("velocity", velocity=np.array([sp.vx, sp.vy, sp.vz]),
                            yaw_rate=yaw_rate)
        elif sp.kind == "hover":
            c, s = math.cos(self.body.yaw), math.sin(self.body.yaw)
            new = _Setpoint("hover", np.array([0.0, 0.0, sp.z]),
                            np.array([c * sp.vx - s * sp.vy, s * sp.vx + c * sp.vy, 0.0]),
                            yaw_rate=yaw_rate)
        elif sp.kind == "zdistance":
            new = _Setpoint("hover", np.array([0.0, 0.0, sp.z]), yaw_rate=yaw_rate)
        elif sp.kind in ("rpyt", "manual"):
            # attitude modes: thrust 0 stops the motors; otherwise hover in place
            if sp.thrust <= 0.0:
                new = _Setpoint("stop")
            else:
                new = _Setpoint("velocity", yaw_rate=yaw_rate)
        else:
            new = _Setpoint("stop")
        new.timestamp = self.time
        self.setpoint = new
        self.watchdog = "ok"

    def _set_bias(self, bias: np.ndarray) -> None:
        """New estimate - truth offset, as far as the fitted decks allow one."""
        if self._absolute:
            bias = np.zeros(3)         # an absolute positioning system sees the truth
        elif self._ranging:
            bias = np.array([bias[0], bias[1], 0.0])   # height from the ToF sensor
        self.bias = bias

    def _estimate(self) -> np.ndarray:
        return self.body.position + self.bias

    def _high_level(self, cmd: crtp.HighLevelCommand) -> None:
        self._record(cmd)
        if cmd.kind == "set_group_mask":
            self.hl_group_mask = cmd.group_mask
            return
        if cmd.kind == "define_trajectory":
            self._define_trajectory(cmd)
            return
        if cmd.group_mask and not (cmd.group_mask & self.hl_group_mask):
            return
        if not self.params["commander.enHighLevel"]:
            return
        cur_pos = self._estimate()
        cur_yaw = self.body.yaw
        if self.plan is not None:          # start from where the plan is now
            p, _v, y, _done = self.plan.sample(self.time)
            cur_pos, cur_yaw = p, y
        if cmd.kind == "stop":
            self.plan = None
            if self.setpoint.kind == "trajectory":
                self.setpoint = _Setpoint("stop", timestamp=self.time)
            return
        if cmd.kind in ("takeoff", "land"):
            start = self._estimate() if self.plan is None else cur_pos
            target = np.array([start[0], start[1], cmd.z])
            yaw1 = cur_yaw if cmd.use_current_yaw else cmd.yaw
            self.plan = _Plan(cmd.kind, self.time, cmd.duration, start, target, cur_yaw, yaw1)
        elif cmd.kind == "go_to":
            goal = np.array([cmd.x, cmd.y, cmd.z])
            yaw1 = cmd.yaw
            if cmd.relative:
                goal = goal + cur_pos
                yaw1 = cur_yaw + cmd.yaw
            self.plan = _Plan("go_to", self.time, cmd.duration, cur_pos, goal, cur_yaw, yaw1)
        elif cmd.kind == "start_trajectory":
            traj = self._trajectory(cmd)
            if traj is not None:
                if cmd.relative:
                    traj.make_relative(cur_pos, cur_yaw, cmd.relative_yaw)
                self.plan = _TrajectoryPlan(traj)

    def _define_trajectory(self, cmd: crtp.HighLevelCommand) -> None:
        if cmd.trajectory_id >= NUM_TRAJECTORY_DEFINITIONS:
            logger.warning("emulated cf %d: trajectory id %d out of range", self.index,
                           cmd.trajectory_id)
        elif cmd.location != TRAJECTORY_LOCATION_MEM:
            logger.warning("emulated cf %d: trajectory location %d not supported", self.index,
                           cmd.location)
        else:
            self.trajectories[cmd.trajectory_id] = (cmd.trajectory_type, cmd.offset,
                                                    cmd.n_pieces)

    def _trajectory(self, cmd: crtp.HighLevelCommand) -> Optional[PiecewiseTrajectory]:
        """The trajectory ``start_trajectory`` names, read from memory now."""
        entry = self.trajectories.get(cmd.trajectory_id)
        if entry is None:
            logger.warning("emulated cf %d: trajectory %d is not defined", self.index,
                           cmd.trajectory_id)
            return None
        ttype, offset, n = entry
        try:
            if ttype == TRAJECTORY_TYPE_POLY4D:
                segments = parse_poly4d(bytes(self.trajectory_memory), offset, n)
            else:
                if cmd.time_scale != 1.0 or cmd.reversed:
                    # as the firmware: compressed ones run forwards at scale 1 only
                    raise ValueError("a compressed trajectory cannot be time-scaled "
                                     "or reversed")
                segments = parse_compressed(bytes(self.trajectory_memory), offset, n)
            return PiecewiseTrajectory(segments, self.time, time_scale=cmd.time_scale,
                                       reversed=cmd.reversed)
        except ValueError as exc:
            logger.warning("emulated cf %d: trajectory %d: %s", self.index,
                           cmd.trajectory_id, exc)
            return None

    def _localization(self, ch: int, data: bytes) -> None:
        if ch == crtp.LOC_POSITION_CH:
            pos = np.array(crtp.decode_extpos(data))
        elif data and data[0] == crtp.LOC_EXT_POSE:
            p, _q = crtp.decode_extpose(data)
            pos = np.array(p)
        elif data and data[0] == crtp.LOC_EMERGENCY_STOP:
            self._emergency_stop()
            return
        else:
            return
        self._record(("extpos", tuple(pos)))
        self.extpos = pos
        self.extpos_time = self.time
        self.extpos_count += 1
        self._set_bias(pos - self.body.position)

    def _set_armed(self, arm: bool) -> None:
        self.armed = arm
        if not arm:
            self._shutdown()

    def _emergency_stop(self) -> None:
        self.locked = True
        self._shutdown()

    def _shutdown(self) -> None:
        self.plan = None
        self.setpoint = _Setpoint("null", timestamp=self.time)
        self.body.stop()

    def _supervisor(self, ch: int, data: bytes) -> None:
        if not data:
            return
        cmd = data[0]
        if ch == 0 and cmd == 0x0C:
            self._send(Port.SUPERVISOR, 0, bytes([0x8C]) + struct.pack("<H", self.supervisor_bits()))
        elif ch == 1:
            if cmd == 0x01 and len(data) >= 2:
                ok = not self.locked
                if ok:
                    self._set_armed(bool(data[1]))
                self._send(Port.SUPERVISOR, 1, bytes([0x81, int(ok), int(self.armed)]))
            elif cmd == 0x02:
                self.locked = False
                self._send(Port.SUPERVISOR, 1, bytes([0x82, 1, 1]))
            elif cmd in (0x03, 0x04):
                self._emergency_stop()

    def supervisor_bits(self) -> int:
        """The supervisor state bitfield (cflib Supervisor bit positions)."""
        b = 0
        if not self.locked:
            b |= 1 << 0
        if self.armed or self.auto_arm:
            b |= 1 << 1
        if self.auto_arm:
            b |= 1 << 2
        if not self.locked and (self.armed or self.auto_arm):
            b |= 1 << 3
        if self.body.motors_on:
            b |= 1 << 4
        if self.locked:
            b |= 1 << 6
        if self.plan is not None:
            b |= 1 << 8
        return b

    # ------------------------------------------------------------------ simulation
    @property
    def can_fly(self) -> bool:
        return not self.locked and (self.armed or self.auto_arm)

    def _controller(self, dt: float) -> None:
        """Apply the winning setpoint to the body (commander.c + watchdog)."""
        now = self.time
        # the high-level commander offers its setpoint at its own priority
        if self.plan is not None:
            pos, vel, yaw, done = self.plan.sample(now)
            if PRIORITY_HIGHLEVEL >= self.priority:
                self.priority = PRIORITY_HIGHLEVEL
                self.setpoint = _Setpoint("trajectory", pos, vel, yaw=yaw, timestamp=now)
                self.watchdog = "ok"
            if done and self.plan.kind == "land":
                self.plan = None
                if self.setpoint.kind == "trajectory":
                    self.setpoint = _Setpoint("stop", timestamp=now)
        sp = self.setpoint
        age = now - sp.timestamp
        if sp.kind in ("null", "stop"):
            # commander.c ages every setpoint, a stop too: once it is older than
            # the stabilize timeout its priority lapses and the high-level
            # commander may fly again (cflib's close_link ends with a zero-thrust
            # setpoint, which must not lock out the next connection's take-off)
            if age > WDT_STABILIZE and self.priority == PRIORITY_CRTP:
                self.priority = PRIORITY_DISABLE
        else:
            if age > WDT_SHUTDOWN:
                if self.watchdog != "shutdown":
                    logger.info("emulated cf %d: watchdog shutdown", self.index)
                self.watchdog = "shutdown"
                self.setpoint = sp = _Setpoint("null", timestamp=sp.timestamp)
                self.priority = PRIORITY_DISABLE
            elif age > WDT_STABILIZE and sp.kind != "trajectory":
                if self.watchdog != "level":
                    self.watchdog = "level"
                    self._level_velocity = self.body.velocity.copy()
                    self._level_z = (sp.position[2] - self.bias[2] if sp.kind in
                                     ("position", "hover") else self.body.position[2])
                self.priority = PRIORITY_DISABLE
        if not self.can_fly or sp.kind in ("null", "stop"):
            if self.body.motors_on:
                self.body.stop()
            return
        yaw = sp.yaw
        if self.watchdog == "level":
            # attitude level, no horizontal control: coast (drag decays it), hold height
            v = self._level_velocity
            v[:2] *= math.exp(-dt / 1.0)
            vz = max(-1.0, min(1.0, 2.0 * (self._level_z - self.body.position[2])))
            self.body.set_velocity_setpoint((v[0], v[1], vz), yaw_rate=0.0)
        elif sp.kind in ("position", "trajectory"):
            self.body.set_position_setpoint(sp.position - self.bias, yaw=yaw,
                                            velocity_ff=sp.velocity)
        elif sp.kind == "velocity":
            self.body.set_velocity_setpoint(sp.velocity, yaw_rate=sp.yaw_rate)
        elif sp.kind == "hover":
            vz = max(-1.0, min(1.0, 2.0 * (sp.position[2] - self._estimate()[2])))
            self.body.set_velocity_setpoint((sp.velocity[0], sp.velocity[1], vz),
                                            yaw_rate=sp.yaw_rate)

    def step(self, dt: float) -> None:
        """Advance the emulator by ``dt`` seconds and emit due log packets."""
        with self.lock:
            self._controller(dt)
            self.body.step(dt, external_force=self.external_force)
            self.time += dt
            self._emit_logs()

    def _log_value(self, idx: int) -> float:
        g, n, _t = LOG_VARIABLES[idx]
        b = self.body
        est = self._estimate()
        if g in ("stateEstimate", "kalman"):
            key = n.replace("state", "").lower() if g == "kalman" else n
            if key in ("x", "y", "z"):
                return float(est["xyz".index(key)])
            if key in ("vx", "vy", "vz"):
                return float(b.velocity["xyz".index(key[1])])
            if key == "yaw":
                return math.degrees(b.yaw)
            if key == "qz":
                return math.sin(b.yaw / 2.0)
            if key == "qw":
                return math.cos(b.yaw / 2.0)
            if key.startswith("varp"):
                return 1e-4
            return 0.0
        if g == "stabilizer":
            if n == "yaw":
                return math.degrees(b.yaw)
            if n == "thrust":
                return float(b.thrust) / b.params.max_thrust * 60000.0 if b.motors_on else 0.0
            return 0.0
        if g == "locSrv":
            return float(self.extpos["xyz".index(n)]) if self.extpos is not None else 0.0
        if g == "pm":
            return 4.0 if n == "vbat" else 0.0
        if g == "supervisor":
            return float(self.supervisor_bits())
        if g == "range":
            if n != "zrange":       # the emulated world has no walls or ceiling
                return float(RANGE_NOTHING_SEEN) if self._multiranger else 0.0
            # the downward ToF sensor of a flow / z-ranger deck (4 m range)
            return min(max(0.0, float(b.position[2])), 4.0) * 1000.0 if self._ranging else 0.0
        return 0.0

    def _emit_logs(self) -> None:
        if not self._log_blocks or self.transmit is None:
            return
        ts = int(self.time * 1000) & 0xFFFFFF
        for blk in self._log_blocks.values():
            if not blk.running or self.time + 1e-9 < blk.next_time:
                continue
            blk.next_time += blk.period
            if blk.next_time < self.time:
                blk.next_time = self.time + blk.period
            payload = bytes([blk.ident]) + struct.pack("<I", ts)[:3]
            for idx, ftype in blk.variables:
                fmt = _LOG_FMT[ftype]
                v = self._log_value(idx)
                if fmt in ("<f", "<e"):
                    payload += struct.pack(fmt, v)
                else:
                    lo, hi = {"<B": (0, 255), "<b": (-128, 127), "<H": (0, 65535),
                              "<h": (-32768, 32767), "<L": (0, 2**32 - 1),
                              "<i": (-2**31, 2**31 - 1)}[fmt]
                    payload += struct.pack(fmt, int(min(max(round(v), lo), hi)))
            self._send(Port.LOGGING, 2, payload)

    # ------------------------------------------------------------------ inspection
    @property
    def position(self) -> np.ndarray:
        with self.lock:
            return self.body.position.copy()

    @property
    def motors_on(self) -> bool:
        return bool(self.body.motors_on)

    def __repr__(self) -> str:
        p = self.body.position
        return (f"<EmulatedCrazyflie {self.index} at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})"
                f" {'flying' if self.body.motors_on else 'idle'}>")
