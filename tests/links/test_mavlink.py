"""MavlinkLink (real pymavlink) against the emulated copter on loopback UDP."""
from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

from links_helpers import near

pytest.importorskip("pymavlink")

from pybuzz.links import LinkError, LinkTimeout  # noqa: E402
from pybuzz.links.emulated.mavlink_copter import EmulatedCopter  # noqa: E402
from pybuzz.links.mavlink import MavlinkLink, enu_to_ned, yaw_enu_to_ned  # noqa: E402


def test_frame_conversions() -> None:
    assert enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)      # east
    assert yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)      # north


@pytest.mark.slow
def test_mode_arm_takeoff_targets_land() -> None:
    with EmulatedCopter(climb_rate=2.0, max_speed=4.0) as cop:
        link = MavlinkLink(cop.uri, rate=10)
        link.open(timeout=3.0)
        try:
            st = link.state
            assert (st.mode, st.armed, link.autopilot) == ("STABILIZE", False, 3)
            with pytest.raises(LinkError, match=r"command 22 rejected: MAV_RESULT_FAILED$"):
                link._command(link.ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0)
            link.set_param("LAND_SPEED", 200)
            assert link.get_param("LAND_SPEED") == 200.0
            link.takeoff(1.0)
            st = link.state
            assert (st.mode, st.armed) == ("GUIDED", True)
            assert link.wait_until(lambda s: abs(s.position[2] - 1.0) < 0.05, 4.0)
            link.set_position_setpoint((2.0, -1.0, 1.5), yaw=math.pi / 2)
            assert link.wait_until(lambda s: near(s.position, (2.0, -1.0, 1.5), 0.05), 5.0)
            assert near(cop.position_enu(), (2.0, -1.0, 1.5), 0.05)
            assert abs(cop.position[0] - (-1.0)) < 0.05 and abs(cop.position[1] - 2.0) < 0.05
            assert link.wait_until(lambda s: abs(s.yaw - math.pi / 2) < 0.05, 3.0)
            n = cop.received.get("SET_POSITION_TARGET_LOCAL_NED", 0)
            time.sleep(0.5)
            assert cop.received["SET_POSITION_TARGET_LOCAL_NED"] - n >= 3   # re-sent at 10 Hz
            link.set_velocity_setpoint((0.0, 1.0, 0.0))
            assert link.wait_until(lambda s: s.position[1] > -0.5, 3.0)
            start = link.state.position
            link.go_to((0.0, 0.5, 0.0), relative=True)
            assert link.setpoint is None                   # go_to ends streaming
            goal = start + np.array([0.0, 0.5, 0.0])
            assert link.wait_until(lambda s: near(s.position, goal, 0.1), 3.0)
            link.land()
            assert link.wait_until(lambda s: not s.armed and s.position[2] < 0.01, 4.0)
            assert link.state.mode == "LAND"
        finally:
            link.close()
    assert cop.received["HEARTBEAT"] >= 1


def test_no_heartbeat_times_out() -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    try:
        link = MavlinkLink(f"udpout:127.0.0.1:{sock.getsockname()[1]}")
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout, match=r"no heartbeat within 0.6 s$"):
            link.open(timeout=0.6)
        assert not link.is_open
    finally:
        sock.close()
    with EmulatedCopter(responsive=False) as mute:
        with pytest.raises(LinkTimeout, match="no heartbeat"):
            MavlinkLink(mute.uri).open(timeout=0.5)
