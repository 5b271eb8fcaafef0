"""The Python API of the VM: pybuzz.BuzzVM, BuzzTable, BuzzClosure, errors."""
from __future__ import annotations

import collections.abc
import gc
import os
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

import pybuzz
from pybuzz import _bvm
from pybuzz.compiler import compile_file, compile_source
from pybuzz.compiler import opcodes


def f32(x: float) -> float:
    """``x`` rounded to float32, as the VM stores floats."""
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


# ------------------------------------------------------------ the issue
FLOCK = """\
counter = 0
targets = {}
function init() {
  counter = 0
}
function step() {
  counter = counter + 1
  goto(counter, counter * 0.5)
}
"""


def test_issue_example(tmp_path: Path) -> None:
    script = tmp_path / "flock.bzz"
    script.write_text(FLOCK)
    calls: list[tuple[object, object]] = []
    vm = pybuzz.BuzzVM(robot_id=3)
    vm.register("goto", lambda x, y: calls.append((x, y)))
    vm.load(str(script))
    vm.call("init")
    for _ in range(100):
        vm.step()
    assert vm.globals["counter"] == 100
    assert len(calls) == 100
    assert calls[0] == (1, 0.5) and calls[-1] == (100, 50.0)
    assert type(calls[0][0]) is int and type(calls[0][1]) is float
    assert vm.robot_id == 3
    assert vm.state == "ready"
    vm.close()


def test_script_argument_and_top_level() -> None:
    vm = pybuzz.BuzzVM(script="x = 6 * 7\ny = id")
    assert vm.globals["x"] == 42
    assert vm.globals["y"] == 1
    assert vm.state == "done"
    assert vm.robot_id == 1


def test_robot_id_is_the_id_global(make_vm) -> None:
    vm = make_vm("me = id", robot_id=65535)
    assert vm.globals["me"] == 65535
    with pytest.raises(ValueError, match="robot_id must be in 0..65535, got 65536"):
        pybuzz.BuzzVM(robot_id=65536)


# ---------------------------------------------------------- conversions
IDENT = "function ident(x) { return x }\nfunction typ(x) { return type(x) }\n"


@pytest.mark.parametrize("value, expected", [
    (0, 0), (-7, -7), (2**31 - 1, 2**31 - 1), (2**31, -2**31), (2**32 + 5, 5),
    (-2**31 - 1, 2**31 - 1), (2**100 + 7, 7), (-(2**64) - 3, -3), (True, 1), (False, 0),
])
def test_int_wraps_to_32_bits(make_vm, value: int, expected: int) -> None:
    vm = make_vm(IDENT)
    got = vm.call("ident", value)
    assert got == expected and type(got) is int
    vm.globals["g"] = value
    assert vm.globals["g"] == expected


def test_script_int_arithmetic_wraps(make_vm) -> None:
    vm = make_vm("big = 2147483647 + 1\nsmall = -2147483647 - 2")
    assert vm.globals["big"] == -2147483648
    assert vm.globals["small"] == 2147483647


@pytest.mark.parametrize("value", [0.1, 1.0 / 3.0, 123456789.0, 1e-45, -2.5, 3.4e38])
def test_float_is_rounded_to_float32(make_vm, value: float) -> None:
    vm = make_vm(IDENT)
    got = vm.call("ident", value)
    assert type(got) is float
    assert got == f32(value)
    assert vm.call("typ", value) == "float"


def test_float_overflow_and_float32_arithmetic(make_vm) -> None:
    vm = make_vm(IDENT + "s = 0.1 + 0.2\nq = 1.0 / 3.0")
    assert vm.call("ident", 1e40) == float("inf")
    assert vm.call("ident", -1e40) == float("-inf")
    assert vm.globals["s"] == f32(f32(0.1) + f32(0.2))
    assert vm.globals["q"] == f32(1.0 / 3.0)


def test_strings_and_nil(make_vm) -> None:
    vm = make_vm(IDENT + 'greet = string.concat("hi ", "there")\nfunction nothing() { }')
    assert vm.globals["greet"] == "hi there"
    assert vm.call("ident", "héllo wörld") == "héllo wörld"
    assert vm.call("typ", "s") == "string"
    assert vm.call("ident", None) is None
    assert vm.call("typ", None) == "nil"
    assert vm.call("nothing") is None
    assert vm.call("ident", b"raw") == "raw"
    with pytest.raises(ValueError, match="Buzz strings cannot contain NUL characters"):
        vm.call("ident", "a\0b")


def test_dict_becomes_table_recursively(make_vm) -> None:
    vm = make_vm("function getc(t) { return t.b.c }\nfunction count(t) { return size(t) }\n"
                 "function third(t) { return t[3] }")
    data = {"a": 1, "b": {"c": 2.5, "d": "s", "e": {"f": None}}, 3: "three"}
    assert vm.call("getc", data) == 2.5
    assert vm.call("count", data) == 3
    assert vm.call("third", data) == "three"
    vm.globals["t"] = data
    t = vm.globals["t"]
    assert isinstance(t, pybuzz.BuzzTable)
    assert isinstance(t, collections.abc.MutableMapping)
    # None values are nil: they are not stored
    assert t == {"a": 1, "b": {"c": 2.5, "d": "s", "e": {}}, 3: "three"}
    assert t.to_dict() == {"a": 1, "b": {"c": 2.5, "d": "s", "e": {}}, 3: "three"}
    assert type(t.to_dict()["b"]) is dict
    assert isinstance(t["b"], pybuzz.BuzzTable)


def test_list_becomes_table_with_keys_from_zero(make_vm) -> None:
    vm = make_vm("function count(t) { return size(t) }\nfunction at(t, i) { return t[i] }")
    assert vm.call("count", [10, 20, 30]) == 3
    assert vm.call("at", (10, 20, 30), 1) == 20
    vm.globals["l"] = ["a", "b"]
    assert vm.globals["l"] == {0: "a", 1: "b"}


def test_numpy_values(make_vm) -> None:
    import numpy as np

    vm = make_vm(IDENT + "function count(t) { return size(t) }")
    assert vm.call("ident", np.int64(2**31 + 1)) == -2**31 + 1
    assert vm.call("ident", np.float32(0.1)) == f32(0.1)
    assert vm.call("ident", np.float64(2.5)) == 2.5
    assert vm.call("count", np.arange(5)) == 5
    vm.globals["a"] = np.array([[1.5, 2.0], [3.0, 4.0]])
    assert vm.globals["a"] == {0: {0: 1.5, 1: 2.0}, 1: {0: 3.0, 1: 4.0}}


def test_self_referencing_dict(make_vm) -> None:
    vm = make_vm("function loop(t) { return t.me.me.me.v }")
    d: dict = {"v": 5}
    d["me"] = d
    assert vm.call("loop", d) == 5


def test_script_tables_are_live_proxies(make_vm) -> None:
    vm = make_vm("t = {.x = 1, .y = {.z = 2}}\n"
                 "function getx() { return t.x }\n"
                 "function setk(tab) { tab.k = 9 }\n")
    t = vm.globals["t"]
    assert t == {"x": 1, "y": {"z": 2}}
    assert {"x": 1, "y": {"z": 2}} == t
    assert t != {"x": 1}
    assert len(t) == 2 and "x" in t and "nope" not in t and 3 not in t
    t["x"] = 5
    assert vm.call("getx") == 5
    del t["x"]
    assert vm.call("getx") is None
    with pytest.raises(KeyError):
        t["x"]
    with pytest.raises(KeyError):
        del t["x"]
    vm.call("setk", t)          # the proxy passes the very same table
    assert t["k"] == 9
    t["k"] = None               # assigning None deletes
    assert "k" not in t
    with pytest.raises(TypeError, match="a nil value can't be used as table key"):
        t[None] = 1
    with pytest.raises(TypeError, match="a table value can't be used as table key"):
        t[{}] = 1


def test_table_iteration_order_is_buzz_order(make_vm) -> None:
    vm = make_vm("t = {}\nt[12] = 1\nt[3] = 2\nt[21] = 3\nt[-1] = 4\nt[10] = 5\n"
                 "keys = {}\nforeach(t, function(k, v) { keys[size(keys)] = k })\n")
    t = vm.globals["t"]
    assert list(t) == [10, 21, 12, 3, -1]
    assert list(t.items()) == [(10, 5), (21, 3), (12, 1), (3, 2), (-1, 4)]
    keys = vm.globals["keys"]
    assert [keys[i] for i in range(len(keys))] == list(t)


def test_int_and_float_key_are_one_entry(make_vm) -> None:
    vm = make_vm("t = {}\nt[1] = \"a\"\nt[1.0] = \"b\"")
    t = vm.globals["t"]
    assert len(t) == 1
    assert t[1] == "b" and t[1.0] == "b"


def test_closures_from_script(make_vm) -> None:
    vm = make_vm("function mk(n) { return function(x) { return x + n } }\n"
                 "function apply(f, x) { return f(x) }")
    add10 = vm.call("mk", 10)
    assert isinstance(add10, pybuzz.BuzzClosure)
    assert not add10.is_native
    assert add10(5) == 15
    assert add10(2.5) == 12.5
    assert vm.call("apply", add10, 1) == 11
    assert vm.globals["mk"] == vm.globals["mk"]
    assert vm.globals["mk"](1)(1) == 2


def test_closure_self_and_builtin_natives(make_vm) -> None:
    vm = make_vm("t = {.n = 4, .get = function() { return self.n }}")
    t = vm.globals["t"]
    get = t["get"]
    assert get() == 4
    assert get.self.same(t) and get.self == {"n": 4, "get": get}
    sqrt = vm.globals["math"]["sqrt"]
    assert sqrt.is_native and sqrt.self is not None
    assert sqrt(16.0) == 4.0
    assert vm.globals["size"]({"a": 1, "b": 2}) == 2


def test_python_callables_become_native_closures(make_vm) -> None:
    vm = make_vm("function apply(f, x) { return f(x) }\nfunction callcb() { return cb() }\n"
                 "function kind(f) { return type(f) }")
    assert vm.call("apply", lambda x: x * 3, 7) == 21
    assert vm.call("kind", len) == "closure"
    vm.globals["cb"] = lambda: "hi"
    assert vm.call("callcb") == "hi"
    cb = vm.globals["cb"]
    assert isinstance(cb, pybuzz.BuzzClosure) and cb.is_native
    assert cb() == "hi"


def test_hook_results_are_converted(make_vm) -> None:
    vm = make_vm("function getpos() { var p = pose(); return p.position.x + p.position.y }\n"
                 "function echo() { return ident(ident) }")
    vm.register("pose", lambda: {"position": {"x": 1.5, "y": 2}})
    vm.register("ident", lambda x: x)
    assert vm.call("getpos") == 3.5
    assert isinstance(vm.call("echo"), pybuzz.BuzzClosure)


def test_hook_receives_tables_and_closures(make_vm) -> None:
    seen: list[object] = []
    vm = make_vm("function go() { show({.a = 1, .b = {.c = \"x\"}}, function(v) { return v * 2 }) }")

    def show(t: object, f: object) -> None:
        seen.append(dict(t))  # type: ignore[call-overload]
        seen.append(f(21))    # type: ignore[operator]

    vm.register("show", show)
    vm.call("go")
    assert seen == [{"a": 1, "b": {"c": "x"}}, 42]


def test_objects_from_another_vm(make_vm) -> None:
    a = make_vm("t = {.x = 1}\nfunction f() { return 1 }")
    b = make_vm("function getx(t) { return t.x }")
    assert b.call("getx", a.globals["t"]) == 1     # copied across VMs
    with pytest.raises(TypeError, match="a BuzzClosure of another BuzzVM cannot be used in this VM"):
        b.call("getx", a.globals["f"])


# ----------------------------------------------------- register / call
def test_variadic_hook_gets_all_arguments(make_vm) -> None:
    got: list[tuple[object, ...]] = []
    vm = make_vm("function go() { rec() rec(1) rec(1, 2.5, \"s\", nil) }")
    vm.register("rec", lambda *args: got.append(args))
    vm.call("go")
    assert got == [(), (1,), (1, 2.5, "s", None)]


def test_fixed_arity_hook_wrong_count(make_vm) -> None:
    vm = make_vm("function step() {\n  goto(1)\n}")
    vm.register("goto", lambda x, y: None)
    with pytest.raises(pybuzz.BuzzArgumentError) as info:
        vm.step()
    err = info.value
    assert err.message == "wrong number of local variables: expected 2 parameters, got 1"
    assert err.code == "LNUM"
    assert (err.file, err.line, err.col) == ("<string>", 2, 2)
    assert str(err) == "<string>:2:2: wrong number of local variables: expected 2 parameters, got 1"
    assert vm.state == "ready"


def test_hook_with_default_arguments(make_vm) -> None:
    vm = make_vm("function one() { return f(1) }\nfunction two() { return f(1, 2) }\n"
                 "function three() { return f(1, 2, 3) }\nfunction none() { return f() }")

    def f(a: int, b: int = 10) -> int:
        return a + b

    vm.register("f", f)
    assert vm.call("one") == 11
    assert vm.call("two") == 3
    with pytest.raises(pybuzz.BuzzArgumentError,
                       match="wrong number of local variables: expected 1 or 2 parameters, got 3"):
        vm.call("three")
    with pytest.raises(pybuzz.BuzzArgumentError,
                       match="wrong number of local variables: expected 1 or 2 parameters, got 0"):
        vm.call("none")


def test_register_argument_checks(make_vm) -> None:
    vm = make_vm("x = 1")
    with pytest.raises(TypeError, match="hook 'f' is not callable"):
        vm.register("f", 3)
    with pytest.raises(ValueError, match="Buzz names cannot contain NUL characters"):
        vm.register("a\0b", print)
    with pytest.raises(TypeError, match="log must be a callable taking one str"):
        pybuzz.BuzzVM(log="stdout")


def test_same_callable_registered_twice_is_one_native(make_vm) -> None:
    vm = make_vm("function a() { return one() }\nfunction b() { return two() }")

    def hook() -> int:
        return 5

    vm.register("one", hook)
    vm.register("two", hook)
    assert vm.call("a") == 5 and vm.call("b") == 5
    assert vm.globals["one"].address == vm.globals["two"].address


def test_hook_returning_a_table_of_the_vm(make_vm) -> None:
    vm = make_vm("t = {.n = 1}\nfunction bump() { var u = get() u.n = u.n + 1 return t.n }")
    vm.register("get", lambda: vm.globals["t"])
    assert vm.call("bump") == 2
    assert vm.call("bump") == 3


def test_register_before_load_is_visible_to_top_level(make_vm, logs) -> None:
    vm = pybuzz.BuzzVM(log=logs)
    vm.register("answer", lambda: 42)
    vm.load("x = answer()\nlog(x)")
    assert vm.globals["x"] == 42
    assert logs.lines == ["42"]
    vm.close()


def test_call_with_arguments_and_results(make_vm) -> None:
    vm = make_vm("function combine(a, b, c) { return a * 100 + b * 10 + c }")
    assert vm.call("combine", 1, 2, 3) == 123
    assert vm.call("combine", 4, 5, 6) == 456
    assert vm.call("combine", 1, 2, 3, 4) == 123          # surplus arguments are dropped
    many = tuple(range(20))
    assert vm.call("combine", *many) == 12


def test_call_missing_and_non_function(make_vm) -> None:
    vm = make_vm("x = 3")
    with pytest.raises(pybuzz.BuzzTypeError) as info:
        vm.call("nope")
    assert info.value.message == "type mismatch: cannot find function 'nope()'"
    with pytest.raises(pybuzz.BuzzTypeError) as info:
        vm.step()
    assert info.value.message == "type mismatch: cannot find function 'step()'"
    with pytest.raises(pybuzz.BuzzTypeError) as info:
        vm.call("x")
    assert info.value.message == "type mismatch: function 'x()': expected closure, got integer"


def test_globals_mapping(make_vm) -> None:
    vm = make_vm("a = 1\nb = \"two\"")
    g = vm.globals
    assert isinstance(g, collections.abc.MutableMapping)
    assert g["a"] == 1 and g["b"] == "two"
    assert "a" in g and "math" in g and "zzz" not in g
    names = list(g)
    assert "a" in names and "b" in names and "log" in names and "id" in names
    assert len(g) == len(names)
    g["c"] = {"k": [1, 2]}
    assert g["c"] == {"k": {0: 1, 1: 2}}
    del g["a"]
    assert "a" not in g
    with pytest.raises(KeyError):
        g["a"]
    with pytest.raises(KeyError):
        del g["a"]
    assert g.get("zzz", 5) == 5
    assert g.to_dict()["b"] == "two"


def test_globals_are_per_vm(make_vm) -> None:
    a = make_vm("x = 1")
    b = make_vm("x = 2")
    a.globals["y"] = "a"
    assert "y" not in b.globals
    assert (a.globals["x"], b.globals["x"]) == (1, 2)


# --------------------------------------------------------------- errors
def test_type_error_position_and_message(make_vm) -> None:
    vm = make_vm("function half(x) {\n  var h = x / 2\n  return h\n}")
    assert vm.call("half", 8) == 4
    with pytest.raises(pybuzz.BuzzTypeError) as info:
        vm.call("half", "eight")
    err = info.value
    assert err.message == "type mismatch: expected integer or float, got string"
    assert (err.file, err.line, err.col) == ("<string>", 2, 12)
    assert err.position == "<string>:2:12"
    assert isinstance(err.offset, int) and err.offset >= 0
    assert vm.call("half", 10) == 5       # usable again


def test_calling_nil(make_vm) -> None:
    vm = make_vm("function f() {\n  return g(1)\n}")
    with pytest.raises(pybuzz.BuzzTypeError) as info:
        vm.call("f")
    assert str(info.value) == "<string>:2:9: type mismatch: expected closure, got nil ('g' is not defined)"


def test_missing_parameter(make_vm) -> None:
    vm = make_vm("function f(a, b) {\n  return a * b\n}")
    with pytest.raises(pybuzz.BuzzArgumentError) as info:
        vm.call("f", 3)
    err = info.value
    assert err.message.startswith("wrong number of local variables: not enough local symbols")
    assert (err.file, err.line) == ("<string>", 2)
    assert vm.call("f", 3, 4) == 12


def test_division_by_zero(make_vm) -> None:
    vm = make_vm("function d(x) {\n  return 7 / x\n}")
    with pytest.raises(pybuzz.BuzzArithmeticError) as info:
        vm.call("d", 0)
    assert info.value.message == "division by zero"
    assert info.value.code == "ARITH"
    assert (info.value.line, info.value.col) == (2, 11)


def test_unknown_swarm_id(make_vm) -> None:
    vm = make_vm("function f() {\n  return swarm.union(5, {}, {})\n}")
    with pytest.raises(pybuzz.BuzzSwarmError) as info:
        vm.call("f")
    assert str(info.value) == "<string>:2:15: unknown swarm id"
    assert info.value.code == "SWARM"


def test_empty_script(make_vm) -> None:
    vm = make_vm("")
    assert vm.state == "done"
    assert vm.globals["id"] == 1


def test_error_in_top_level_on_load(make_vm) -> None:
    with pytest.raises(pybuzz.BuzzTypeError) as info:
        make_vm("x = 1\ny = x.field")
    assert info.value.message == "type mismatch: expected table, got integer (reading key 'field' of 'x')"
    assert (info.value.file, info.value.line) == ("<string>", 2)


def test_runtime_error_classes() -> None:
    assert issubclass(pybuzz.BuzzTypeError, pybuzz.BuzzRuntimeError)
    for name, cls in pybuzz.ERROR_CLASSES.items():
        assert issubclass(cls, pybuzz.BuzzRuntimeError)
        assert _bvm.ERROR_CODE_NAMES.index(name) > 0
    assert _bvm.error_description("TYPE") == "type mismatch"
    assert _bvm.error_description("LNUM") == "wrong number of local variables"
    assert _bvm.error_description("HOST") == "host function error"


def test_hook_exception_is_chained(make_vm) -> None:
    vm = make_vm("function step() {\n  boom(1)\n}\nfunction ok() { return 1 }")

    def boom(x: int) -> None:
        raise ValueError(f"bad value {x}")

    vm.register("boom", boom)
    with pytest.raises(pybuzz.BuzzHostError) as info:
        vm.step()
    err = info.value
    assert err.message == "host function error: ValueError: bad value 1"
    assert (err.file, err.line, err.col) == ("<string>", 2, 2)
    assert isinstance(err.__cause__, ValueError)
    assert str(err.__cause__) == "bad value 1"
    frames = []
    tb = err.__cause__.__traceback__
    while tb is not None:
        frames.append(tb.tb_frame.f_code.co_name)
        tb = tb.tb_next
    assert frames[-1] == "boom"
    assert vm.call("ok") == 1
    with pytest.raises(pybuzz.BuzzHostError):   # and it fails the same way again
        vm.step()


def test_hook_can_raise_a_buzz_error(make_vm) -> None:
    vm = make_vm("function go() {\n  check(\"s\")\n}")

    def check(x: object) -> None:
        raise pybuzz.BuzzTypeError("type mismatch: expected integer, got string")

    vm.register("check", check)
    with pytest.raises(pybuzz.BuzzTypeError) as info:
        vm.call("go")
    assert str(info.value) == "<string>:2:2: type mismatch: expected integer, got string"
    assert isinstance(info.value.__cause__, pybuzz.BuzzTypeError)


def test_error_in_nested_callback(make_vm) -> None:
    vm = make_vm("function outer() {\n  return each(function(x) { return x.f })\n}\n"
                 "function fine() { return each(function(x) { return x * 2 }) }")
    vm.register("each", lambda fn: [fn(i) for i in range(3)][-1])
    assert vm.call("fine") == 4
    with pytest.raises(pybuzz.BuzzHostError) as info:
        vm.call("outer")
    err = info.value
    assert err.message == ("host function error: BuzzTypeError: <string>:2:37: "
                           "type mismatch: expected table, got integer (reading key 'f')")
    assert (err.line, err.col) == (2, 9)          # the call of the hook
    cause = err.__cause__
    assert isinstance(cause, pybuzz.BuzzTypeError)
    assert str(cause) == "<string>:2:37: type mismatch: expected table, got integer (reading key 'f')"
    assert vm.call("fine") == 4


def test_hook_may_catch_an_error_of_a_nested_call(make_vm) -> None:
    vm = make_vm("function bad(x) { return x.f }\n"
                 "function go() { var r = safe(1) return r + 1 }")
    caught: list[str] = []

    def safe(x: object) -> object:
        try:
            return vm.call("bad", x)
        except pybuzz.BuzzTypeError as exc:
            caught.append(exc.message)
            return 41

    vm.register("safe", safe)
    assert vm.call("go") == 42
    assert caught == ["type mismatch: expected table, got integer (reading key 'f')"]
    assert vm.state in ("ready", "done")


def test_keyboard_interrupt_in_hook_is_not_wrapped(make_vm) -> None:
    vm = make_vm("function go() { stop() }\nfunction ok() { return 2 }")

    def stop() -> None:
        raise KeyboardInterrupt

    vm.register("stop", stop)
    with pytest.raises(KeyboardInterrupt):
        vm.call("go")
    assert vm.call("ok") == 2


def test_unconvertible_hook_result(make_vm) -> None:
    vm = make_vm("function go() { return bad() }")
    vm.register("bad", lambda: object())
    with pytest.raises(pybuzz.BuzzHostError) as info:
        vm.call("go")
    assert info.value.message == "host function error: TypeError: cannot convert object to a Buzz value"


def test_budget(make_vm) -> None:
    vm = make_vm("function step() {\n  while (1) {}\n}\nfunction ok() { return 7 }", budget=10000)
    assert vm.budget == 10000
    with pytest.raises(pybuzz.BuzzBudgetError) as info:
        vm.step()
    err = info.value
    assert err.message == "instruction budget exceeded"
    assert (err.file, err.line) == ("<string>", 2)
    assert str(err).startswith("<string>:2:")
    assert vm.call("ok") == 7
    with pytest.raises(pybuzz.BuzzBudgetError):
        vm.step()
    vm.budget = None
    assert vm.call("ok") == 7


def test_budget_counts_per_call(make_vm) -> None:
    vm = make_vm("function work() { var i = 0 while (i < 100) { i = i + 1 } return i }",
                 budget=5000)
    for _ in range(5):                 # each call has its own budget
        assert vm.call("work") == 100
    assert 0 < vm.instructions < 5000


def test_recursion_limit(make_vm) -> None:
    vm = make_vm("function r(n) { return r(n + 1) }\n"
                 "function depth(n) { if (n == 0) { return 0 } return 1 + depth(n - 1) }")
    with pytest.raises(pybuzz.BuzzStackError) as info:
        vm.call("r", 0)
    assert str(info.value) == "<string>:1:23: stack error: call depth exceeded"
    assert vm.call("depth", 500) == 500
    vm.max_depth = 50
    assert vm.call("depth", 40) == 40
    with pytest.raises(pybuzz.BuzzStackError):
        vm.call("depth", 60)


def test_memory_cap(make_vm) -> None:
    vm = make_vm("function grow() {\n  var t = {}\n  var i = 0\n"
                 "  while (1) { t[i] = {.v = i}\n i = i + 1 }\n}\nfunction ok() { return 3 }",
                 memory_limit=512 * 1024)
    assert vm.memory_limit == 512 * 1024
    with pytest.raises(pybuzz.BuzzMemoryError) as info:
        vm.call("grow")
    assert info.value.message == "out of memory: memory limit of 524288 bytes exceeded"
    assert (info.value.file, info.value.line) == ("<string>", 4)
    vm.gc()
    assert vm.memory_used <= 512 * 1024
    assert vm.call("ok") == 3


def test_error_without_debug_info(make_vm) -> None:
    code = compile_source("function f(x) { return x.y }")
    ndebug = struct.unpack_from("<I", code, 32)[0]
    stripped = bytearray(code[:len(code) - 16 * ndebug])
    struct.pack_into("<I", stripped, 32, 0)
    vm = make_vm(bytes(stripped))
    with pytest.raises(pybuzz.BuzzTypeError) as info:
        vm.call("f", 1)
    err = info.value
    assert err.file is None and err.position is None
    assert isinstance(err.offset, int) and err.offset > 0
    assert str(err) == f"bytecode offset {err.offset}: type mismatch: expected table, got integer (reading key 'y')"


def test_errors_before_load_and_after_close() -> None:
    vm = pybuzz.BuzzVM()
    assert vm.state == "nocode"
    with pytest.raises(pybuzz.BuzzStateError, match="no code loaded"):
        vm.call("f")
    with pytest.raises(pybuzz.BuzzStateError, match="no code loaded"):
        vm.globals["x"] = 1
    vm.load("t = {.a = 1}")
    t = vm.globals["t"]
    with pytest.raises(pybuzz.BuzzStateError, match="a script is already loaded"):
        vm.load("x = 2")
    vm.close()
    vm.close()                              # idempotent
    assert vm.state == "closed" and vm.closed
    with pytest.raises(pybuzz.BuzzStateError, match="the VM is closed"):
        vm.call("f")
    with pytest.raises(pybuzz.BuzzStateError, match="the VM is closed"):
        vm.globals
    with pytest.raises(pybuzz.BuzzStateError, match="the VM is closed"):
        t["a"]
    assert repr(vm) == "<BuzzVM closed>"


def test_context_manager() -> None:
    with pybuzz.BuzzVM(script="x = 1") as vm:
        assert vm.globals["x"] == 1
    assert vm.state == "closed"


def test_bad_bytecode_and_compile_error() -> None:
    vm = pybuzz.BuzzVM()
    with pytest.raises(pybuzz.BuzzBytecodeError):
        vm.load(b"\x89BZC garbage")
    with pytest.raises(pybuzz.BuzzBytecodeError):
        vm.load(compile_source("x = 1")[:-3])
    with pytest.raises(pybuzz.BuzzCompileError) as info:
        vm.load("x = = 1")
    assert info.value.file == "<string>" and info.value.line == 1
    vm.load("x = 5")                       # nothing was loaded by the failures
    assert vm.globals["x"] == 5


# ----------------------------------------------------------------- load
def test_load_from_path_text_bytes_and_bo(tmp_path: Path, make_vm) -> None:
    src = tmp_path / "prog.bzz"
    src.write_text("include \"lib.bzz\"\nv = twice(21)\n")
    libdir = tmp_path / "libs"
    libdir.mkdir()
    (libdir / "lib.bzz").write_text("function twice(x) { return 2 * x }\n")
    code = compile_file(src, include_path=[str(libdir)])
    bo = tmp_path / "prog.bo"
    bo.write_bytes(code)
    for script in (str(src), src):
        vm = make_vm(script, include_path=[str(libdir)])
        assert vm.globals["v"] == 42
        assert vm.bytecode == code
    for script in (str(bo), bo, code, bytearray(code), _bvm.BuzzModule(code)):
        vm = make_vm(script)
        assert vm.globals["v"] == 42
        assert vm.bytecode == code
    vm = make_vm("function twice(x) { return 2 * x }\nv = twice(4)")
    assert vm.globals["v"] == 8
    assert vm.bytecode == compile_source("function twice(x) { return 2 * x }\nv = twice(4)")
    with pytest.raises(pybuzz.BuzzCompileError):
        make_vm(str(tmp_path / "missing.bzz"))
    with pytest.raises(TypeError, match="cannot load a int"):
        make_vm(12)


def test_bytecode_round_trip(make_vm) -> None:
    a = make_vm("function f(x) { return x * 3 }\nlog(\"top\")")
    b = make_vm(a.bytecode)
    assert b.call("f", 5) == 15
    assert b.bytecode == a.bytecode
    assert type(a.bytecode) is bytes


def test_module_is_shared(make_vm) -> None:
    mod = _bvm.BuzzModule(compile_source("x = 1"))
    assert mod.memory > 0
    assert mod.position(0) == ("<string>", 1, 4)
    assert mod.position(-1) is None
    vms = [make_vm(mod, robot_id=i) for i in range(3)]
    assert [vm.globals["x"] for vm in vms] == [1, 1, 1]
    with pytest.raises(pybuzz.BuzzBytecodeError):
        _bvm.BuzzModule(b"")


# ---------------------------------------------------------------- log
def test_default_log_writes_to_stdout(capsys) -> None:
    vm = pybuzz.BuzzVM(script='log(1, " ", 2.5, " ", nil, " ", "s", " ", {}, " ", {.a=1})\nlog()')
    assert capsys.readouterr().out == (
        "1 2.500000 [nil] s [table with 0 elems] [table with 1 elems]\n\n")
    vm.close()


def test_log_callable(make_vm, logs) -> None:
    make_vm('log("a", 1)\nlog(0.1)\nlog(123456789.0)')
    assert logs.lines == ["a1", "0.100000", "123456792.000000"]


def test_log_callable_that_raises(make_vm) -> None:
    def bad(line: str) -> None:
        raise RuntimeError("no output")

    with pytest.raises(pybuzz.BuzzHostError) as info:
        make_vm('log("x")', log=bad)
    assert info.value.message == "host function error: RuntimeError: no output"
    assert isinstance(info.value.__cause__, RuntimeError)


def test_format_value(make_vm) -> None:
    vm = make_vm("x = 1")
    assert vm.format_value(2.5) == "2.500000"
    assert vm.format_value({"a": 1, "b": 2}) == "[table with 2 elems]"
    assert vm.format_value(None) == "[nil]"


# --------------------------------------------------------------- seed
def test_seed_makes_rng_reproducible(make_vm) -> None:
    script = "a = math.rng.uniform(1000000)\nb = math.rng.uniform(1.0)"
    one = make_vm(script, seed=42)
    two = make_vm(script, seed=42)
    three = make_vm("math.rng.setseed(42)\n" + script)
    other = make_vm(script, seed=43)
    vals = (one.globals["a"], one.globals["b"])
    assert vals == (two.globals["a"], two.globals["b"]) == (three.globals["a"], three.globals["b"])
    assert vals != (other.globals["a"], other.globals["b"])


# ------------------------------------------------------------ the rest
def test_opcode_table_matches_compiler() -> None:
    table = _bvm.opcode_table()
    assert table == [(o.name, o.arg.value, o.pop, o.push) for o in opcodes.OPS]
    assert table[38] == ("CALL", "ARGC", -1, 1)


def test_memory_used_and_gc(make_vm) -> None:
    vm = make_vm("t = {}\nfunction fill(n) { var i = 0 while (i < n) { t[i] = {.i = i} i = i + 1 } }")
    before = vm.memory_used
    assert before > 0
    vm.call("fill", 1000)
    grown = vm.memory_used
    assert grown > before + 1000 * 16
    vm.globals["t"] = None
    vm.gc()
    assert vm.memory_used < grown


def test_proxies_keep_values_alive(make_vm) -> None:
    vm = make_vm("function mk() { return {.payload = \"kept\", .f = function() { return 5 }} }")
    t = vm.call("mk")
    f = t["f"]
    for _ in range(3):
        vm.call("mk")
        vm.gc()
    assert t["payload"] == "kept"
    assert f() == 5
    del t, f
    gc.collect()
    vm.gc()


def test_many_idle_vms() -> None:
    mod = _bvm.BuzzModule(compile_source(
        "counter = 0\nfunction init() { }\nfunction step() { counter = counter + 1 }"))
    vms = [pybuzz.BuzzVM(robot_id=i % 65536, script=mod) for i in range(10_000)]
    for vm in vms[::1000]:
        vm.step()
    assert [vm.globals["counter"] for vm in vms[::1000]] == [1] * 10
    assert vms[9999].robot_id == 9999
    total = sum(vm.memory_used for vm in vms)
    for vm in vms:
        vm.close()
    assert total / len(vms) < 64 * 1024


def _script_200_lines() -> str:
    lines = ["# a 200-line script", "speed = 5.0", "count = 0", "state = {.x = 0.0, .y = 0.0}"]
    n = 0
    while len(lines) < 195:
        lines += [f"function f{n}(a, b) {{",
                  f"  var s = a * {n} + b",
                  "  if (s > 10) { s = s - 10 }",
                  f"  state.x = state.x + s * 0.{n % 10 + 1}",
                  "  return s",
                  "}"]
        n += 1
    lines += ["function init() { count = 0 }",
              "function step() {",
              "  count = count + 1",
              f"  return f{n - 1}(count, 2)",
              "}"]
    assert len(lines) >= 200
    return "\n".join(lines) + "\n"


def test_memory_per_vm_of_a_200_line_script(record_property) -> None:
    code = compile_source(_script_200_lines())
    vm = pybuzz.BuzzVM(script=code)
    vm.call("init")
    for _ in range(10):
        vm.step()
    vm.gc()
    used = vm.memory_used
    record_property("memory_per_vm_bytes", used)
    print(f"memory per VM (200-line script): {used} bytes; shared module: "
          f"{_bvm.BuzzModule(code).memory} bytes")
    assert used < 64 * 1024, f"{used} bytes"
    vm.close()


def test_repeated_errors_leave_vm_usable(make_vm) -> None:
    vm = make_vm("function bad() { return nil + 1 }\nfunction good(x) { return x + 1 }")
    for i in range(200):
        with pytest.raises(pybuzz.BuzzTypeError):
            vm.call("bad")
        assert vm.call("good", i) == i + 1
    assert vm.state in ("ready", "done")


def test_env_and_version() -> None:
    assert pybuzz.__version__ == "0.1.0"
    assert _bvm.VM_VERSION == "0.1.0"
    assert _bvm.BYTECODE_VERSION == (1, 0)
    assert os.path.basename(_bvm.__file__).startswith("_bvm")


# ----------------------------------------------------- property tests
_keys = st.one_of(st.integers(-2**31, 2**31 - 1),
                  st.text(alphabet=st.characters(blacklist_characters="\0",
                                                 blacklist_categories=("Cs",)), max_size=8))
_scalars = st.one_of(st.integers(-2**40, 2**40), st.floats(allow_nan=False, width=32),
                     st.text(alphabet=st.characters(blacklist_characters="\0",
                                                    blacklist_categories=("Cs",)), max_size=12))
_values = st.recursive(_scalars, lambda inner: st.dictionaries(_keys, inner, max_size=5),
                       max_leaves=20)


def _expected(v: object) -> object:
    if isinstance(v, dict):
        return {k: _expected(x) for k, x in v.items()}
    if isinstance(v, int):
        return (v + 2**31) % 2**32 - 2**31
    if isinstance(v, float):
        return f32(v)
    return v


@settings(max_examples=150, deadline=None)
@given(_values)
def test_values_round_trip(value: object) -> None:
    with pybuzz.BuzzVM(script=IDENT + "function keep(x) { kept = x }") as vm:
        got = vm.call("ident", value)
        want = _expected(value)
        assert got == want
        vm.call("keep", value)
        vm.gc()
        kept = vm.globals["kept"]
        assert (kept.to_dict() if isinstance(kept, pybuzz.BuzzTable) else kept) == want
