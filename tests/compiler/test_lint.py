"""compiler.lint: calls to globals that nobody defines are found before running."""
from __future__ import annotations

from pybuzz.compiler import compile_source
from pybuzz.compiler.lint import builtin_names, callee_of, undefined_calls


def test_undefined_calls_name_the_typo_with_its_position() -> None:
    src = ("function init() { helper(1) }\n"
           "function helper(x) { return x }\n"
           "function step() {\n  velocty(1, 2)\n  goto(1, 2)\n  log(math.abs(-1))\n"
           "  var f = function() { velocty(3) }\n  f()\n}\n")
    found = undefined_calls(compile_source(src), builtin_names() | {"goto"})
    assert [(u.name, u.file, u.line, u.col) for u in found] == [("velocty", "<string>", 4, 2)]
    assert str(found[0]) == ("<string>:4:2: warning: 'velocty' is called but never assigned by "
                             "the script nor provided by the host (a typo or a missing hook?)")


def test_assigned_anywhere_or_provided_is_not_reported() -> None:
    src = "function init() { cb = function(v) { return v } }\nfunction step() { cb(1) }\n"
    assert undefined_calls(compile_source(src), builtin_names()) == []
    assert [u.name for u in undefined_calls(compile_source("hook(1)"), set())] == ["hook"]
    assert undefined_calls(compile_source("hook(1)"), {"hook"}) == []


def test_callee_of_walks_back_over_the_arguments() -> None:
    from pybuzz.compiler.bytecode import Module
    from pybuzz.compiler.opcodes import Op, decode

    m = Module.from_bytes(compile_source("f(1 + 2, g(3), {.a = 4})"))
    calls = [pc for pc, w in enumerate(m.code) if decode(w)[0] == Op.CALL]
    outer = calls[-1]
    src = callee_of(m.code, outer, m.funcs[0].start, decode(m.code[outer])[1])
    assert src is not None and decode(m.code[src])[0] == Op.GLOAD
    assert m.strings[decode(m.code[src])[1]] == b"f"
