"""GroundStation end to end on emulated Crazyflies (real cflib, emu://, virtual clock)."""
from __future__ import annotations

import logging
import re
import socket
import time

import numpy as np
import pytest

from gs_helpers import STARTS, TRIANGLE, FakeLink, pairwise

pytest.importorskip("cflib")

import pybuzz  # noqa: E402
from pybuzz.groundstation import (GroundStation, IdentityLost, SafetyConfig,  # noqa: E402
                                  VirtualClock)
from pybuzz.links import LinkTimeout  # noqa: E402

pytestmark = [pytest.mark.flight]


class Recorder:
    """status= callback: the emulators' true positions at every flying tick."""

    def __init__(self) -> None:
        self.flying: list = []
        self.speeds: list = []
        self.members: list = []
        self.first_flying_tick = -1
        self.actions: dict = {}

    def __call__(self, gs: GroundStation) -> None:
        if gs.phase == "flying":
            self.flying.append(np.array([v.emulator.position for v in gs.vehicles]))
            self.members.append(list(gs.hub.ids))
            if self.first_flying_tick < 0:
                self.first_flying_tick = gs.ticks
            self.speeds.append(np.array([np.linalg.norm(v.emulator.body.velocity[:2])
                                         for v in gs.vehicles]))
        act = self.actions.get(gs.ticks)
        if act is not None:
            act(gs)


def station(emu_index, script=TRIANGLE, starts=STARTS, **kw) -> GroundStation:
    rec = kw.pop("status", None) or Recorder()
    gs = GroundStation(script, comm_range=2.0, rate_hz=20, status=rec, **kw)
    for k, s in enumerate(starts):
        gs.add_crazyflie(f"emu://{emu_index()}", start=s, robot_id=k)
    return gs


def test_triangle_formation_reached_and_deterministic(emu_index) -> None:
    finals = []
    for _run in range(2):
        gs = station(emu_index)
        gs.run(duration=10)
        assert gs.clock.virtual and gs.clock.now() > 11.0
        rec = gs.status_cb
        last = rec.flying[-1]
        d = pairwise(last)
        assert all(abs(x - 0.5) < 0.03 for x in d), d
        assert np.allclose(last[:, 2], 0.5, atol=0.03)
        for v in gs.vehicles:
            assert v.status == "landed" and v.reason == "landing requested"
            assert not v.emulator.motors_on and v.emulator.position[2] < 0.02
            assert v.emulator.extpos_count > 200          # position fed every tick
            assert v.vm.closed
            kinds = {c[0] if isinstance(c, tuple) else c.kind for c in v.emulator.decoded}
            # only the position feed, streamed setpoints and the on-board landing
            # (+ the zero-thrust setpoint cflib's close_link sends)
            assert kinds <= {"extpos", "position", "notify_stop", "land", "rpyt"}, kinds
            assert v.commands > 150                       # one goto per step
        assert [v.robot_id for v in gs.vehicles] == [0, 1, 2]
        finals.append(np.array([v.emulator.position for v in gs.vehicles]))
    np.testing.assert_array_equal(finals[0], finals[1])


def test_ctrl_c_lands_every_vehicle(emu_index) -> None:
    rec = Recorder()
    fired = []

    def interrupt(gs: GroundStation) -> None:
        fired.append(gs.phase)
        raise KeyboardInterrupt

    rec.actions[60] = interrupt
    gs = station(emu_index, status=rec)
    with pytest.raises(KeyboardInterrupt):
        gs.run(duration=30)
    assert fired == ["flying"]
    assert gs.clock.now() < 10.0
    for v in gs.vehicles:
        assert v.status == "landed"
        assert not v.emulator.motors_on and v.emulator.position[2] < 0.02
    assert gs.phase == "closed" and not any(v.link.is_open for v in gs.vehicles)


def test_dead_link_mid_flight_others_carry_on(emu_index, caplog) -> None:
    rec = Recorder()

    def kill(gs: GroundStation) -> None:
        v = gs.vehicles[2]
        v.emulator.responsive = False                    # the vehicle hears nothing more
        v.link.cf.link._error_cb("Too many packets lost")  # what cflib's radio driver does

    rec.actions[45] = kill                               # ~1.2 s into the behaviour
    gs = station(emu_index, status=rec)
    with caplog.at_level(logging.ERROR, logger="pybuzz.groundstation.station"):
        gs.run(duration=8)
    dead = gs.vehicles[2]
    assert dead.status == "lost" and dead.reason == "link lost"
    assert f"R2 {dead.uri}: link lost; the vehicle is left to its failsafe, the others " \
           "carry on" in caplog.messages
    # its own watchdog stopped it: motors off, on the ground
    assert dead.emulator.watchdog == "shutdown"
    assert not dead.emulator.motors_on and dead.emulator.position[2] < 0.02
    # the two others kept flying the behaviour (a pair at 0.5 m) and landed
    last = rec.flying[-1]
    assert abs(pairwise(last[:2])[0] - 0.5) < 0.03
    assert [v.status for v in gs.vehicles[:2]] == ["landed", "landed"]
    # the dead one left the swarm at once; the others' VMs kept stepping
    assert rec.members[0] == [0, 1, 2] and rec.members[-1] == [0, 1]
    assert [m == [0, 1, 2] for m in rec.members].count(True) == 45 - rec.first_flying_tick + 1


def test_vehicle_that_never_answers_times_out_cleanly(emu_index) -> None:
    from pybuzz.links.emulated import EmulatedCrazyflie, driver
    mute = EmulatedCrazyflie(emu_index(), responsive=False)
    driver.attach(mute)
    try:
        gs = GroundStation(TRIANGLE, connect_timeout=0.5)
        ok = gs.add_crazyflie(f"emu://{emu_index()}", start=(0, 0, 0))
        silent = gs.add_crazyflie(f"emu://{mute.index}", start=(1, 0, 0))
        with pytest.raises(LinkTimeout, match=r"^emu://\d+: no answer within 0.5 s$"):
            gs.run(duration=5)
        assert silent.status == "timeout"
        assert silent.reason == f"emu://{mute.index}: no answer within 0.5 s"
        assert ok.status == "connected" and not ok.link.is_open
        assert not ok.emulator.motors_on
        assert gs.phase == "closed"
    finally:
        driver.detach(mute.index)


def test_skip_policy_flies_without_the_silent_vehicle(emu_index) -> None:
    from pybuzz.links.emulated import EmulatedCrazyflie, driver
    mute = EmulatedCrazyflie(emu_index(), position=(0.3, 0.9, 0), responsive=False)
    driver.attach(mute)
    try:
        rec = Recorder()
        gs = GroundStation(TRIANGLE, connect_timeout=0.5, on_connect_error="skip",
                           clock="virtual", status=rec)
        a = gs.add_crazyflie(f"emu://{emu_index()}", start=(0, 0, 0))
        b = gs.add_crazyflie(f"emu://{emu_index()}", start=(1.2, 0, 0))
        c = gs.add_crazyflie(f"emu://{mute.index}", start=(0.3, 0.9, 0))
        gs.run(duration=6)
        assert c.status == "timeout" and c.vm is None
        assert [a.status, b.status] == ["landed", "landed"]
        last = rec.flying[-1]
        assert abs(pairwise(last[:2])[0] - 0.5) < 0.03
    finally:
        driver.detach(mute.index)


def test_lost_marker_is_reported_and_that_vehicle_lands(emu_index, caplog) -> None:
    rec = Recorder()
    gs = station(emu_index, status=rec)
    name = f"R1 {gs.vehicles[1].uri}"
    gs.sim_mocap.hide(gs.vehicles[1].mocap_index, start=3.0)
    with caplog.at_level(logging.WARNING, logger="pybuzz.groundstation"):
        gs.run(duration=6)
    v = gs.vehicles[1]
    assert v.identity == "lost"
    assert v.status == "landed"
    assert v.reason == "mocap identity lost; landing not confirmed"
    assert f"mocap: {name}: no marker within 0.15 m, coasting" in caplog.messages
    assert (f"mocap: identity of {name} lost (no marker within the gate for 6 frames)"
            in caplog.messages)
    assert f"{name}: landing: mocap identity lost" in caplog.messages
    # it landed on its own estimate; the others flew on as a pair
    assert v.emulator.position[2] < 0.02 and not v.emulator.motors_on
    assert abs(pairwise(rec.flying[-1][[0, 2]])[0] - 0.5) < 0.03
    assert [gs.vehicles[k].status for k in (0, 2)] == ["landed", "landed"]


def test_lost_marker_raise_and_callback_policies(emu_index) -> None:
    gs = station(emu_index, on_identity_lost="raise")
    gs.sim_mocap.hide(gs.vehicles[0].mocap_index, start=2.0)
    with pytest.raises(IdentityLost, match=r"^mocap: identity of R0 emu://\d+ lost \(no marker "
                                           r"within the gate for 6 frames\)$"):
        gs.run(duration=6)
    assert all(v.status == "landed" for v in gs.vehicles)
    assert gs.vehicles[0].reason == "mocap identity lost; landing not confirmed"
    assert [v.reason for v in gs.vehicles[1:]] == ["landing requested"] * 2
    seen = []
    gs = station(emu_index, on_identity_lost=lambda v: seen.append((v.robot_id, v.status)))
    gs.sim_mocap.hide(gs.vehicles[2].mocap_index, start=2.0)
    gs.run(duration=3)
    assert seen == [(2, "flying")]
    assert gs.vehicles[2].reason.startswith("mocap identity lost")


def test_geofence_and_speed_clamp_in_flight(emu_index) -> None:
    script = "function init() {}\nfunction step() { goto_abs(10.0, 0.0, 0.5) }"
    safety = SafetyConfig(fence_min=(-1, -1, 0), fence_max=(1.5, 1, 2), fence_margin=0.1,
                          max_speed=0.4)
    rec = Recorder()
    gs = station(emu_index, script=script, starts=[(0, 0, 0)], safety=safety, status=rec)
    gs.run(duration=8)
    xs = np.array([p[0, 0] for p in rec.flying])
    assert xs.max() < 1.4 + 0.02 and abs(xs[-1] - 1.4) < 0.02
    assert max(s[0] for s in rec.speeds) < 0.4 + 0.05
    assert gs.vehicles[0].status == "landed" and gs.safety.clipped > 100


def test_minimum_separation_in_flight(emu_index) -> None:
    script = "function init() {}\nfunction step() { goto_abs(0.5, 0.0, 0.5) }"
    rec = Recorder()
    gs = station(emu_index, script=script, starts=[(0, 0, 0), (1, 0, 0)], status=rec,
                 safety=SafetyConfig(min_separation=0.3))
    gs.run(duration=6)
    d = [pairwise(p)[0] for p in rec.flying]
    assert min(d) > 0.3 - 0.04
    assert abs(d[-1] - 0.3) < 0.04
    assert gs.safety.separated > 50


def test_script_error_lands_that_vehicle(emu_index, caplog) -> None:
    script = "n = 0\nfunction init() {}\nfunction step() { n = n + 1\nif (n > 10) { goto(1) } }"
    gs = station(emu_index, script=script, starts=[(0, 0, 0)])
    with caplog.at_level(logging.ERROR):
        gs.run(duration=3)
    v = gs.vehicles[0]
    assert v.status == "landed"
    assert v.reason == ("script error: <string>:4:14: wrong number of local variables: "
                        "goto(1): expected 2 or 3 numbers")
    assert not v.ok and isinstance(v.script_error, pybuzz.BuzzArgumentError)
    assert gs.clock.now() < 5.0          # the behaviour stopped early: nobody flying


def test_battery_low_lands_that_vehicle_only() -> None:
    clk = VirtualClock()
    good = FakeLink("fake://0", (0, 0, 0))
    weak = FakeLink("fake://1", (1.2, 0, 0), battery=3.4, drain=0.1)
    for f in (good, weak):
        clk.add(f.step)
    gs = GroundStation(TRIANGLE, clock=clk)
    gs.add_link(good)
    gs.add_link(weak)
    gs.run(duration=6)
    g, w = gs.vehicles
    assert w.status == "landed"
    assert re.fullmatch(r"battery low \(3\.\d\d V < 3\.10 V\)", w.reason), w.reason
    assert weak.battery < 3.1
    assert g.status == "landed" and g.reason == "landing requested"
    assert weak.log == ["takeoff 0.5", "land"] and good.log == ["takeoff 0.5", "land"]


def test_pybuzz_exports_groundstation() -> None:
    assert pybuzz.GroundStation is GroundStation


def test_no_vehicle_and_late_add() -> None:
    from pybuzz.groundstation import GroundStationError
    gs = GroundStation(TRIANGLE)
    with pytest.raises(GroundStationError, match="^no vehicle: add some with"):
        gs.connect()
    with pytest.raises(pybuzz.BuzzCompileError):
        GroundStation("function step() { goto(1, }")
    gs = GroundStation(TRIANGLE)
    with pytest.raises(ValueError, match="needs its start position"):
        gs.add_crazyflie("radio://0/80/2M/E7E7E7E701", light=True)
    _ = socket  # loopback only in this module


def test_script_takes_off_and_lands_by_itself(emu_index) -> None:
    script = """n = 0
function init() {}
function step() {
  n = n + 1
  if (n == 1) { uav_takeoff(0.75) }
  if (n == 60) { log("flying ", flying, " armed ", armed) }
  if (n == 80) { land() }
}"""
    lines = []
    gs = GroundStation(script, log=lambda rid, line: lines.append((rid, line)),
                       status=Recorder())
    v = gs.add_crazyflie(f"emu://{emu_index()}", start=(0, 0, 0))
    gs.connect()
    assert v.status == "connected"
    heights = []
    gs.status_cb = lambda g: heights.append(v.emulator.position[2])
    gs.fly(8)
    assert lines == [(v.robot_id, "flying 1 armed 1")]   # emu://N flies as robot N
    assert heights[75] == pytest.approx(0.75, abs=0.02)   # held at the asked height
    assert max(heights) < 0.9
    assert v.status == "landed" and v.reason == "script"
    assert v.in_hub                         # a script landing keeps the robot in the swarm
    gs.close()
    assert not v.emulator.motors_on


def test_velocity_hooks_are_clamped_setpoints() -> None:
    script = """n = 0
function init() {}
function step() {
  n = n + 1
  if (n <= 20) { set_velocity(5.0, 0, 0) } else { hover() }
}"""
    clk = VirtualClock()
    fake = FakeLink("fake://9", (0, 0, 0))
    clk.add(fake.step)
    gs = GroundStation(script, clock=clk, safety=SafetyConfig(max_speed=1.0))
    v = gs.add_link(fake)
    xs = []
    gs.status_cb = lambda g: xs.append(fake.pos[0]) if g.phase == "flying" else None
    gs.run(duration=3)
    assert xs[19] == pytest.approx(0.95, abs=1e-6)       # 1 m/s, not 5
    assert xs[-1] == pytest.approx(1.0, abs=1e-6)        # then hovering in place
    assert v.status == "landed" and fake.log == ["takeoff 0.5", "land"]
    assert gs.safety.slowed == 20


def test_top_level_error_on_one_robot_keeps_it_on_the_ground(emu_index) -> None:
    script = ("if (id == 1) { x = nil + 1 }\nfunction init() {}\n"
              "function step() { goto_abs(0.0, 0.0, 0.5) }")
    gs = station(emu_index, script=script, starts=[(0, 0, 0), (1, 0, 0)])
    gs.run(duration=2)
    ok, bad = gs.vehicles
    assert ok.status == "landed" and ok.reason == "landing requested"
    assert bad.status == "failed"
    assert bad.reason == ("script error: <string>:1:23: type mismatch: expected integer or "
                          "float, got nil")
    assert bad.emulator.position[2] == 0.0 and not bad.emulator.motors_on
