"""GroundStation over MAVLink: real pymavlink links to emulated copters on loopback UDP."""
from __future__ import annotations

import time

import numpy as np
import pytest

from gs_helpers import STARTS, TRIANGLE, pairwise

pytest.importorskip("pymavlink")

from pybuzz.groundstation import GroundStation  # noqa: E402
from pybuzz.links import LinkTimeout  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.flight]


@pytest.fixture
def copters():
    from pybuzz.links.emulated import EmulatedCopter
    made = []
    for k, (x, y, z) in enumerate(STARTS):
        c = EmulatedCopter(system_id=k + 1)
        c.position = np.array([y, x, -z], dtype=float)      # NED on board
        made.append(c.start())
    yield made
    for c in made:
        c.stop()


def test_triangle_formation_over_mavlink(copters) -> None:
    flying = []

    def status(gs: GroundStation) -> None:
        if gs.phase == "flying":
            flying.append(np.array([c.position_enu() for c in copters]))

    gs = GroundStation(TRIANGLE, comm_range=2.0, rate_hz=20, status=status)
    for c in copters:
        gs.add_mavlink(c.uri)
    assert all(c.uri.startswith("udpout:127.0.0.1:") for c in copters)
    gs.run(duration=5)
    assert not gs.clock.virtual
    d = pairwise(flying[-1])
    assert all(abs(x - 0.5) < 0.04 for x in d), d
    assert np.allclose(flying[-1][:, 2], 0.5, atol=0.05)
    for v, c in zip(gs.vehicles, copters):
        assert v.status == "landed"
        assert not c.armed and c.mode == "LAND" and c.position[2] > -0.02
        # what crossed: take-off / land commands and the streamed position targets
        assert c.received.get("SET_POSITION_TARGET_LOCAL_NED", 0) > 50
        assert c.received.get("VISION_POSITION_ESTIMATE", 0) == 0   # telemetry-localised


def test_silent_mavlink_vehicle_times_out(copters) -> None:
    import socket
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))                 # answers nothing
    try:
        gs = GroundStation(TRIANGLE, connect_timeout=0.5, on_connect_error="skip")
        ok = gs.add_mavlink(copters[0].uri)
        gs.add_mavlink(copters[1].uri)
        silent = gs.add_mavlink(f"udpout:127.0.0.1:{sink.getsockname()[1]}")
        gs.connect()
        assert silent.status == "timeout"
        assert silent.reason.endswith(": no heartbeat within 0.5 s")
        assert ok.status == "connected" and ok.vm is not None
        gs.close()
        gs2 = GroundStation(TRIANGLE, connect_timeout=0.5)
        gs2.add_mavlink(f"udpout:127.0.0.1:{sink.getsockname()[1]}")
        with pytest.raises(LinkTimeout, match=r"no heartbeat within 0.5 s$"):
            gs2.connect()
    finally:
        sink.close()


def test_mavlink_vehicle_dying_mid_flight(copters) -> None:
    pair = []
    killed = []

    def status(gs: GroundStation) -> None:
        if gs.phase == "flying":
            pair.append(np.array([copters[0].position_enu(), copters[1].position_enu()]))
            if len(pair) == 20:
                copters[2].stop()                     # the vehicle goes silent
                killed.append(time.monotonic())

    gs = GroundStation(TRIANGLE, status=status)
    for c in copters:
        gs.add_mavlink(c.uri)
    gs.run(duration=4)
    dead = gs.vehicles[2]
    assert killed
    assert dead.status == "lost"
    # no telemetry for > link_timeout -> land; the land command is not acknowledged
    assert dead.reason.startswith("land failed: ") and "no COMMAND_ACK" in dead.reason
    assert [v.status for v in gs.vehicles[:2]] == ["landed", "landed"]
    assert abs(pairwise(pair[-1])[0] - 0.5) < 0.04     # the two others formed a pair
    assert not copters[0].armed and not copters[1].armed
