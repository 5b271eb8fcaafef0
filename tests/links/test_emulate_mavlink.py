"""``pybuzz emulate mavlink``: copters a plain pymavlink client flies as MAVProxy would."""
from __future__ import annotations

import math
import time
from typing import Any, Optional

import pytest

from links_helpers import free_udp_port, served

pytest.importorskip("pymavlink")

from pymavlink import mavutil  # noqa: E402

from pybuzz.links.emulated.mavlink_copter import (DEFAULT_HOME, EmulatedCopter,  # noqa: E402
                                                  global_to_ned, ned_to_global)

ml = mavutil.mavlink


class Gcs:
    """A minimal ground station on pymavlink: GCS heartbeats, bounded waits."""

    def __init__(self, uri: str) -> None:
        self.m = mavutil.mavlink_connection(uri, source_system=255, source_component=190)
        self.last_hb = 0.0

    def beat(self) -> None:
        if time.monotonic() - self.last_hb > 0.5:
            self.last_hb = time.monotonic()
            self.m.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def recv(self, type: Any, timeout: float, cond: Any = None) -> Optional[Any]:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.beat()
            msg = self.m.recv_match(type=type, blocking=True, timeout=0.1)
            if msg is not None and (cond is None or cond(msg)):
                return msg
        return None

    def command(self, command: int, *params: float, sysid: int = 1) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.m.mav.command_long_send(sysid, 1, command, 0, *p)
        ack = self.recv("COMMAND_ACK", 2.0, lambda a: a.command == command)
        assert ack is not None, f"no COMMAND_ACK for {command}"
        return int(ack.result)

    def close(self) -> None:
        self.m.close()


def test_global_conversion_round_trip() -> None:
    lat, lon, alt = ned_to_global(DEFAULT_HOME, (10.0, -5.0, -2.0))
    assert lat > DEFAULT_HOME[0] and lon < DEFAULT_HOME[1] and alt == DEFAULT_HOME[2] + 2.0
    assert global_to_ned(DEFAULT_HOME, lat, lon, alt) == pytest.approx([10.0, -5.0, -2.0])


def _fly_guided(gcs: Gcs, sysid: int) -> None:
    """What a MAVProxy user types: mode guided, arm throttle, takeoff 2, guided LAT LON 2."""
    hb = gcs.recv("HEARTBEAT", 3.0, lambda h: h.get_srcSystem() == sysid)
    assert hb is not None and hb.type == ml.MAV_TYPE_QUADROTOR
    assert hb.autopilot == ml.MAV_AUTOPILOT_ARDUPILOTMEGA
    start = gcs.recv("GLOBAL_POSITION_INT", 2.0)
    local = gcs.recv("LOCAL_POSITION_NED", 2.0)
    assert start is not None and local is not None and start.relative_alt == 0
    gcs.m.target_system = sysid
    gcs.m.set_mode_apm(gcs.m.mode_mapping()["GUIDED"])
    assert gcs.recv("HEARTBEAT", 3.0, lambda h: h.custom_mode == 4) is not None
    gcs.m.arducopter_arm()
    assert gcs.recv("HEARTBEAT", 3.0,
                    lambda h: h.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    assert gcs.command(ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0,
                       sysid=sysid) == ml.MAV_RESULT_ACCEPTED
    gp = gcs.recv("GLOBAL_POSITION_INT", 6.0, lambda g: abs(g.relative_alt - 2000) < 100)
    assert gp is not None, "no take-off to 2.0 m"
    assert abs(gp.lat - start.lat) < 10 and abs(gp.lon - start.lon) < 10   # straight up
    assert abs(gp.alt - start.alt - 2000) < 100
    # MAVProxy's "guided": a MISSION_ITEM_INT with current = 2, 4 m north, 2 m up
    lat, lon, _alt = ned_to_global((start.lat / 1e7, start.lon / 1e7, 0.0), (4.0, 0.0, 0.0))
    gcs.m.mav.mission_item_int_send(sysid, 1, 0, ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                    ml.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0,
                                    int(round(lat * 1e7)), int(round(lon * 1e7)), 2.0)
    ack = gcs.recv("MISSION_ACK", 2.0)
    assert ack is not None and ack.type == ml.MAV_MISSION_ACCEPTED
    lp = gcs.recv("LOCAL_POSITION_NED", 8.0,
                  lambda p: abs(p.x - local.x - 4.0) < 0.1 and abs(p.y - local.y) < 0.1
                  and abs(p.z + 2.0) < 0.1)
    assert lp is not None, "did not reach the guided point"
    assert gcs.command(ml.MAV_CMD_NAV_LAND, sysid=sysid) == ml.MAV_RESULT_ACCEPTED
    hb = gcs.recv("HEARTBEAT", 10.0, lambda h: not h.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and hb.custom_mode == 9, "did not land and disarm"


@pytest.mark.slow
@pytest.mark.slow
def test_emulate_mavlink_serves_two_copters_and_reconnects() -> None:
    port = free_udp_port()
    with served(["mavlink", "--count", "2", "--port", str(port), "--spacing", "3"], 2) as lines:
        assert lines == [f"copter 0: udpout:127.0.0.1:{port} (system id 1)",
                         f"copter 1: udpout:127.0.0.1:{port + 1} (system id 2)"]
        # copter 1 starts 3 m east of copter 0's home, in the same local frame,
        # and has its own home where it starts
        _lat1, lon1, _ = ned_to_global(DEFAULT_HOME, (0.0, 3.0, 0.0))
        gcs = Gcs(f"udpout:127.0.0.1:{port + 1}")
        try:
            home = gcs.recv("HOME_POSITION", 7.0)
            assert home is not None and abs(home.longitude / 1e7 - lon1) < 1e-6
            assert (home.x, home.y, home.z) == (0.0, 3.0, 0.0)
            origin = gcs.recv("GPS_GLOBAL_ORIGIN", 2.0)
            assert origin is not None and origin.longitude == round(DEFAULT_HOME[1] * 1e7)
            lp = gcs.recv("LOCAL_POSITION_NED", 2.0)
            assert lp is not None and (lp.x, lp.y, lp.z) == (0.0, 3.0, 0.0)
            gcs.m.mav.mission_request_list_send(2, 1)
            count = gcs.recv("MISSION_COUNT", 2.0)
            assert count is not None and count.count == 0
            st = gcs.recv("SYS_STATUS", 2.0)
            assert st is not None and st.voltage_battery == 12600
            _fly_guided(gcs, 2)
        finally:
            gcs.close()
        # a second session, from a new socket, behaves like the first
        gcs = Gcs(f"udpout:127.0.0.1:{port + 1}")
        try:
            _fly_guided(gcs, 2)
        finally:
            gcs.close()


@pytest.mark.slow
@pytest.mark.slow
def test_set_position_target_frames_and_params() -> None:
    with EmulatedCopter(climb_rate=3.0, max_speed=5.0) as cop:
        gcs = Gcs(cop.uri)
        try:
            assert gcs.recv("HEARTBEAT", 3.0) is not None
            gcs.m.target_system = 1
            gcs.m.mav.param_request_list_send(1, 1)
            names = set()
            end = time.monotonic() + 2.0
            while time.monotonic() < end and len(names) < len(cop.params):
                pv = gcs.recv("PARAM_VALUE", 0.5)
                if pv is not None:
                    names.add(pv.param_id)
                    assert pv.param_count == len(cop.params)
            assert names == set(cop.params)
            # MAVLink-FTP (MAVProxy tries it for parameters first) is refused at once
            req = bytearray(251)
            req[0], req[2], req[3] = 5, 1, 4            # seq 5, session 1, OpenFileRO
            gcs.m.mav.file_transfer_protocol_send(0, 1, 1, list(req))
            nak = gcs.recv("FILE_TRANSFER_PROTOCOL", 2.0)
            assert nak is not None and list(nak.payload[:6]) == [6, 0, 1, 129, 1, 4]
            assert nak.payload[12] == 10                  # FileNotFound
            assert gcs.command(ml.MAV_CMD_DO_SET_MODE, 1, 4) == ml.MAV_RESULT_ACCEPTED
            assert gcs.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ml.MAV_RESULT_ACCEPTED
            assert gcs.command(ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5) == \
                ml.MAV_RESULT_ACCEPTED
            assert gcs.recv("LOCAL_POSITION_NED", 4.0, lambda p: abs(p.z + 1.5) < 0.05)
            # body-offset frame: 1 m "forward" with yaw 0 is 1 m north
            gcs.m.mav.set_position_target_local_ned_send(
                0, 1, 1, ml.MAV_FRAME_BODY_OFFSET_NED, 0b110111111000, 1.0, 0, 0,
                0, 0, 0, 0, 0, 0, 0, 0)
            assert gcs.recv("LOCAL_POSITION_NED", 4.0, lambda p: abs(p.x - 1.0) < 0.05)
            # global target, relative altitude 3 m, 2 m east of home
            lat, lon, _ = ned_to_global(cop.origin, (0.0, 2.0, 0.0))
            gcs.m.mav.set_position_target_global_int_send(
                0, 1, 1, ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000,
                int(lat * 1e7), int(lon * 1e7), 3.0, 0, 0, 0, 0, 0, 0, 0, 0)
            assert gcs.recv("GLOBAL_POSITION_INT", 5.0,
                            lambda g: abs(g.relative_alt - 3000) < 60
                            and abs(g.lon / 1e7 - lon) < 2e-7) is not None
            assert gcs.command(ml.MAV_CMD_CONDITION_YAW, 90, 30, 1, 0) == ml.MAV_RESULT_ACCEPTED
            att = gcs.recv("ATTITUDE", 5.0, lambda a: abs(a.yaw - math.pi / 2) < 0.05)
            assert att is not None
            assert gcs.command(ml.MAV_CMD_REQUEST_MESSAGE,
                               ml.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ml.MAV_RESULT_ACCEPTED
            av = gcs.recv("AUTOPILOT_VERSION", 2.0)
            assert av is not None and av.capabilities & ml.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            assert gcs.command(ml.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ml.MAV_RESULT_ACCEPTED
            cop.params["RTL_ALT"] = 400.0
            assert gcs.recv("LOCAL_POSITION_NED", 12.0,
                            lambda p: math.hypot(p.x, p.y) < 0.3 and p.z > -0.05) is not None
            assert gcs.recv("HEARTBEAT", 3.0,
                            lambda h: not h.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED)
        finally:
            gcs.close()


def test_out_pushes_to_a_listening_ground_station() -> None:
    listen_port = free_udp_port()
    gcs = Gcs(f"udpin:127.0.0.1:{listen_port}")        # a GCS that waits to be called
    try:
        with EmulatedCopter(system_id=7, outputs=[f"udpout:127.0.0.1:{listen_port}"]):
            hb = gcs.recv("HEARTBEAT", 3.0, lambda h: h.get_srcSystem() == 7)
            assert hb is not None
            gcs.m.target_system = 7
            assert gcs.command(ml.MAV_CMD_DO_SET_MODE, 1, 4, sysid=7) == ml.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()


@pytest.mark.parametrize("argv, message", [
    (["mavlink", "--deck", "flow2"], "--deck applies to 'emulate crazyflie' only"),
    (["crazyflie", "--home", "1,2,3"], "--home applies to 'emulate mavlink' only"),
    (["mavlink", "--home", "1,2"], "--home 1,2: expected LAT,LON,ALT"),
    (["mavlink", "--out", "udp:10.0.0.1:14550"],
     "--out udp:10.0.0.1:14550: the emulator talks to loopback addresses only"),
    (["mavlink", "--system-id", "255", "--count", "2"],
     "--system-id 255: the ids 255..256 must lie in 1..255"),
    (["crazyflie", "--deck", "flow3"],
     "--deck: unknown deck 'flow3' (known: flow2, flow, zranger2, multiranger, "
     "lighthouse4, locodeck, ledring, ai, none)"),
])
def test_usage_errors_are_one_line(argv, message, capsys) -> None:
    from pybuzz.cli import main
    assert main(["emulate", *argv]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == f"pybuzz emulate: {message}\n"


@pytest.mark.parametrize("vehicle, message", [
    ("crazyflie", "cannot bind UDP ports {p}..{p}: Address already in use"),
    ("mavlink", "cannot bind UDP port {p}: Address already in use"),
])
def test_busy_port_is_one_line_exit_1(vehicle: str, message: str, capsys) -> None:
    import socket
    from pybuzz.cli import main
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    p = busy.getsockname()[1]
    try:
        assert main(["emulate", vehicle, "--port", str(p)]) == 1
    finally:
        busy.close()
    out, err = capsys.readouterr()
    assert out == "" and err == f"pybuzz emulate: {message.format(p=p)}\n"
