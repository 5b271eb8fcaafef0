"""Geometry, channel model, pose injection, hook outputs and stats of the hub."""
from __future__ import annotations

import math

import numpy as np
import pytest

import pybuzz
from pybuzz.hub import ChannelModel, HubStats, neighbor_graph
from pybuzz.hub.geometry import relative_bearing

from hub_helpers import line_positions


# ------------------------------------------------------------- geometry
def test_neighbor_graph_rows_are_sorted_by_robot_id():
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [5.0, 5.0, 0]])
    g = neighbor_graph(pos, 1.5, ids=[30, 10, 20, 40])
    assert g.ptr.tolist() == [0, 2, 4, 6, 6]
    assert g.indices.tolist() == [1, 2, 2, 0, 1, 0]   # ids 10,20 | 20,30 | 10,30
    assert g.rows().tolist() == [0, 0, 1, 1, 2, 2]
    assert g.distance[:2].tolist() == [1.0, 1.0]


def test_range_is_inclusive_and_symmetric():
    pos = line_positions(3, spacing=1.5)
    g = neighbor_graph(pos, 1.5)
    assert g.indices.tolist() == [1, 0, 2, 1]
    assert neighbor_graph(pos, 1.4999).nnz == 0


def test_azimuth_elevation_in_the_observer_frame():
    d, a, e = relative_bearing(np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, -0.0, 0],
                                         [0, -2.0, 0], [1.0, 0, 1.0]]))
    assert d.tolist() == pytest.approx([1, 1, 1, 2, math.sqrt(2)])
    assert a.tolist() == pytest.approx([0, math.pi / 2, math.pi, -math.pi / 2, 0])
    assert a[2] == math.pi        # (-pi, pi]: never -pi
    assert e.tolist() == pytest.approx([0, 0, 0, 0, math.pi / 4])


def test_heading_rotates_the_frame():
    pos = np.array([[0.0, 0, 0], [0.0, 1.0, 0]])
    g = neighbor_graph(pos, 2.0, headings=[math.pi / 2, 0.0])
    # robot 0 faces +y: robot 1 straight ahead; robot 1 faces +x: robot 0 on its right
    assert g.azimuth.tolist() == pytest.approx([0.0, -math.pi / 2])


def test_unit_centimetres_in_neighbors_poses():
    script = """
function init() {}
function step() { d = neighbors.get(1).distance  az = neighbors.get(1).azimuth }
"""
    for unit, want in (("m", 1.25), ("cm", 125.0)):
        hub = pybuzz.CommHub(comm_range=2.0, unit=unit)
        (vm, _) = hub.spawn([0, 1], script)
        hub.step(np.array([[0.0, 0, 0], [0.0, -1.25, 0]]))
        assert vm.globals["d"] == pytest.approx(want)
        assert vm.globals["az"] == pytest.approx(-math.pi / 2)
        hub.close()


def test_bad_positions_are_rejected():
    with pytest.raises(ValueError, match="must be finite"):
        neighbor_graph(np.array([[0.0, -np.inf, 0]]), 1.0)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        neighbor_graph(np.zeros((3, 4)), 1.0)


# -------------------------------------------------------------- channel
def test_noise_is_seeded_and_reproducible():
    pos = np.random.default_rng(0).uniform(0, 3, (20, 3))
    g = neighbor_graph(pos, 1.5)
    a = ChannelModel(range_noise=0.05, bearing_noise=0.1, seed=5).perturb(
        g.distance, g.azimuth, g.elevation)
    b = ChannelModel(range_noise=0.05, bearing_noise=0.1, seed=5).perturb(
        g.distance, g.azimuth, g.elevation)
    c = ChannelModel(range_noise=0.05, bearing_noise=0.1, seed=6).perturb(
        g.distance, g.azimuth, g.elevation)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[0], c[0])
    assert np.all(a[0] >= 0)
    assert np.all((a[1] > -math.pi) & (a[1] <= math.pi))
    assert np.all(np.abs(a[2]) <= math.pi / 2)
    assert 0.02 < np.std(a[0] - g.distance) < 0.08
    z = ChannelModel().perturb(g.distance, g.azimuth, g.elevation)
    assert np.array_equal(z[0], g.distance) and np.array_equal(z[1], g.azimuth)


def test_channel_validation():
    with pytest.raises(ValueError, match="loss must be in"):
        ChannelModel(loss=1.5)
    with pytest.raises(ValueError, match="latency must be an integer"):
        ChannelModel(latency=-1)
    with pytest.raises(ValueError, match="budget must be"):
        ChannelModel(budget=3)


def test_noisy_hub_runs_are_reproducible():
    script = "function init() {}\nfunction step() { s = neighbors.reduce(function(r, d, a) { return a + d.distance }, 0.0) }"
    pos = np.random.default_rng(1).uniform(0, 3, (10, 3))
    out = []
    for seed in (9, 9):
        hub = pybuzz.CommHub(comm_range=1.5, channel=ChannelModel(range_noise=0.1, seed=seed))
        vms = hub.spawn(range(10), script)
        hub.step(pos)
        hub.step(pos)
        out.append([vm.globals["s"] for vm in vms])
        hub.close()
    assert out[0] == out[1]


# ------------------------------------------------------ pose and hooks
def test_pose_global_is_rebuilt_each_step(lines):
    script = """
old = nil
function init() {}
function step() {
  log(pose.position.x, " ", pose.position.y, " ", pose.position.z, " ", pose.orientation.yaw,
      " ", pose.orientation.pitch, " ", pose.orientation.roll, " ", old == pose)
  old = pose
}
"""
    hub = pybuzz.CommHub(comm_range=1.0, log=lines)
    hub.spawn([4], script)
    hub.step(np.array([[1.5, -2.0, 0.25]]), headings=[0.5])
    hub.step(np.array([[2.5, 0.0, 0.0]]), headings=np.array([[1.0, 0.25, -0.5]]))
    assert lines.lines == ["[R4] 1.500000 -2.000000 0.250000 0.500000 0.000000 0.000000 0",
                           "[R4] 2.500000 0.000000 0.000000 1.000000 0.250000 -0.500000 0"]


def test_pose_can_be_turned_off():
    hub = pybuzz.CommHub(comm_range=1.0, pose=False)
    (vm,) = hub.spawn([1], "function init() {}\nfunction step() { p = pose }")
    hub.step(np.zeros((1, 3)))
    assert "p" not in vm.globals


def test_pose_is_built_only_for_scripts_that_name_it():
    hub = pybuzz.CommHub(comm_range=1.0)
    without, = hub.spawn([1], "function init() {}\nfunction step() {}")
    with_pose, = hub.spawn([2], "function init() {}\nfunction step() {}\n"
                                "function never() { return pose }")
    hub.step(np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]))
    assert "pose" not in without.globals
    assert with_pose.globals["pose"]["position"] == {"x": 4.0, "y": 5.0, "z": 6.0,
                                                     "altitude": 6.0}
    hub.close()


@pytest.mark.parametrize("script, message", [
    ("function init() {}", "type mismatch: cannot find function 'step()'"),
    ("function init() {}\nstep = 3",
     "type mismatch: function 'step()': expected closure, got integer"),
    ("function init() { step = {} }\nfunction step() {}",
     "type mismatch: function 'step()': expected closure, got table"),
])
def test_step_lookup_errors_are_those_of_call_name(script, message):
    hub = pybuzz.CommHub(comm_range=1.0, log=lambda rid, line: None)
    hub.spawn([1, 2], script)
    hub.step(np.zeros((2, 3)))
    assert [(e.step, e.robot_id, e.stage, str(e.error)) for e in hub.errors] == [
        (1, 1, "step", message), (1, 2, "step", message)]
    assert isinstance(hub.errors[0].error, pybuzz.BuzzTypeError)
    assert hub.errors[0].error.line is None
    assert hub.failed == [1, 2]
    with pytest.raises(pybuzz.BuzzTypeError) as info:     # the same as a direct call
        hub[1].call("step")
    assert str(info.value) == message


def test_step_is_looked_up_every_step(lines):
    script = """
function init() {}
function other() { log("other ", id) }
function step() { log("step ", id)  if (id == 1) step = other }
"""
    hub = pybuzz.CommHub(comm_range=1.0, log=lines)
    hub.spawn([1, 2], script)
    for _ in range(2):
        hub.step(np.zeros((2, 3)))
    assert lines.lines == ["[R1] step 1", "[R2] step 2", "[R1] other 1", "[R2] step 2"]
    assert hub.errors == []


def test_hook_calls_are_readable_after_the_step():
    script = """
t = 0
function init() {}
function step() {
  t = t + 1
  if (id == 1) goto(1.5, t)
  if (id == 2) { velocity(0.5, -1, 2)  goto({.x = 1, .y = "a"}) }
}
"""
    hub = pybuzz.CommHub(comm_range=1.0)
    hub.spawn([1, 2, 3], script)
    hub.step(line_positions(3))
    # the robot I/O contract: calls are recorded under the hook's name
    # (velocity is an alias of set_velocity); goto with one table argument
    # is an error at the call
    assert hub.outputs == {1: [("goto", (1.5, 1))], 2: [("set_velocity", (0.5, -1, 2))],
                           3: []}
    assert [(e.robot_id, str(e.error)) for e in hub.errors] == [
        (2, '<string>:7:39: wrong number of local variables: goto(table): '
            'expected 2 or 3 numbers')]
    assert hub.commands(1) == [pybuzz.Command("goto", (1.5, 1.0))]
    hub.step(line_positions(3))
    assert hub.outputs[1] == [("goto", (1.5, 2))]
    np.testing.assert_array_equal(hub.last_call("goto", 2),
                                  [[1.5, 2.0], [np.nan, np.nan], [np.nan, np.nan]])
    hub2 = pybuzz.CommHub(comm_range=1.0)
    hub2.spawn([1], "function init() {}\nfunction step() { velocity(0.5, -1, 2) }")
    hub2.step(np.zeros((1, 3)))
    np.testing.assert_array_equal(hub2.last_call("velocity", 3)[0], [0.5, -1, 2])
    np.testing.assert_array_equal(hub2.last_call("set_velocity", 3)[0], [0.5, -1, 2])


@pytest.mark.parametrize("call, message", [
    ("goto(1)", "wrong number of local variables: goto(1): expected 2 or 3 numbers"),
    ("goto(1, 2, 3, 4)", "wrong number of local variables: goto(1, 2, 3, 4): "
                         "expected 2 or 3 numbers"),
    ('takeoff("up")', 'type mismatch: takeoff("up"): argument 1 is a string, '
                      'expected a number'),
    ("land(nil)", "wrong number of local variables: land(nil): expected 0 numbers"),
    ("goto(1, 1.0 / 0.0)", "type mismatch: goto(1, inf): argument 2 is a non-finite number, "
                           "expected a number"),
    ("uav_moveto(nil, 2)", "type mismatch: uav_moveto(nil, 2): argument 1 is nil, "
                           "expected a number"),
])
def test_contract_hooks_check_their_arguments_at_the_call(call, message):
    hub = pybuzz.CommHub(comm_range=1.0)
    hub.spawn([3], "function init() {}\nfunction step() {\n  " + call + "\n}")
    hub.step(np.zeros((1, 3)))
    (err,) = hub.errors
    assert (err.robot_id, err.stage, err.error.message, err.error.line) == (3, "step", message, 3)
    assert hub.outputs == {3: []}


def test_hook_call_records_keep_order_types_and_snapshots():
    """Numeric calls (kept as C records) and calls with other arguments
    (snapshotted at once) come back in call order, with Buzz's types."""
    script = """
t = {.v = 1}
function init() {}
function step() {
  goto(1, 0.1, nil)
  goto("far", 2)
  t.v = t.v + 1
  set_led(t)
  t.v = 99
  set_led(1, 2, 3, 4, 5, 6, 7)
  goto(-7, nil)
}
"""
    hub = pybuzz.CommHub(comm_range=1.0, contract=False, hooks=("goto", "set_led"))
    hub.spawn([4], script)
    hub.step(np.zeros((1, 3)))
    calls = hub.outputs[4]
    assert calls == [("goto", (1, 0.10000000149011612, None)), ("goto", ("far", 2)),
                     ("set_led", ({"v": 2},)), ("set_led", (1, 2, 3, 4, 5, 6, 7)),
                     ("goto", (-7, None))]
    assert [type(a) for a in calls[0][1]] == [int, float, type(None)]
    np.testing.assert_array_equal(hub.last_call("goto", 3), [[-7.0, np.nan, np.nan]])
    np.testing.assert_array_equal(hub.last_call("set_led", 2), [[1.0, 2.0]])
    np.testing.assert_array_equal(hub.last_call("nothing", 1), [[np.nan]])
    hub.step(np.zeros((1, 3)))          # a new step replaces the calls
    assert hub.outputs[4][2] == ("set_led", ({"v": 100},))
    assert len(hub.outputs[4]) == 5


def test_script_defined_hook_names_are_left_alone(lines):
    script = """
function goto(x, y) { log("my goto ", x, y) }
function init() {}
function step() { goto(1, 2) }
"""
    hub = pybuzz.CommHub(comm_range=1.0, log=lines)
    hub.spawn([1], script)
    hub.step(np.zeros((1, 3)))
    assert lines.lines == ["[R1] my goto 12"]
    assert hub.outputs == {1: []}


def test_custom_hooks():
    hub = pybuzz.CommHub(comm_range=1.0, contract=False, hooks=("set_led",))
    (vm,) = hub.spawn([1], "function init() {}\nfunction step() { set_led(255, 0, 0) }")
    hub.step(np.zeros((1, 3)))
    assert hub.outputs == {1: [("set_led", (255, 0, 0))]}
    assert "goto" not in vm.globals
    assert "goto" in pybuzz.CommHub(comm_range=1.0).spawn([1], "function init() {}")[0].globals


# ---------------------------------------------------------------- stats
def test_stats_accumulate():
    a = HubStats(step=1, robots=3, active=3, sent=2, delivered=4, hub_time=0.5)
    b = HubStats(step=2, robots=2, active=1, sent=1, dropped=3, hub_time=0.25)
    a.accumulate(b)
    assert (a.step, a.robots, a.active, a.sent, a.delivered, a.dropped, a.hub_time) == \
        (2, 2, 1, 3, 4, 3, 0.75)
    assert a.as_dict()["sent"] == 3


def test_stats_of_a_step():
    script = """
function init() {}
function step() { neighbors.broadcast("x", 1) }
"""
    hub = pybuzz.CommHub(comm_range=1.5)
    hub.spawn(range(4), script)
    s1 = hub.step(line_positions(4))
    s2 = hub.step(line_positions(4))
    assert (s1.step, s1.robots, s1.active, s1.links, s1.sent, s1.delivered) == (1, 4, 4, 6, 4, 0)
    assert (s2.sent, s2.delivered, s2.bytes_sent, s2.bytes_delivered) == (4, 6, 40, 60)
    assert hub.totals.sent == 8 and hub.step_count == 2
    assert s2.hub_time > 0 and s2.vm_time > 0


def test_spawn_shares_one_module():
    hub = pybuzz.CommHub()
    vms = hub.spawn(3, "function init() {}\nfunction step() {}")
    assert hub.ids == [0, 1, 2]
    assert len({id(vm.bytecode) for vm in vms}) == 1
    hub.close()
    assert all(vm.closed for vm in vms) and len(hub) == 0


def test_hooks_of_a_removed_robot_stay_callable():
    hub = pybuzz.CommHub(comm_range=1.0)
    (vm,) = hub.spawn([1], "function init() {}\nfunction step() { goto(1, 2) }")
    hub.step(np.zeros((1, 3)))
    assert hub.outputs == {1: [("goto", (1, 2))]}
    hub.remove(1)
    del hub
    import gc
    gc.collect()
    vm.step()          # the recording native outlives the hub: records nothing
    vm.step()
    vm.close()


def test_latency_change_mid_run_delivers_both_batches():
    script = """
t = 0
got = {}
function init() { neighbors.listen("t", function(topic, value, sender) { got[value] = t + 1 }) }
function step() { t = t + 1  neighbors.broadcast("t", t) }
"""
    hub = pybuzz.CommHub(comm_range=2.0, channel=ChannelModel(latency=3))
    vms = hub.spawn([1, 2], script)
    pos = line_positions(2)
    hub.step(pos)                  # sent at 1, due at 5
    hub.step(pos)                  # sent at 2, due at 6
    hub.channel.latency = 0
    hub.step(pos)                  # sent at 3, due at 4
    hub.step(pos)                  # sent at 4, due at 5 (with the one of step 1)
    hub.step(pos)
    hub.step(pos)
    assert dict(vms[0].globals["got"]) == {3: 4, 1: 5, 4: 5, 5: 6, 2: 6}
    assert hub.totals.delivered == 2 * 5


def test_a_message_that_cannot_be_queued_fails_only_its_robot():
    # the push happens before run_step: its error must survive into hub.errors
    from pybuzz.errors import BuzzMemoryError

    hub = pybuzz.CommHub(comm_range=1.0)
    script = "function init() {}\nfunction step() { n = 1 }"
    small = pybuzz.BuzzVM(robot_id=1, memory_limit=200_000)
    small.load(script)
    hub.add(small)
    (other,) = hub.spawn([2], script)
    hub.inject(1, 7, b"\x01" * 400_000)
    stats = hub.step(np.array([[0.0, 0, 0], [5.0, 0, 0]]))
    assert [(e.robot_id, e.stage, type(e.error)) for e in hub.errors] == \
        [(1, "messages", BuzzMemoryError)]
    assert stats.errors == 1 and stats.active == 1
    assert other.globals["n"] == 1 and "n" not in small.globals
    hub.step(np.array([[0.0, 0, 0], [5.0, 0, 0]]))
    assert len(hub.errors) == 1          # reported once
    hub.close()
