"""CRTP packet layout, as the Crazyflie firmware decodes what cflib sends.

Pure functions, no cflib import: a packet is a header byte and up to 30 data
bytes.  Header = port << 4 | 0b1100 | channel (the two link bits are set by
cflib for bootloader compatibility and ignored here).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Optional, Tuple

__all__ = [
    "Port", "MAX_DATA_SIZE", "header", "split_header", "GenericSetpoint",
    "decode_generic_setpoint", "decode_rpyt", "HighLevelCommand", "decode_high_level",
    "decode_extpos", "decode_extpose", "decode_notify_stop", "PROTOCOL_VERSION",
    "MAGIC",
]

MAX_DATA_SIZE = 30
#: CRTP protocol version reported by the emulator (cflib >= 12: supervisor port)
PROTOCOL_VERSION = 12
#: the link-control "source" reply that tells cflib it talks to a Crazyflie
MAGIC = b"Bitcraze Crazyflie"


class Port:
    CONSOLE = 0x0
    PARAM = 0x2
    COMMANDER = 0x3
    MEM = 0x4
    LOGGING = 0x5
    LOCALIZATION = 0x6
    COMMANDER_GENERIC = 0x7
    SETPOINT_HL = 0x8
    SUPERVISOR = 0x9
    PLATFORM = 0xD
    LINKCTRL = 0xF


def header(port: int, channel: int) -> int:
    """The header byte the firmware sends for ``port``/``channel``."""
    return ((port & 0x0F) << 4) | 0x0C | (channel & 0x03)


def split_header(h: int) -> Tuple[int, int]:
    """(port, channel) of a header byte."""
    return (h >> 4) & 0x0F, h & 0x03


# -- generic commander (port 7, channel 0) -----------------------------------
TYPE_STOP = 0
TYPE_VELOCITY_WORLD_LEGACY = 1
TYPE_ZDISTANCE_LEGACY = 2
TYPE_HOVER_LEGACY = 5
TYPE_FULL_STATE = 6
TYPE_POSITION = 7
TYPE_VELOCITY_WORLD = 8
TYPE_ZDISTANCE = 9
TYPE_HOVER = 10
TYPE_MANUAL = 11
META_NOTIFY_SETPOINT_STOP = 0


@dataclass(frozen=True)
class GenericSetpoint:
    """A decoded setpoint in firmware units (m, m/s, degrees, deg/s).

    ``kind``: ``stop``, ``position``, ``velocity_world``, ``hover`` (body-frame
    vx, vy + absolute z), ``zdistance`` (roll/pitch + z), ``full_state``,
    ``manual`` or ``rpyt``.
    """

    kind: str
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw: float = 0.0        # degrees (absolute)
    yaw_rate: float = 0.0   # deg/s, counter-clockwise positive
    roll: float = 0.0
    pitch: float = 0.0
    thrust: float = 0.0
    legacy: bool = False


def decode_generic_setpoint(data: bytes) -> GenericSetpoint:
    """Decode a port-7 channel-0 packet exactly as crtp_commander_generic.c does.

    Legacy encodings (cflib with protocol <= 8) carry the yaw rate negated;
    the firmware negates it back, so ``yaw_rate`` has one meaning for both.
    Raises ``ValueError`` on an unknown type or a wrong length.
    """
    if not data:
        raise ValueError("empty generic setpoint")
    t = data[0]
    body = bytes(data[1:])
    if t == TYPE_STOP:
        return GenericSetpoint("stop")
    if t in (TYPE_POSITION, TYPE_VELOCITY_WORLD, TYPE_VELOCITY_WORLD_LEGACY,
             TYPE_HOVER, TYPE_HOVER_LEGACY, TYPE_ZDISTANCE, TYPE_ZDISTANCE_LEGACY):
        if len(body) != 16:
            raise ValueError(f"setpoint type {t}: {len(body)} bytes, expected 16")
        a, b, c, d = struct.unpack("<ffff", body)
        legacy = t in (TYPE_VELOCITY_WORLD_LEGACY, TYPE_HOVER_LEGACY, TYPE_ZDISTANCE_LEGACY)
        if t == TYPE_POSITION:
            return GenericSetpoint("position", x=a, y=b, z=c, yaw=d)
        if t in (TYPE_VELOCITY_WORLD, TYPE_VELOCITY_WORLD_LEGACY):
            return GenericSetpoint("velocity_world", vx=a, vy=b, vz=c,
                                   yaw_rate=-d if legacy else d, legacy=legacy)
        if t in (TYPE_HOVER, TYPE_HOVER_LEGACY):
            return GenericSetpoint("hover", vx=a, vy=b, yaw_rate=-c if legacy else c,
                                   z=d, legacy=legacy)
        return GenericSetpoint("zdistance", roll=a, pitch=b, yaw_rate=-c if legacy else c,
                               z=d, legacy=legacy)
    if t == TYPE_FULL_STATE:
        if len(body) != 2 * 9 + 4 + 2 * 3:
            raise ValueError(f"full state setpoint: {len(body)} bytes, expected 28")
        v = struct.unpack("<hhhhhhhhhIhhh", body)
        return GenericSetpoint("full_state", x=v[0] / 1000.0, y=v[1] / 1000.0, z=v[2] / 1000.0,
                               vx=v[3] / 1000.0, vy=v[4] / 1000.0, vz=v[5] / 1000.0,
                               yaw_rate=v[12] / 1000.0)
    if t == TYPE_MANUAL:
        if len(body) != 15:
            raise ValueError(f"manual setpoint: {len(body)} bytes, expected 15")
        roll, mpitch, yawrate, thrust, _rate = struct.unpack("<fffHB", body)
        return GenericSetpoint("manual", roll=roll, pitch=-mpitch, yaw_rate=yawrate,
                               thrust=float(thrust))
    raise ValueError(f"unknown generic setpoint type {t}")


def decode_rpyt(data: bytes) -> GenericSetpoint:
    """Decode the legacy port-3 roll/pitch/yawrate/thrust setpoint."""
    if len(data) != 14:
        raise ValueError(f"rpyt setpoint: {len(data)} bytes, expected 14")
    roll, mpitch, yawrate, thrust = struct.unpack("<fffH", bytes(data))
    return GenericSetpoint("rpyt", roll=roll, pitch=-mpitch, yaw_rate=yawrate,
                           thrust=float(thrust))


def decode_notify_stop(data: bytes) -> Optional[int]:
    """Port-7 channel-1 meta command: remain-valid milliseconds of notify-stop, or None."""
    if len(data) >= 5 and data[0] == META_NOTIFY_SETPOINT_STOP:
        return int(struct.unpack("<I", bytes(data[1:5]))[0])
    return None


# -- high-level commander (port 8) --------------------------------------------
HL_SET_GROUP_MASK = 0
HL_STOP = 3
HL_GO_TO = 4
HL_START_TRAJECTORY = 5
HL_DEFINE_TRAJECTORY = 6
HL_TAKEOFF_2 = 7
HL_LAND_2 = 8
HL_SPIRAL = 11
HL_GO_TO_2 = 12
HL_START_TRAJECTORY_2 = 13
# legacy (pre-2018) takeoff/land without yaw
HL_TAKEOFF = 1
HL_LAND = 2


@dataclass(frozen=True)
class HighLevelCommand:
    """A decoded high-level command; yaw in radians (as the firmware takes it)."""

    #: takeoff, land, go_to, stop, set_group_mask, start_trajectory,
    #: define_trajectory or unsupported
    kind: str
    group_mask: int = 0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    use_current_yaw: bool = False
    duration: float = 0.0
    relative: bool = False
    linear: bool = False
    command: int = 0
    trajectory_id: int = 0      # start_trajectory / define_trajectory
    time_scale: float = 1.0
    reversed: bool = False
    relative_yaw: bool = False
    trajectory_type: int = 0    # 0 Poly4D, 1 compressed
    location: int = 0           # 1: trajectory memory
    offset: int = 0
    n_pieces: int = 0


def decode_high_level(data: bytes) -> HighLevelCommand:
    """Decode a port-8 packet (crtp_commander_high_level.c layouts)."""
    if not data:
        raise ValueError("empty high-level command")
    c = data[0]
    b = bytes(data)
    if c == HL_SET_GROUP_MASK:
        return HighLevelCommand("set_group_mask", group_mask=b[1], command=c)
    if c == HL_STOP:
        return HighLevelCommand("stop", group_mask=b[1], command=c)
    if c in (HL_TAKEOFF_2, HL_LAND_2):
        gm, h, yaw, cur, dur = struct.unpack("<Bff?f", b[1:15])
        return HighLevelCommand("takeoff" if c == HL_TAKEOFF_2 else "land", group_mask=gm,
                                z=h, yaw=yaw, use_current_yaw=cur, duration=dur, command=c)
    if c in (HL_TAKEOFF, HL_LAND):
        gm, h, dur = struct.unpack("<Bff", b[1:10])
        return HighLevelCommand("takeoff" if c == HL_TAKEOFF else "land", group_mask=gm,
                                z=h, use_current_yaw=True, duration=dur, command=c)
    if c == HL_GO_TO:
        gm, rel, x, y, z, yaw, dur = struct.unpack("<BBfffff", b[1:23])
        return HighLevelCommand("go_to", group_mask=gm, relative=bool(rel), x=x, y=y, z=z,
                                yaw=yaw, duration=dur, command=c)
    if c == HL_GO_TO_2:
        gm, rel, lin, x, y, z, yaw, dur = struct.unpack("<BBBfffff", b[1:24])
        return HighLevelCommand("go_to", group_mask=gm, relative=bool(rel), linear=bool(lin),
                                x=x, y=y, z=z, yaw=yaw, duration=dur, command=c)
    if c == HL_START_TRAJECTORY:
        gm, rel, rev, tid, ts = struct.unpack("<BBBBf", b[1:9])
        return HighLevelCommand("start_trajectory", group_mask=gm, relative=bool(rel),
                                reversed=bool(rev), trajectory_id=tid, time_scale=ts, command=c)
    if c == HL_START_TRAJECTORY_2:
        gm, rel, rely, rev, tid, ts = struct.unpack("<BBBBBf", b[1:10])
        return HighLevelCommand("start_trajectory", group_mask=gm, relative=bool(rel),
                                relative_yaw=bool(rely), reversed=bool(rev),
                                trajectory_id=tid, time_scale=ts, command=c)
    if c == HL_DEFINE_TRAJECTORY:
        tid, loc, ttype, off, n = struct.unpack("<BBBIB", b[1:9])
        return HighLevelCommand("define_trajectory", trajectory_id=tid, location=loc,
                                trajectory_type=ttype, offset=off, n_pieces=n, command=c)
    return HighLevelCommand("unsupported", group_mask=b[1] if len(b) > 1 else 0, command=c)


# -- localization (port 6) -----------------------------------------------------
LOC_POSITION_CH = 0
LOC_GENERIC_CH = 1
LOC_EXT_POSE = 8
LOC_EMERGENCY_STOP = 3
LOC_EMERGENCY_STOP_WATCHDOG = 4


def decode_extpos(data: bytes) -> Tuple[float, float, float]:
    """Port-6 channel-0 external position (x, y, z in metres)."""
    if len(data) != 12:
        raise ValueError(f"extpos: {len(data)} bytes, expected 12")
    x, y, z = struct.unpack("<fff", bytes(data))
    return x, y, z


def decode_extpose(data: bytes) -> Tuple[Tuple[float, float, float],
                                         Tuple[float, float, float, float]]:
    """Port-6 channel-1 EXT_POSE: position and quaternion (x, y, z, w)."""
    if len(data) != 29 or data[0] != LOC_EXT_POSE:
        raise ValueError("not an EXT_POSE packet")
    v = struct.unpack("<fffffff", bytes(data[1:]))
    return (v[0], v[1], v[2]), (v[3], v[4], v[5], v[6])
