"""Parser: precedence and shapes of upstream's grammar."""
from __future__ import annotations

import pytest

from compiler_helpers import cond, expr, parse, sexpr
from pybuzz.compiler import ast as A


@pytest.mark.parametrize("src,shape", [
    ("2 + 3 * 4", "(+ 2 (* 3 4))"),
    ("2 * 3 % 4", "(* 2 (% 3 4))"),
    ("8 / 4 % 3 * 2", "(* (/ 8 (% 4 3)) 2)"),
    ("1 + 6 & 3", "(+ 1 (& 6 3))"),
    ("1 << 3 - 1", "(- (<< 1 3) 1)"),
    ("1 << 2 & 3", "(<< 1 (& 2 3))"),
    ("1 & 2 | 3", "(| (& 1 2) 3)"),
    ("2 ^ 1 << 2", "(^ 2 (<< 1 2))"),
    ("2 ^ 2 ^ 3", "(^ 2 (^ 2 3))"),
    ("2 * 3 ^ 2", "(* 2 (^ 3 2))"),
    ("9 - 4 - 2", "(- (- 9 4) 2)"),
    ("-x ^ 2", "(- (^ x 2))"),
    ("-x << 1", "(- (<< x 1))"),
    ("-x * y", "(* (- x) y)"),
    ("-x % 2", "(% (- x) 2)"),
    ("-2 ^ 2", "(^ -2 2)"),
    ("- 2 ^ 2", "(^ -2 2)"),
    ("0 - 2 ^ 2", "(- 0 (^ 2 2))"),
    ("1 - -2", "(- 1 -2)"),
    ("-2147483648", "-2147483648"),
    ("+5", "5"),
    ("+x", "x"),
    ("-1.5", "-1.5"),
    ("- -x", "(- (- x))"),
    ("!x & y", "(& (! x) y)"),
    ("!!5", "(! (! 5))"),
    ("(1 + 2) * 3", "(* (+ 1 2) 3)"),
    ("(a == b)", "(== a b)"),
    ("(not a)", "(not a)"),
    ("nil", "nil"),
    ('"s"', '"s"'),
    ("a.b[2].c(1)(2)", "a.b[2].c(1)(2)"),
    ("f()", "f()"),
    ("t[k + 1]", "t[(+ k 1)]"),
    ("{.x = 1, .2 = 5.6, .4.5 = \"k\"}", "{\"x\"=1, 2=5.599999904632568, 4.5=\"k\"}"),
    ("{}", "{}"),
    ("{.a = {.b = 1}}", "{\"a\"={\"b\"=1}}"),
    ("function(a) { return a }", "fn#1"),
])
def test_expression_shapes(src: str, shape: str) -> None:
    assert expr(src) == shape


@pytest.mark.parametrize("src,shape", [
    ("a or b and c", "(and (or a b) c)"),
    ("not a and b", "(not (and a b))"),
    ("not not a", "(not (not a))"),
    ("a and (not b)", "(and a (not b))"),
    ("a < b and c >= d", "(and (< a b) (>= c d))"),
    ("1 + 2 == 3", "(== (+ 1 2) 3)"),
    ("t == {}", "(== t {})"),
    ("a != nil", "(!= a nil)"),
    ("x <= -1", "(<= x -1)"),
])
def test_condition_shapes(src: str, shape: str) -> None:
    assert cond(src) == shape


def test_statements_can_share_lines_and_split_anywhere() -> None:
    p = parse("a = 4 b = a * 2; log(a, \"/\", b)\nc = (a +\n     b)\nlog(c)")
    assert [type(s).__name__ for s in p.functions[0].body] == ["Assign", "Assign", "CallStmt", "Assign", "CallStmt"]


def test_else_binds_to_nearest_if() -> None:
    p = parse("if (a) if (b) x = 1 else x = 2")
    outer = p.functions[0].body[0]
    assert isinstance(outer, A.If) and outer.orelse is None
    inner = outer.then[0]
    assert isinstance(inner, A.If) and inner.orelse is not None


def test_else_if_chain() -> None:
    p = parse("if (a) { x = 1 } else if (b) { x = 2 } else { x = 3 }")
    outer = p.functions[0].body[0]
    assert isinstance(outer, A.If) and outer.orelse is not None
    assert isinstance(outer.orelse[0], A.If)


def test_bare_return_ends_at_newline() -> None:
    p = parse('function f(x) {\n  if (x) return\n  log("continues")\n}')
    body = p.functions[1].body
    assert isinstance(body[0], A.If)
    ret = body[0].then[0]
    assert isinstance(ret, A.Return) and ret.value is None
    assert isinstance(body[1], A.CallStmt)


@pytest.mark.parametrize("src", [
    "function f() { return }", "function f() { return; x = 1 }", "function f(x) { if (x) return else x = 1 }",
    "return", "x = 1 return",
])
def test_bare_return_forms(src: str) -> None:
    p = parse(src)
    rets = [s for f in p.functions for s in f.body if isinstance(s, A.Return)]
    rets += [s for f in p.functions for st in f.body if isinstance(st, A.If) for s in st.then if isinstance(s, A.Return)]
    assert rets and all(r.value is None for r in rets)


def test_return_with_value_on_same_line() -> None:
    p = parse("function f() { return not 1 }")
    ret = p.functions[1].body[0]
    assert isinstance(ret, A.Return) and ret.value is not None
    assert sexpr(ret.value, p.strings) == "(not 1)"


def test_for_header_commands() -> None:
    p = parse("for (i = 0, i < 3, i = i + 1) log(i)")
    st = p.functions[0].body[0]
    assert isinstance(st, A.For)
    assert isinstance(st.init, A.Assign) and isinstance(st.step, A.Assign)
    assert sexpr(st.cond, p.strings) == "(< i 3)"


def test_assignment_targets() -> None:
    p = parse("a.b[2].c = 5 f().x = 1")
    a, b = p.functions[0].body
    assert isinstance(a, A.Assign) and sexpr(a.target, p.strings) == "a.b[2].c"
    assert isinstance(b, A.Assign) and sexpr(b.target, p.strings) == "f().x"


def test_docstring_is_ignored() -> None:
    p = parse('function f(a) "the doc" { return a }')
    assert "the doc" not in p.strings
    assert p.functions[1].nparams == 1


def test_named_function_in_top_level_single_statement_body_is_hoisted() -> None:
    p = parse("if (0) function f() {}")
    assert [h[1] for h in p.hoist] == [1]


def test_empty_script_and_separators_only() -> None:
    assert parse("").functions[0].body == []
    assert parse("# only a comment\n;;\n").functions[0].body == []
