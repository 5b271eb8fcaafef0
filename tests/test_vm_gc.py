"""Garbage created by the host is collected at the VM's host entry points.

The interpreter collects at its safe points (table/closure creation, calls,
backward jumps); a ``step()`` that reaches none of them used to let the
values the host creates between steps (sensor tables, neighbour poses,
decoded messages) pile up forever.  The VM now also collects, when the
allocation debt says so, at the start of the outermost ``bvm_call*`` /
``bvm_execute`` / ``bvm_process_in``.
"""
from __future__ import annotations

import numpy as np

import pybuzz

STEPS = 20000
FLAT = 200 * 1024   # bytes: a generous bound for a VM whose live data is ~25 KB


def test_host_tables_collected_when_step_has_no_safe_point() -> None:
    vm = pybuzz.BuzzVM(robot_id=1, script="function step() {}")
    for _ in range(STEPS + 1):
        vm.globals["sensor"] = {"x": 1.0, "y": 2.0, "z": [1, 2, 3]}
        vm.step()
    assert vm.memory_used < FLAT
    assert vm.globals["sensor"] == {"x": 1.0, "y": 2.0, "z": {0: 1, 1: 2, 2: 3}}


def test_call_arguments_survive_the_entry_collection() -> None:
    # f reaches no safe point: the only collections are the entry ones, which
    # must keep the (fresh, otherwise unreferenced) argument table alive.
    vm = pybuzz.BuzzVM(robot_id=1, script="function f(t) { return t.x + t.y }")
    for i in range(STEPS):
        vm.globals["junk"] = {"a": [i, i, i], "b": "s"}
        assert vm.call("f", {"x": i, "y": 1}) == i + 1
    assert vm.memory_used < FLAT


def test_hub_neighbour_tables_collected_without_forced_gc() -> None:
    # The hub creates the poses tables and the pose global of every robot
    # each step; a step() without safe points must not make the heap grow
    # (the hub loop does not force collections).
    script = """
    function init() {}
    function step() {}
    function count() { return neighbors.count() }
    """
    hub = pybuzz.CommHub(comm_range=1.5, log=lambda rid, line: None)
    try:
        hub.spawn(range(9), script, seed=1)
        pos = np.array([[x, y, 0.0] for x in range(3) for y in range(3)], dtype=float)
        for _ in range(3000):
            hub.step(pos)
        assert not hub.errors
        for vm in hub.vms:
            assert vm.memory_used < FLAT
        assert hub[4].call("count") == 8   # the centre robot sees all the others
        assert hub[0].call("count") == 3
    finally:
        hub.close()
