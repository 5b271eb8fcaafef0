"""Code generation: string table order, hoisting, slots/captures, shapes, debug info."""
from __future__ import annotations

import os

import pytest

from compiler_helpers import listing, module, strings
from pybuzz.compiler import compile_module
from pybuzz.compiler.bytecode import NO_NAME
from pybuzz.compiler.opcodes import decode

EX08 = ('colors = {.red = 1, .green = 2, .blue = 3}\ncolors.alpha = 4\n'
        'foreach(colors, function(k, v) { log(k, "=", v) })\n')
EX08B = ("t = {.k1 = 1, .k2 = 2, .k3 = 3, .k4 = 4, .k5 = 5, .k6 = 6, .k7 = 7, .k8 = 8, .k9 = 9, "
         ".k10 = 10, .k11 = 11}\nforeach(t, function(k, v) { log(k, \"=\", v) })\n")


# ---------------------------------------------------------------- string table (upstream's order)

def test_string_order_ex08() -> None:
    assert strings(EX08) == ["colors", "red", "green", "blue", "alpha", "foreach", "log", "="]


def test_string_order_ex08b() -> None:
    assert strings(EX08B) == ["t"] + [f"k{i}" for i in range(1, 12)] + ["foreach", "log", "="]


def test_string_order_q_init_step() -> None:
    assert strings("q = 1\nfunction init() {}\nfunction step() {}\n") == ["q", "init", "step"]


@pytest.mark.parametrize("src,expected", [
    ('t.f("s")', ["t", "f", "s"]),
    ("x = y", ["x", "y"]),
    ("t.a.b = c.d", ["t", "a", "b", "c", "d"]),
    ("t[k] = v[w]", ["t", "k", "v", "w"]),
    ('x = "x"', ["x"]),
    ('b = 1 a = b c = "b"', ["b", "a", "c"]),
    ("self = 1", ["self"]),
    ("var g = 1", ["g"]),
    ('function f(a, b) "doc" { var c = a self.z = b return {.1 = c, .2.5 = 1} }', ["f", "z"]),
    ("f = function(p) { var q = p return q.r }", ["f", "r"]),
    ("for (i = 0, i < n, i = i + 1) { log(s.t) }", ["i", "n", "log", "s", "t"]),
    ("if (1) { var blk = 1 glob = blk }", ["glob"]),
    ('x = {.k = "v", .k2 = k}', ["x", "k", "v", "k2"]),
    ('log("", "a")', ["log", "", "a"]),
    ('function g() { return self.w(y) }', ["g", "w", "y"]),
    ("x = t.f(a)(b).c", ["x", "t", "f", "a", "b", "c"]),
])
def test_string_order(src: str, expected: list[str]) -> None:
    assert strings(src) == expected


def test_string_with_escapes_is_registered_unescaped() -> None:
    assert strings('log("x\\ty", "q\\"q")') == ["log", "x\ty", 'q"q']


# ---------------------------------------------------------------- hoisting

def test_hoist_list_in_source_order_later_definition_wins() -> None:
    m = module('log(twice(21))\nfunction twice(x) { return 2 * x }\n'
               'function pick() { return "first" }\nfunction pick() { return "second" }\nlog(pick())\n')
    names = [m.strings[n].decode() for n, _ in m.hoist]
    assert names == ["twice", "pick", "pick"]
    assert [f for _, f in m.hoist] == [1, 2, 3]
    assert [m.funcs[f].name for _, f in m.hoist] == [n for n, _ in m.hoist]
    # the top level contains no code for the definitions
    assert listing(m) == ["GLOAD log", "GLOAD twice", "PUSHI 21", "CALL 1", "CALL 1", "POP",
                          "GLOAD log", "GLOAD pick", "CALL 0", "CALL 1", "POP", "DONE"]


def test_function_descriptors() -> None:
    m = module("function f(a, b) {\n  var c = 1\n  return function(x) { return a + x }\n}\n")
    main, f, lam = m.funcs
    assert (main.nparams, main.ncaptured, main.nslots, main.name) == (0, 1, 1, NO_NAME)
    assert (f.nparams, f.ncaptured, f.nslots, f.line) == (2, 1, 4, 1)
    assert m.strings[f.name] == b"f"
    assert (lam.nparams, lam.ncaptured, lam.nslots, lam.name, lam.line) == (1, 4, 5, NO_NAME, 3)
    assert listing(m, 1) == ["PUSHI 1", "LSTORE 3", "CLOSURE 2", "RET1", "RET0"]
    assert listing(m, 2) == ["LLOAD 1", "LLOAD 4", "ADD", "RET1", "RET0"]


# ---------------------------------------------------------------- slots and captures

def test_lambda_param_shadows_captured_local() -> None:
    m = module("function outer(a, b) { return function(b) { return b } }")
    lam = m.funcs[2]
    assert (lam.ncaptured, lam.nparams) == (3, 1)
    assert listing(m, 2) == ["LLOAD 3", "RET1", "RET0"]


def test_block_slots_are_reused_like_a_stack() -> None:
    m = module("function f() { if (1) { var a = 1 } if (1) { var b = 2 } var c = 3 return c }")
    assert m.funcs[1].nslots == 2
    assert [i for i in listing(m, 1) if i.startswith("LSTORE")] == ["LSTORE 1", "LSTORE 1", "LSTORE 1"]


def test_lambda_captures_prefix_in_scope() -> None:
    m = module("function f(p) {\n var a = 1\n if (1) {\n var b = 2\n g = function() { return b }\n }\n"
               " var c = 3\n h = function() { return c }\n}")
    g, h = m.funcs[2], m.funcs[3]
    assert g.ncaptured == 4 and listing(m, 2) == ["LLOAD 3", "RET1", "RET0"]
    assert h.ncaptured == 4 and listing(m, 3) == ["LLOAD 3", "RET1", "RET0"]


def test_nested_lambdas_capture_transitively() -> None:
    m = module("function f(a) { return function(b) { return function(c) { return a + b + c } } }")
    assert [(fn.ncaptured, fn.nparams, fn.nslots) for fn in m.funcs[1:]] == [(1, 1, 2), (2, 1, 3), (3, 1, 4)]
    assert listing(m, 3)[:5] == ["LLOAD 1", "LLOAD 2", "ADD", "LLOAD 3", "ADD"]


def test_top_level_block_var_is_block_local() -> None:
    m = module("if (1) { var x = 5\n g = function() { return x } }\nlog(x)")
    assert m.funcs[0].nslots == 2
    assert listing(m)[:6] == ["PUSHI 1", "JUMPZ @6", "PUSHI 5", "LSTORE 1", "CLOSURE 1", "GSTORE g"]
    assert m.funcs[1].ncaptured == 2 and listing(m, 1) == ["LLOAD 1", "RET1", "RET0"]
    assert "x" in [s.decode() for s in m.strings]  # the later global x
    assert listing(m)[6:9] == ["GLOAD log", "GLOAD x", "CALL 1"]


def test_top_level_var_and_single_statement_body_var_are_global() -> None:
    m = module("var a = 1 if (1) var b = 2")
    assert [i for i in listing(m) if "STORE" in i] == ["GSTORE a", "GSTORE b"]


def test_top_level_lambda_captures_only_self() -> None:
    m = module("y = 1 f = function(x) { return x + y + self }")
    assert (m.funcs[1].ncaptured, m.funcs[1].nparams) == (1, 1)
    assert listing(m, 1) == ["LLOAD 1", "GLOAD y", "ADD", "LLOAD 0", "ADD", "RET1", "RET0"]


def test_self_is_global_at_top_level_and_slot_0_in_functions() -> None:
    m = module("x = self function f() { self = 2 return self }")
    assert listing(m)[0] == "GLOAD self"
    assert listing(m, 1) == ["PUSHI 2", "LSTORE 0", "LLOAD 0", "RET1", "RET0"]


def test_var_visible_as_nil_in_its_own_initialiser() -> None:
    m = module("function f() { var g = function() { return g } var h = h var k = 1 }")
    assert listing(m, 1) == ["PUSHNIL", "LSTORE 1", "CLOSURE 2", "LSTORE 1",
                             "PUSHNIL", "LSTORE 2", "LLOAD 2", "LSTORE 2",
                             "PUSHI 1", "LSTORE 3", "RET0"]
    assert m.funcs[2].ncaptured == 2


def test_var_without_initialiser_is_nil() -> None:
    m = module("function f() { var a return a } var g")
    assert listing(m, 1) == ["PUSHNIL", "LSTORE 1", "LLOAD 1", "RET1", "RET0"]
    assert listing(m) == ["PUSHNIL", "GSTORE g", "DONE"]


def test_missing_global_function_assignment_is_a_global() -> None:
    m = module("function f() { x = 1 }")
    assert listing(m, 1) == ["PUSHI 1", "GSTORE x", "RET0"]


# ---------------------------------------------------------------- instruction shapes

def test_for_loop_layout() -> None:
    assert listing(module("for (i = 0, i < 3, i = i + 1) log(i)")) == [
        "PUSHI 0", "GSTORE i", "GLOAD i", "PUSHI 3", "LT", "JUMPZ @15", "GLOAD log", "GLOAD i",
        "CALL 1", "POP", "GLOAD i", "PUSHI 1", "ADD", "GSTORE i", "JUMP @2", "DONE"]


def test_if_else_and_while_layout() -> None:
    assert listing(module("if (a) x = 1 else x = 2 while (x < 3) x = x + 1")) == [
        "GLOAD a", "JUMPZ @5", "PUSHI 1", "GSTORE x", "JUMP @7", "PUSHI 2", "GSTORE x",
        "GLOAD x", "PUSHI 3", "LT", "JUMPZ @16", "GLOAD x", "PUSHI 1", "ADD", "GSTORE x",
        "JUMP @7", "DONE"]


def test_if_without_else() -> None:
    assert listing(module("if (a) { b() }")) == ["GLOAD a", "JUMPZ @5", "GLOAD b", "CALL 0", "POP", "DONE"]


def test_table_store_call_and_logic_shapes() -> None:
    assert listing(module("t.f = v t[1] = 2 t.f(1) log(a and b, a or b, not a)")) == [
        "GLOAD t", "PUSHS f", "GLOAD v", "TPUT", "GLOAD t", "PUSHI 1", "PUSHI 2", "TPUT",
        "GLOAD t", "PUSHS f", "TGET", "PUSHI 1", "CALL 1", "POP",
        "GLOAD log", "GLOAD a", "GLOAD b", "LAND", "GLOAD a", "GLOAD b", "LOR", "GLOAD a", "LNOT",
        "CALL 3", "POP", "DONE"]


def test_table_literal_shape() -> None:
    assert listing(module('t = {.x = 1, .2 = "s", .4.5 = {}}')) == [
        "PUSHT", "PUSHS x", "PUSHI 1", "TLIT", "PUSHI 2", "PUSHS s", "TLIT",
        "PUSHK 4.5", "PUSHT", "TLIT", "GSTORE t", "DONE"]


def test_operators() -> None:
    # (-a) + b - ((c * d) / (e % (f ^ ((g << h) >> ((i & j) | !k)))))
    assert listing(module("x = (-a + b - c * d / e % f ^ g << h >> i & j | !k)")) == [
        "GLOAD a", "UNM", "GLOAD b", "ADD", "GLOAD c", "GLOAD d", "MUL", "GLOAD e", "GLOAD f",
        "GLOAD g", "GLOAD h", "SHL", "GLOAD i", "GLOAD j", "BAND", "GLOAD k", "BNOT", "BOR",
        "SHR", "POW", "MOD", "DIV", "SUB", "GSTORE x", "DONE"]


@pytest.mark.parametrize("op,name", [("==", "EQ"), ("!=", "NEQ"), ("<", "LT"), ("<=", "LTE"),
                                     (">", "GT"), (">=", "GTE")])
def test_comparisons(op: str, name: str) -> None:
    assert listing(module(f"x = (a {op} b)"))[2] == name


def test_unary_plus_has_no_instruction() -> None:
    assert listing(module('x = +"s"')) == ["PUSHS s", "GSTORE x", "DONE"]


def test_integer_literals_pushi_or_pushk_deduplicated() -> None:
    m = module("x = 8388607 y = 8388608 z = -8388608 w = -8388609 v = 8388608 "
               "u = 2147483648 s = 4294967301 r = 99999999999999999999 q = 1.5 p = 1.5 o = -2147483648")
    assert [i for i in listing(m) if not i.startswith("GSTORE")] == [
        "PUSHI 8388607", "PUSHK 8388608", "PUSHI -8388608", "PUSHK -8388609", "PUSHK 8388608",
        "PUSHK -2147483648", "PUSHI 5", "PUSHI -1", "PUSHK 1.5", "PUSHK 1.5", "PUSHK -2147483648", "DONE"]
    assert [c.value for c in m.consts] == [8388608, -8388609, -2147483648, 1.5]


def test_float_literals() -> None:
    m = module("a = 3. b = 1.2.5 c = 1..2 d = 16777217.0 e = -0.0 f = 0.1")
    assert [c.value for c in m.consts] == [3.0, 1.2000000476837158, 1.0, 16777216.0, -0.0, 0.10000000149011612]
    assert m.consts[4].bits == 0x80000000


def test_call_statement_pops_and_chained_calls() -> None:
    assert listing(module("f(1)(2)")) == ["GLOAD f", "PUSHI 1", "CALL 1", "PUSHI 2", "CALL 1", "POP", "DONE"]


def test_returns() -> None:
    assert listing(module("return 5")) == ["PUSHI 5", "POP", "DONE", "DONE"]
    assert listing(module("x = 1 return")) == ["PUSHI 1", "GSTORE x", "DONE", "DONE"]
    m = module("function f(x) { if (x) return\n return x }")
    assert listing(m, 1) == ["LLOAD 1", "JUMPZ @3", "RET0", "LLOAD 1", "RET1", "RET0"]


def test_empty_script() -> None:
    m = module("")
    assert listing(m) == ["DONE"] and m.strings == [] and len(m.funcs) == 1


# ---------------------------------------------------------------- debug information

def positions(m: "object") -> list[tuple[str, int, int]]:
    """(file, line, col) of every instruction."""
    entries = m.debug  # type: ignore[attr-defined]
    out = []
    k = -1
    for pc in range(len(m.code)):  # type: ignore[attr-defined]
        while k + 1 < len(entries) and entries[k + 1].offset <= pc:
            k += 1
        d = entries[k]
        out.append((m.files[d.file], d.line, d.col))  # type: ignore[attr-defined]
    return out


def test_debug_positions_follow_the_documented_tokens() -> None:
    m = module("x = a + 2\nlog(x)\nt.f = 1\n")
    pos = [(line, col) for _, line, col in positions(m)]
    ops = listing(m)
    assert list(zip(ops, pos)) == [
        ("GLOAD a", (1, 4)), ("PUSHI 2", (1, 8)), ("ADD", (1, 6)), ("GSTORE x", (1, 2)),
        ("GLOAD log", (2, 0)), ("GLOAD x", (2, 4)), ("CALL 1", (2, 0)), ("POP", (2, 0)),
        ("GLOAD t", (3, 0)), ("PUSHS f", (3, 2)), ("PUSHI 1", (3, 6)), ("TPUT", (3, 4)),
        ("DONE", (3, 6))]
    # an entry only when the position changes; offsets strictly increasing
    assert [d.offset for d in m.debug] == sorted({d.offset for d in m.debug})
    assert len(m.debug) == 12
    assert m.files == ["<string>"]


def test_call_position_is_callee_name_or_paren() -> None:
    m = module("t.f(1)\ng(1)(2)\nt[1](3)")
    pos = dict((pc, p) for pc, p in enumerate(positions(m)))
    calls = [pc for pc, w in enumerate(m.code) if listing(m)[pc].startswith("CALL")]
    assert [pos[pc][1:] for pc in calls] == [(1, 2), (2, 0), (2, 4), (3, 4)]


def test_every_instruction_has_a_position_eof_position() -> None:
    m = module("function f() {\n return 1\n}\nx = f()")
    assert all(line >= 1 for _, line, _ in positions(m))
    assert m.debug[0].offset == 0
    # the final DONE takes the last real token's position
    assert positions(m)[m.funcs[0].end - 1][1:] == (4, 6)


def test_file_names_are_canonical(tmp_path: "object") -> None:
    d = str(tmp_path)
    with open(os.path.join(d, "lib.bzz"), "w") as fh:
        fh.write("function helper() {\n  return 1 + 2\n}\n")
    with open(os.path.join(d, "main.bzz"), "w") as fh:
        fh.write(f'include "{d}/./lib.bzz"\nx = helper()\n')
    from pybuzz.compiler import compile_file_module
    m = compile_file_module(os.path.join(d, "sub", "..", "main.bzz").replace("sub" + os.sep + "..", "."))
    m.verify()
    main_path = os.path.realpath(os.path.join(d, "main.bzz"))
    lib_path = os.path.realpath(os.path.join(d, "lib.bzz"))
    assert m.files == [main_path, lib_path]
    helper = m.funcs[1]
    add_pc = [pc for pc in range(helper.start, helper.end) if decode(m.code[pc])[0] == 8][0]
    assert positions(m)[add_pc] == (lib_path, 2, 11)
    assert positions(m)[0] == (main_path, 2, 4)


def test_compile_module_of_included_positions_in_error(tmp_path: "object") -> None:
    d = str(tmp_path)
    with open(os.path.join(d, "bad.bzz"), "w") as fh:
        fh.write("x = 1\ny = = 2\n")
    from pybuzz.errors import BuzzCompileError
    with pytest.raises(BuzzCompileError) as ei:
        compile_module(f'a = 1\ninclude "{d}/bad.bzz"\n')
    e = ei.value
    assert (e.file, e.line, e.col) == (os.path.realpath(os.path.join(d, "bad.bzz")), 2, 4)
    assert str(e).splitlines()[1] == "y = = 2"
