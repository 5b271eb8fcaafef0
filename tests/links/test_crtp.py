"""CRTP decoding: exactly the bytes cflib's Commander / HighLevelCommander / Localization emit."""
from __future__ import annotations

import math
import struct
import warnings

import pytest

from pybuzz.links.emulated import crtp


def test_decode_position_and_velocity_by_layout() -> None:
    sp = crtp.decode_generic_setpoint(struct.pack("<Bffff", 7, 1.0, -2.0, 0.5, 90.0))
    assert (sp.kind, sp.x, sp.y, sp.z, sp.yaw) == ("position", 1.0, -2.0, 0.5, 90.0)
    sp = crtp.decode_generic_setpoint(struct.pack("<Bffff", 8, 0.25, 0.5, -0.5, 30.0))
    assert (sp.kind, sp.vx, sp.vy, sp.vz, sp.yaw_rate, sp.legacy) == \
        ("velocity_world", 0.25, 0.5, -0.5, 30.0, False)


def test_legacy_encodings_negate_yaw_rate_back() -> None:
    sp = crtp.decode_generic_setpoint(struct.pack("<Bffff", 1, 0.25, 0.0, 0.0, -30.0))
    assert (sp.kind, sp.yaw_rate, sp.legacy) == ("velocity_world", 30.0, True)
    sp = crtp.decode_generic_setpoint(struct.pack("<Bffff", 5, 0.5, 0.0, -10.0, 0.4))
    assert (sp.kind, sp.vx, sp.yaw_rate, sp.z) == ("hover", 0.5, 10.0, pytest.approx(0.4))
    sp = crtp.decode_generic_setpoint(struct.pack("<Bffff", 2, 1.0, 2.0, -5.0, 0.3))
    assert (sp.kind, sp.roll, sp.pitch, sp.yaw_rate) == ("zdistance", 1.0, 2.0, 5.0)


def test_bad_packets_raise() -> None:
    with pytest.raises(ValueError, match="setpoint type 7: 3 bytes, expected 16"):
        crtp.decode_generic_setpoint(b"\x07abc")
    with pytest.raises(ValueError, match="unknown generic setpoint type 99"):
        crtp.decode_generic_setpoint(b"\x63")
    with pytest.raises(ValueError, match="extpos: 4 bytes, expected 12"):
        crtp.decode_extpos(b"abcd")


class _Capture:
    """Stands in for cflib.Crazyflie: records packets and fakes the protocol version."""

    def __init__(self, version: int) -> None:
        self.packets = []
        v = version

        class _P:
            def get_protocol_version(self) -> int:
                return v
        self.platform = _P()

    def send_packet(self, pk, *a, **k) -> None:
        self.packets.append((pk.header, bytes(pk.data)))


@pytest.mark.parametrize("version", [8, 12])
def test_cflib_commander_packets_decode(version: int) -> None:
    pytest.importorskip("cflib")
    from cflib.crazyflie.commander import Commander
    from cflib.crazyflie.high_level_commander import HighLevelCommander
    from cflib.crazyflie.localization import Localization
    cap = _Capture(version)
    c = Commander(cap)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        c.send_velocity_world_setpoint(0.1, 0.2, 0.3, 45.0)
        c.send_hover_setpoint(0.5, -0.5, -20.0, 0.7)
    c.send_position_setpoint(1.0, 2.0, 0.5, 180.0)
    c.send_notify_setpoint_stop(100)
    c.send_setpoint(0, 0, 0, 0)
    decoded = []
    for h, d in cap.packets:
        port, ch = crtp.split_header(h)
        if port == crtp.Port.COMMANDER_GENERIC and ch == 0:
            decoded.append(crtp.decode_generic_setpoint(d))
        elif port == crtp.Port.COMMANDER_GENERIC and ch == 1:
            decoded.append(("notify_stop", crtp.decode_notify_stop(d)))
        else:
            assert port == crtp.Port.COMMANDER
            decoded.append(crtp.decode_rpyt(d))
    v, hv, p, ns, rpyt = decoded
    assert v.kind == "velocity_world" and v.legacy == (version <= 8)
    assert (round(v.vx, 5), round(v.vy, 5), round(v.vz, 5), v.yaw_rate) == (0.1, 0.2, 0.3, 45.0)
    assert (hv.kind, hv.vx, hv.vy, hv.yaw_rate, round(hv.z, 5)) == ("hover", 0.5, -0.5, -20.0, 0.7)
    assert (p.kind, p.x, p.y, p.z, p.yaw) == ("position", 1.0, 2.0, 0.5, 180.0)
    assert ns == ("notify_stop", 100)
    assert (rpyt.kind, rpyt.thrust) == ("rpyt", 0.0)

    cap.packets.clear()
    hl = HighLevelCommander(cap)
    hl.takeoff(0.5, 2.0)
    hl.go_to(1.0, -1.0, 0.5, math.pi / 2, 3.0, relative=True)
    hl.land(0.0, 1.5, yaw=None)
    hl.stop()
    t, g, la, st = [crtp.decode_high_level(d) for _h, d in cap.packets]
    assert (t.kind, t.z, t.duration, t.use_current_yaw) == ("takeoff", 0.5, 2.0, False)
    assert (g.kind, g.x, g.y, g.z, g.relative, g.duration) == ("go_to", 1.0, -1.0, 0.5, True, 3.0)
    assert g.yaw == pytest.approx(math.pi / 2)
    assert g.command == (crtp.HL_GO_TO_2 if version >= 8 else crtp.HL_GO_TO)
    assert (la.kind, la.use_current_yaw, la.duration) == ("land", True, 1.5)
    assert st.kind == "stop"

    cap.packets.clear()
    loc = Localization(_LocCf(cap))
    loc.send_extpos([1.0, 2.0, 3.0])
    loc.send_extpose([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0])
    (h1, d1), (h2, d2) = cap.packets
    assert crtp.split_header(h1) == (crtp.Port.LOCALIZATION, 0)
    assert crtp.decode_extpos(d1) == (1.0, 2.0, 3.0)
    assert crtp.decode_extpose(d2) == ((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))


class _LocCf:
    def __init__(self, cap: _Capture) -> None:
        self._cap = cap
        self.platform = cap.platform

    def add_port_callback(self, *a) -> None:
        pass

    def send_packet(self, pk, *a, **k) -> None:
        self._cap.send_packet(pk)


@pytest.mark.parametrize("version", [9, 12])
def test_cflib_trajectory_commands_decode(version: int) -> None:
    pytest.importorskip("cflib")
    from cflib.crazyflie.high_level_commander import HighLevelCommander
    cap = _Capture(version)
    hl = HighLevelCommander(cap)
    hl.define_trajectory(3, 264, 7)
    hl.define_trajectory(4, 0, 2, type=HighLevelCommander.TRAJECTORY_TYPE_POLY4D_COMPRESSED)
    hl.start_trajectory(3, 2.0, relative_position=True, reversed=True, group_mask=2)
    d1, d2, st = [crtp.decode_high_level(d) for _h, d in cap.packets]
    assert (d1.kind, d1.trajectory_id, d1.location, d1.trajectory_type, d1.offset,
            d1.n_pieces) == ("define_trajectory", 3, 1, 0, 264, 7)
    assert (d2.trajectory_id, d2.trajectory_type, d2.n_pieces) == (4, 1, 2)
    assert (st.kind, st.trajectory_id, st.time_scale, st.relative, st.reversed,
            st.group_mask, st.relative_yaw) == ("start_trajectory", 3, 2.0, True, True, 2, False)
    assert st.command == (crtp.HL_START_TRAJECTORY_2 if version >= 10 else
                          crtp.HL_START_TRAJECTORY)
