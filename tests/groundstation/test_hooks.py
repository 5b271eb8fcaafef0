"""The robot I/O contract of docs/hooks.md (pybuzz.robot), as every host records it."""
from __future__ import annotations

import numpy as np
import pytest

import pybuzz
from pybuzz.robot import HOOK_NAMES, HOOKS, Command, commands, hook_spec


def hub_with(step_body: str, n: int = 1) -> pybuzz.CommHub:
    hub = pybuzz.CommHub(comm_range=1.0)
    hub.spawn(range(n), "function init() {}\nfunction step() {\n" + step_body + "\n}")
    return hub


def test_the_table_names_every_hook_and_alias_once() -> None:
    called = [c for c, _, _ in HOOK_NAMES]
    assert len(called) == len(set(called))
    assert called[:4] == ["takeoff", "uav_takeoff", "land", "uav_land"]
    assert hook_spec("velocity").name == "set_velocity"
    assert hook_spec("uav_moveto") is hook_spec("goto")
    assert {h.name for h in HOOKS} == {"takeoff", "land", "goto", "goto_abs", "navigation",
                                       "set_velocity", "hover", "arm", "disarm"}
    with pytest.raises(KeyError):
        hook_spec("set_led")


def test_hooks_record_calls_in_order_with_canonical_names() -> None:
    hub = hub_with("""
  goto(1, 2)
  uav_moveto(0.5, 0, 0.25)
  uav_goto(1, 2, 3)
  navigation(1, 2, 3, 0.5)
  set_velocity(0.125, 0, 0)
  uav_setvelocity(0, 0.25, 0, 1)
  velocity(0.5, -0.5)
  hover()
  takeoff()
  uav_takeoff(0.75)
  land()
  arm()
  uav_disarm()""")
    hub.step(np.zeros((1, 3)))
    assert hub.errors == []
    assert hub.commands(0) == [
        Command("goto", (1.0, 2.0)), Command("goto", (0.5, 0.0, 0.25)),
        Command("goto_abs", (1.0, 2.0, 3.0)), Command("navigation", (1.0, 2.0, 3.0, 0.5)),
        Command("set_velocity", (0.125, 0.0, 0.0)),
        Command("set_velocity", (0.0, 0.25, 0.0, 1.0)), Command("set_velocity", (0.5, -0.5)),
        Command("hover", ()), Command("takeoff", ()), Command("takeoff", (0.75,)),
        Command("land", ()), Command("arm", ()), Command("disarm", ()),
    ]
    assert commands([("goto", (1, 2)), ("set_led", (1,))]) == [Command("goto", (1.0, 2.0))]


def test_a_bad_call_stops_the_script_at_the_call_with_the_hooks_message() -> None:
    hub = hub_with("  if (id == 0) uav_moveto(1)\n  if (id == 1) goto(1, {})", n=2)
    hub.step(np.zeros((2, 3)))
    assert [(e.robot_id, e.error.line, e.error.message) for e in hub.errors] == [
        (0, 3, "wrong number of local variables: uav_moveto(1): expected 2 or 3 numbers"),
        (1, 4, "type mismatch: goto(1, table): argument 2 is a table, expected a number"),
    ]
    assert isinstance(hub.errors[0].error, pybuzz.BuzzArgumentError)
    assert isinstance(hub.errors[1].error, pybuzz.BuzzTypeError)
    assert hub.commands(0) == [] and hub.commands(1) == []


def test_script_definitions_win_over_hooks() -> None:
    hub = pybuzz.CommHub(comm_range=1.0)
    (vm,) = hub.spawn([1], "function goto(x, y) { return x + y }\nfunction init() {}\n"
                           "function step() { r = goto(1, 2)  uav_moveto(3, 4) }")
    hub.step(np.zeros((1, 3)))
    assert vm.globals["r"] == 3
    assert hub.commands(1) == [Command("goto", (3.0, 4.0))]


def test_the_sensor_globals_follow_the_schema() -> None:
    hub = pybuzz.CommHub(comm_range=1.0)
    (vm,) = hub.spawn([1], """function init() {}
function step() {
  a = pose.position.x + 10 * pose.position.y + 100 * pose.position.altitude
  b = pose.velocity.z + pose.orientation.yaw + flying * 1000 + armed * 10000
}""")
    hub.step(np.array([[1.0, 2.0, 3.0]]), [0.5], velocities=[[0, 0, 0.25]], status=[[1, 1]])
    assert vm.globals["a"] == pytest.approx(321.0)
    assert vm.globals["b"] == pytest.approx(11000.75)
    assert vm.globals["pose"]["orientation"] == {"yaw": 0.5, "pitch": 0.0, "roll": 0.0}
    hub.step(np.zeros((1, 3)), velocities=np.zeros((1, 3)), status=np.zeros((1, 2)))
    assert vm.globals["flying"] == 0 and vm.globals["armed"] == 0


def test_an_unknown_position_is_a_nil_pose_and_no_neighbour() -> None:
    hub = pybuzz.CommHub(comm_range=2.0)
    vms = hub.spawn(range(3), """function init() {}
function step() { known = (pose != nil)  n = neighbors.count() }""")
    # robot 1 lost its position: it must not look like a robot at the origin
    hub.step(np.array([[0.0, 0, 0], [np.nan, np.nan, np.nan], [0.5, 0, 0]]))
    assert [vm.globals["known"] for vm in vms] == [1, 0, 1]
    assert [vm.globals["n"] for vm in vms] == [1, 0, 1]
