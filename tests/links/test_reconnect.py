"""Every connection to a served emulator behaves like the first (issue 20, item 4)."""
from __future__ import annotations

import pytest

from links_helpers import free_udp_port, served, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.flight]

pytest.importorskip("cflib")


@pytest.mark.slow
def test_takeoff_after_reconnect_to_served_crazyflie() -> None:
    """Connect, take off, land, disconnect -- three times against one server.

    cflib's ``close_link`` ends with a zero-thrust setpoint at low-level
    priority; the emulator must let that priority lapse (as the firmware's
    commander watchdog does) or the next connection's take-off is ignored.
    """
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    from pybuzz.links.crazyflie import init_cflib
    init_cflib()
    port = free_udp_port()
    with served(["crazyflie", "--port", str(port)], 1) as lines:
        uri = lines[0].split(": ", 1)[1]
        for _round in range(3):
            with SyncCrazyflie(uri, cf=Crazyflie(rw_cache=None)) as scf:
                z: list = []
                conf = LogConfig(name="z", period_in_ms=50)
                conf.add_variable("stateEstimate.z", "float")
                conf.data_received_cb.add_callback(lambda _t, d, _c: z.append(d["stateEstimate.z"]))
                scf.cf.log.add_config(conf)
                conf.start()
                hl = scf.cf.high_level_commander
                hl.takeoff(0.5, 1.0)
                assert wait_for(lambda: bool(z) and abs(z[-1] - 0.5) < 0.05, 3.0), z[-3:]
                hl.land(0.0, 1.0)
                assert wait_for(lambda: bool(z) and z[-1] < 0.02, 3.0), z[-3:]
                conf.stop()


@pytest.mark.slow
def test_crazyflie_link_reconnects_and_flies_again() -> None:
    from pybuzz.links.crazyflie import CrazyflieLink
    port = free_udp_port()
    with served(["crazyflie", "--port", str(port)], 1) as lines:
        uri = lines[0].split(": ", 1)[1]
        for _round in range(2):
            with CrazyflieLink(uri, light=False) as link:
                link.takeoff(0.4, duration=1.0)
                assert wait_for(lambda: abs(link.state.position[2] - 0.4) < 0.05, 3.0)
                link.land(duration=1.0)
                assert wait_for(lambda: link.state.position[2] < 0.02, 3.0)
