"""The Buzz hooks of docs/hooks.md: argument checks, recording, aliases, pose table."""
from __future__ import annotations

import pytest

import pybuzz
from pybuzz.groundstation.hooks import (ALIASES, HOOKS, Command, HookRecorder, check_args,
                                        publish_state, register_hooks)


def vm_with(src: str) -> tuple:
    vm = pybuzz.BuzzVM(robot_id=1)
    vm.load(src)
    rec = HookRecorder()
    register_hooks(vm, rec)
    return vm, rec


def test_check_args_messages() -> None:
    assert check_args("goto", (2, 3), (1, 2.5)) == (1.0, 2.5)
    with pytest.raises(ValueError, match=r"^goto: expected 2 or 3 numbers, got 1$"):
        check_args("goto", (2, 3), (1,))
    with pytest.raises(ValueError, match=r"^land: expected 0 numbers, got 1$"):
        check_args("land", (0,), (1,))
    with pytest.raises(ValueError, match=r"^takeoff: expected 0 or 1 numbers, got 2$"):
        check_args("takeoff", (0, 1), (1, 2))
    with pytest.raises(ValueError, match=r"^goto: argument 2 is not a number \(string\)$"):
        check_args("goto", (2, 3), (1, "x"))
    with pytest.raises(ValueError, match=r"^goto: argument 1 is not a number \(nil\)$"):
        check_args("goto", (2, 3), (None, 1))


def test_hooks_record_calls_in_order_with_canonical_names() -> None:
    vm, rec = vm_with("""
function step() {
  goto(1, 2)
  uav_moveto(0.5, 0, 0.25)
  uav_goto(1, 2, 3)
  navigation(1, 2, 3, 0.5)
  set_velocity(0.125, 0, 0)
  uav_setvelocity(0, 0.25, 0, 1)
  hover()
  takeoff()
  uav_takeoff(0.75)
  land()
  arm()
  uav_disarm()
}""")
    assert vm.call("step") is None
    assert rec.take() == [
        Command("goto", (1.0, 2.0)), Command("goto", (0.5, 0.0, 0.25)),
        Command("goto_abs", (1.0, 2.0, 3.0)), Command("navigation", (1.0, 2.0, 3.0, 0.5)),
        Command("set_velocity", (0.125, 0.0, 0.0)),
        Command("set_velocity", (0.0, 0.25, 0.0, 1.0)), Command("hover", ()),
        Command("takeoff", ()), Command("takeoff", (0.75,)), Command("land", ()),
        Command("arm", ()), Command("disarm", ()),
    ]
    assert rec.take() == []
    assert len(rec.history) == 12


def test_a_bad_call_is_a_host_error_with_the_hooks_message() -> None:
    vm, rec = vm_with("function f() { uav_moveto(1) }\nfunction g() { goto(1, {}) }")
    with pytest.raises(pybuzz.BuzzHostError,
                       match=r"uav_moveto: expected 2 or 3 numbers, got 1$"):
        vm.call("f")
    vm2, _ = vm_with("function g() { goto(1, {}) }")
    with pytest.raises(pybuzz.BuzzHostError,
                       match=r"goto: argument 2 is not a number \(table\)$"):
        vm2.call("g")
    assert rec.take() == []


def test_script_definitions_win_over_hooks() -> None:
    vm = pybuzz.BuzzVM(robot_id=1)
    vm.load("function goto(x, y) { return x + y }\nfunction f() { return goto(1, 2) }")
    rec = HookRecorder()
    names = register_hooks(vm, rec)
    assert "goto" not in names and "uav_moveto" in names
    assert set(names) == (set(HOOKS) | set(ALIASES)) - {"goto"}
    assert vm.call("f") == 3
    assert rec.take() == []


def test_publish_state_gives_the_pose_table() -> None:
    vm = pybuzz.BuzzVM(robot_id=1)
    vm.load("""function f() {
  return pose.position.x + 10 * pose.position.y + 100 * pose.position.altitude
}
function g() { return pose.velocity.z + pose.orientation.yaw + flying * 1000 + armed * 10000 }
""")
    publish_state(vm, (1.0, 2.0, 3.0), yaw=0.5, velocity=(0, 0, 0.25), flying=True, armed=True)
    assert vm.call("f") == pytest.approx(321.0)
    assert vm.call("g") == pytest.approx(11000.75)
    assert vm.globals["pose"]["orientation"] == {"yaw": 0.5, "pitch": 0.0, "roll": 0.0}
    publish_state(vm, (0, 0, 0))
    assert vm.globals["flying"] == 0 and vm.globals["armed"] == 0
