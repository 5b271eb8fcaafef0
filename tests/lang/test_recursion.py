"""Deep recursion (docs/compatibility.md C-DEPTH).

Upstream has no depth limit and completes a 50,000-deep recursion; PyBuzz
keeps a limit, but a high, configurable one: script frames live on the VM's
heap-allocated value stack (counted against the memory cap), and exceeding
the limit is an ordinary runtime error the VM recovers from.
"""
from __future__ import annotations

import pytest

import pybuzz

DEPTH = """
function depth(n) { if(n == 0) return 0 return 1 + depth(n - 1) }
"""


def _vm(**kw) -> pybuzz.BuzzVM:
    vm = pybuzz.BuzzVM(robot_id=1, log=lambda line: None, **kw)
    vm.load(DEPTH)
    return vm


def test_default_allows_100000_frames() -> None:
    vm = _vm()
    assert vm.max_depth >= 100_000
    assert vm.call("depth", 100_000) == 100_000
    vm.close()


def test_limit_is_configurable_and_catchable() -> None:
    vm = _vm(max_depth=500)
    assert vm.call("depth", 400) == 400
    with pytest.raises(pybuzz.BuzzRuntimeError) as info:
        vm.call("depth", 600)
    assert info.value.message == "stack error: call depth exceeded"
    # the VM stays usable, and the limit can be raised afterwards
    assert vm.call("depth", 10) == 10
    vm.max_depth = 1000
    assert vm.call("depth", 600) == 600
    vm.close()


def test_deep_stack_counts_against_the_memory_cap() -> None:
    vm = _vm()
    base = vm.memory_used
    vm.memory_limit = base + 256 * 1024
    with pytest.raises(pybuzz.BuzzRuntimeError) as info:
        vm.call("depth", 100_000)
    assert info.value.message.startswith("out of memory")
    vm.memory_limit = None
    assert vm.call("depth", 100_000) == 100_000
    vm.close()


def test_recursion_limit_through_native_callbacks_is_catchable() -> None:
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append)
    vm.load("""
function r(t, n) { foreach(t, function(k, v) { r(t, n + 1) }) }
function f(n) {
  if(n == 0) return 0
  var box = {.s = 0}
  foreach({.1 = n}, function(k, v) { box.s = f(v - 1) + 1 })
  return box.s
}
""")
    assert vm.call("f", 200) == 200
    with pytest.raises(pybuzz.BuzzRuntimeError) as info:
        vm.call("r", {1: 1}, 0)
    assert info.value.message.startswith("stack error: call depth exceeded")
    assert vm.call("f", 3) == 3
    vm.close()


def test_deep_stack_is_given_back_after_the_call() -> None:
    vm = _vm()
    vm.call("depth", 10)
    base = vm.memory_used
    assert vm.call("depth", 100_000) == 100_000
    assert vm.memory_used < base + 64 * 1024
    vm.close()
