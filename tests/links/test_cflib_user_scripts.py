"""What cflib users' scripts do, against ``pybuzz emulate crazyflie`` over UDP (issue 20).

Written for PyBuzz against cflib's public API: wait for a deck parameter
before flying, read the decks' 1-wire memories, fly a MotionCommander square,
fly a 4-vehicle ``Swarm`` in parallel.
"""
from __future__ import annotations

import threading
import time
from typing import Dict, List

import pytest

from links_helpers import free_udp_port, near, served, wait_for

pytest.importorskip("cflib")

from cflib.crazyflie import Crazyflie  # noqa: E402
from cflib.crazyflie.log import LogConfig  # noqa: E402
from cflib.crazyflie.mem import MemoryElement  # noqa: E402
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie  # noqa: E402

from pybuzz.links.crazyflie import init_cflib  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.flight]


def _uri(line: str) -> str:
    return line.split(": ", 1)[1]


def _deck_seen(scf: SyncCrazyflie, name: str, timeout: float = 3.0) -> str:
    """The value an update callback on ``deck.NAME`` reports (what tutorials wait for)."""
    got: List[str] = []
    ev = threading.Event()

    def cb(_name: str, value: str) -> None:
        got.append(value)
        ev.set()
    scf.cf.param.add_update_callback(group="deck", name=name, cb=cb)
    if not ev.wait(timeout):           # the values may have arrived before the callback
        scf.wait_for_params()
        return str(scf.cf.param.get_value(f"deck.{name}"))
    return got[0]


@pytest.mark.parametrize("deck_args, fitted", [
    ([], {"bcFlow2": "1", "bcLighthouse4": "0"}),                  # the default: a flow deck
    (["--deck", "none"], {"bcFlow2": "0", "bcLoco": "0"}),
    (["--deck", "lighthouse4,multiranger"], {"bcFlow2": "0", "bcLighthouse4": "1",
                                             "bcMultiranger": "1"}),
    (["--deck", "locodeck"], {"bcLoco": "1", "bcFlow2": "0"}),
])
def test_deck_parameters_and_one_wire_memories(deck_args, fitted: Dict[str, str]) -> None:
    init_cflib()
    port = free_udp_port()
    with served(["crazyflie", "--port", str(port), *deck_args], 1) as lines:
        with SyncCrazyflie(_uri(lines[0]), cf=Crazyflie(rw_cache=None)) as scf:
            first, *rest = fitted.items()
            assert _deck_seen(scf, first[0]) == first[1]
            scf.wait_for_params()
            for name, value in rest:
                assert scf.cf.param.get_value(f"deck.{name}") == value
            ows = scf.cf.mem.get_mems(MemoryElement.TYPE_1W)
            boards = sorted(m.elements.get("Board name") for m in ows)
            assert all(m.valid and m.vid == 0xBC for m in ows)
            expected = {"bcFlow2": "bcFlow2", "bcLighthouse4": "bcLighthouse4",
                        "bcMultiranger": "bcMultiranger", "bcLoco": "bcDWM1000"}
            assert boards == sorted(expected[n] for n, v in fitted.items() if v == "1")
            assert len(scf.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)) == 1


def test_deck_estimator_effects() -> None:
    from pybuzz.links.emulated import EmulatedCrazyflie
    for decks, expect in (((), (1.0, 2.0, 0.5)), (("flow2",), (1.0, 2.0, 0.0)),
                          (("zranger2",), (1.0, 2.0, 0.0)), (("lighthouse4",), (0.0, 0.0, 0.0))):
        v = EmulatedCrazyflie(0, decks=decks)
        for name, value in (("kalman.initialX", 1.0), ("kalman.initialY", 2.0),
                            ("kalman.initialZ", 0.5), ("kalman.resetEstimation", 1)):
            v._write_param(name, value)
        assert near(v._estimate(), expect, 1e-9), decks
    v = EmulatedCrazyflie(0, decks=("flow2",), position=(0, 0, 0.7))
    assert v._log_value(v._log_names.index("range.zrange")) == pytest.approx(700.0)
    bare = EmulatedCrazyflie(0, position=(0, 0, 0.7))
    assert bare._log_value(bare._log_names.index("range.zrange")) == 0.0
    assert bare._log_value(bare._log_names.index("range.front")) == 0.0
    mr = EmulatedCrazyflie(0, decks=("multiranger",))
    assert mr._log_value(mr._log_names.index("range.front")) == 8190.0
    with pytest.raises(ValueError, match="unknown deck 'flow3'"):
        EmulatedCrazyflie(0, decks=("flow3",))


@pytest.mark.slow
def test_motion_commander_square_with_flow_deck() -> None:
    from cflib.positioning.motion_commander import MotionCommander
    init_cflib()
    port = free_udp_port()
    with served(["crazyflie", "--port", str(port), "--deck", "flow2"], 1) as lines:
        with SyncCrazyflie(_uri(lines[0]), cf=Crazyflie(rw_cache=None)) as scf:
            assert _deck_seen(scf, "bcFlow2") == "1"
            est: Dict[str, float] = {}
            conf = LogConfig(name="pos", period_in_ms=20)
            for name in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
                         "range.zrange"):
                conf.add_variable(name, "float" if name != "range.zrange" else "uint16_t")
            conf.data_received_cb.add_callback(lambda _t, d, _c: est.update(d))
            scf.cf.log.add_config(conf)
            conf.start()
            corners = []
            with MotionCommander(scf, default_height=0.4) as mc:
                assert wait_for(lambda: abs(est.get("stateEstimate.z", 0) - 0.4) < 0.05, 3.0)
                snap = dict(est)                    # one log packet: same instant
                assert abs(snap["range.zrange"] - 1000 * snap["stateEstimate.z"]) < 5
                for move in (mc.forward, mc.left, mc.back, mc.right):
                    move(0.5, velocity=0.5)
                    time.sleep(0.8)                 # settle, as the tutorials do
                    corners.append((est["stateEstimate.x"], est["stateEstimate.y"]))
            # leaving the block lands (and then stops the motors)
            assert wait_for(lambda: est["stateEstimate.z"] < 0.03, 2.0), est
            conf.stop()
    for got, want in zip(corners, [(0.5, 0.0), (0.5, 0.5), (0.0, 0.5), (0.0, 0.0)]):
        assert near(got, want, 0.08), corners


@pytest.mark.slow
def test_four_vehicle_swarm_in_parallel() -> None:
    from cflib.crazyflie.swarm import CachedCfFactory, Swarm
    init_cflib()
    port = free_udp_port()
    with served(["crazyflie", "--count", "4", "--port", str(port)], 4) as lines:
        uris = [_uri(line) for line in lines]
        reached: Dict[str, bool] = {}

        def fly(scf: SyncCrazyflie, dx: float) -> None:
            hl = scf.cf.high_level_commander
            hl.takeoff(0.5, 1.0)
            time.sleep(1.2)
            hl.go_to(dx, 0.5, 0.0, 0.0, 1.0, relative=True)
            time.sleep(1.2)
            pos: List[float] = []
            conf = LogConfig(name="p", period_in_ms=50)
            for name in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z"):
                conf.add_variable(name, "float")
            conf.data_received_cb.add_callback(
                lambda _t, d, _c: pos.__setitem__(slice(None), [d["stateEstimate.x"],
                                                                d["stateEstimate.y"],
                                                                d["stateEstimate.z"]]))
            scf.cf.log.add_config(conf)
            conf.start()
            k = uris.index(scf.cf.link_uri)
            reached[scf.cf.link_uri] = wait_for(
                lambda: bool(pos) and near(pos, (0.5 * k + dx, 0.5, 0.5), 0.06), 2.0)
            conf.stop()
            hl.land(0.0, 1.0)
            time.sleep(1.2)
            hl.stop()

        args = {uri: [0.1 * k] for k, uri in enumerate(uris)}
        with Swarm(uris, factory=CachedCfFactory(rw_cache=None)) as swarm:
            swarm.parallel_safe(fly, args_dict=args)
            positions = swarm.get_estimated_positions()
        assert reached == {uri: True for uri in uris}
        for k, uri in enumerate(uris):
            assert abs(positions[uri].z) < 0.05 and abs(positions[uri].x - 0.5 * k - 0.1 * k) < 0.06


def test_cflib_multiranger_helper_sees_nothing() -> None:
    from cflib.utils.multiranger import Multiranger
    from pybuzz.links.emulated import EmulatedCrazyflie, EmulatorRunner, driver
    init_cflib()
    v = EmulatedCrazyflie(160, decks=("flow2", "multiranger"), position=(0, 0, 0))
    driver.attach(v)
    try:
        with EmulatorRunner([v]):
            with SyncCrazyflie("emu://160", cf=Crazyflie(rw_cache=None)) as scf:
                with Multiranger(scf) as mr:
                    assert wait_for(lambda: mr.down is not None, 2.0)
                    assert (mr.front, mr.back, mr.left, mr.right, mr.up) == (None,) * 5
                    assert mr.down == 0.0
    finally:
        driver.detach(160)
