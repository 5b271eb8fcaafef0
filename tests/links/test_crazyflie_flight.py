"""Real cflib flies the emulated Crazyflie over emu:// and udp:// (loopback only)."""
from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from links_helpers import free_udp_port, near, wait_for

cflib = pytest.importorskip("cflib")

from pybuzz.links import LinkError, LinkTimeout  # noqa: E402
from pybuzz.links.crazyflie import CrazyflieLink  # noqa: E402


def test_cflib_sync_connect_params_log_and_high_level_over_emu(emu_swarm) -> None:
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    from cflib.crazyflie.syncLogger import SyncLogger
    v = emu_swarm[0]
    with SyncCrazyflie("emu://100", cf=Crazyflie(rw_cache=None)) as scf:
        scf.wait_for_params()
        assert scf.cf.platform.get_protocol_version() == 12
        assert scf.cf.param.get_value("commander.enHighLevel") == "1"
        scf.cf.param.set_value("posCtlPid.xyVelMax", "0.75")
        assert wait_for(lambda: v.params["posCtlPid.xyVelMax"] == 0.75, 1.0)
        scf.cf.high_level_commander.takeoff(0.5, 1.0)
        assert wait_for(lambda: near(v.position, (0, 0, 0.5), 0.08), 2.5)
        conf = LogConfig(name="pos", period_in_ms=20)
        for name in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z"):
            conf.add_variable(name, "float")
        with SyncLogger(scf, conf) as logger:
            _ts, data, _c = next(iter(logger))
        assert abs(data["stateEstimate.z"] - float(v.position[2])) < 0.05
        scf.cf.high_level_commander.land(0.0, 1.0)
        assert wait_for(lambda: v.position[2] < 0.02 and not v.motors_on, 2.5)


@pytest.mark.slow
@pytest.mark.parametrize("transport", ["emu", "udp"])
def test_crazyflie_link_takeoff_stream_land(emu_swarm, transport: str) -> None:
    v = emu_swarm[1]
    server = None
    uri = "emu://101"
    if transport == "udp":
        from pybuzz.links.emulated import UdpCrazyflieServer
        server = UdpCrazyflieServer([v], base_port=free_udp_port()).start()
        uri = server.uri(0)
        assert uri.startswith("udp://127.0.0.1:")
    link = CrazyflieLink(uri, light=(transport == "udp"))
    try:
        link.open(timeout=3.0)
        if not link.light:
            assert wait_for(lambda: near(link.state.position, (0.5, 0, 0), 0.02), 1.0)
        link.takeoff(0.5, duration=1.0)
        assert wait_for(lambda: near(v.position, (0.5, 0, 0.5), 0.08), 2.5)
        link.set_position_setpoint((0.9, 0.3, 0.6))
        assert link.setpoint is not None
        # the link re-sends by itself; the vehicle holds the point beyond the 0.5 s watchdog
        assert wait_for(lambda: near(v.position, (0.9, 0.3, 0.6), 0.05), 3.0)
        time.sleep(0.7)
        assert v.watchdog == "ok" and near(v.position, (0.9, 0.3, 0.6), 0.05)
        if not link.light:
            assert near(link.state.position, (0.9, 0.3, 0.6), 0.08)
        link.land(duration=1.0)       # notify-stop first: high level takes over at once
        assert link.setpoint is None
        assert wait_for(lambda: ("notify_stop", 0) in v.decoded, 1.0)
        assert wait_for(lambda: v.position[2] < 0.02 and not v.motors_on, 2.5)
        assert near(v.position[:2], (0.9, 0.3), 0.05)
    finally:
        link.close()
        if server is not None:
            server.stop()
    assert not link.is_open


def test_without_notify_stop_high_level_is_shadowed(emu_swarm) -> None:
    """Raw cflib: streaming low-level setpoints outranks the high-level commander."""
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    v = emu_swarm[2]
    with SyncCrazyflie("emu://102", cf=Crazyflie(rw_cache=None)) as scf:
        c = scf.cf.commander
        end = time.monotonic() + 1.2
        while time.monotonic() < end:
            c.send_position_setpoint(1.0, 0.0, 0.4, 0.0)
            time.sleep(0.05)
        assert near(v.position, (1.0, 0, 0.4), 0.08)
        scf.cf.high_level_commander.go_to(1.0, 0.0, 0.9, 0.0, 0.5)
        for _ in range(6):
            c.send_position_setpoint(1.0, 0.0, 0.4, 0.0)
            time.sleep(0.05)
        assert abs(v.position[2] - 0.4) < 0.06       # go_to ignored while streaming
        c.send_notify_setpoint_stop()
        scf.cf.high_level_commander.go_to(1.0, 0.0, 0.9, 0.0, 0.5)
        assert wait_for(lambda: abs(v.position[2] - 0.9) < 0.08, 1.5)


def test_watchdog_levels_then_stops(emu_swarm) -> None:
    v = emu_swarm[0]
    link = CrazyflieLink("emu://100", light=True, auto_stream=False)
    link.open(timeout=2.0)
    try:
        link.set_velocity_setpoint((0.0, 0.0, 0.5))
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            link.update()
            time.sleep(0.01)
        assert v.motors_on and v.position[2] > 0.2
        # setpoints stop here; the watchdog runs on the emulator's own clock
        assert wait_for(lambda: v.watchdog == "level", 5.0)
        assert 0.5 < v.time - v.setpoint.timestamp < 2.0      # levelled after 0.5 s
        z_level = float(v.position[2])
        time.sleep(0.5)
        assert v.motors_on and abs(v.position[2] - z_level) < 0.1   # height held, level
        assert wait_for(lambda: v.watchdog == "shutdown", 5.0)
        assert v.time - v.setpoint.timestamp > 2.0             # motors off after 2 s
        assert not v.motors_on
        assert wait_for(lambda: v.position[2] <= 0.0, 1.5)           # it falls
    finally:
        link.close()


def test_vehicle_that_never_answers_times_out_cleanly() -> None:
    from pybuzz.links.emulated import EmulatedCrazyflie
    from pybuzz.links.emulated import driver
    from pybuzz.links.crazyflie import init_cflib
    init_cflib()
    mute = EmulatedCrazyflie(150, responsive=False)
    driver.attach(mute)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))                 # swallows every datagram
    try:
        for uri, light in (("emu://150", True), ("emu://150", False),
                           (f"udp://127.0.0.1:{sock.getsockname()[1]}", True)):
            link = CrazyflieLink(uri, light=light)
            with pytest.raises(LinkTimeout, match=r": no answer within 0.5 s$"):
                link.open(timeout=0.5)
            assert not link.is_open and link.cf is None
        with pytest.raises(LinkError, match=f"link {link.uri} is not open"):
            link.set_position_setpoint((0, 0, 1))
    finally:
        sock.close()
        driver.detach(150)


def test_unknown_emu_index_fails() -> None:
    from pybuzz.links.crazyflie import init_cflib
    init_cflib()
    link = CrazyflieLink("emu://4242")
    with pytest.raises(LinkError, match="connection failed: No driver found or malformed URI"):
        link.open(timeout=1.0)


def test_extpos_feed_and_light_params(emu_swarm) -> None:
    v = emu_swarm[2]
    with CrazyflieLink("emu://102") as link:
        link.send_external_position((1.05, 0.02, 0.0))
        assert wait_for(lambda: v.extpos_count == 1, 1.0)
        assert near(v.extpos, (1.05, 0.02, 0.0), 1e-6)
        assert near(link.state.position, (1.05, 0.02, 0.0), 1e-9)
        link.set_param("kalman.initialX", 1.0)
        link.set_param("ring.effect", 7)
        assert wait_for(lambda: v.params["ring.effect"] == 7, 1.0)
        assert v.params["kalman.initialX"] == 1.0
        with pytest.raises(LinkError, match="parameter 'deck.bcFlow2' has no known type"):
            link.set_param("deck.bcFlow2", 1)


def test_light_link_error_after_connect_marks_disconnected(emu_swarm) -> None:
    """cflib reports a link error of a light connection as connection_failed."""
    with CrazyflieLink("emu://102", light=True, auto_stream=False) as link:
        assert link.state.connected
        link.cf.connection_failed.call("emu://102", "Too many packets lost")
        assert not link.state.connected
