"""Compile errors: exact messages and positions (docs/compatibility.md BARE-RETURN, INCLUDE-WORD, EMPTY-PROGRAM, UNKNOWN-CHAR-COL, TRAILING-REF)."""
from __future__ import annotations

import pytest

from compiler_helpers import error, module
from pybuzz.compiler import compile_source
from pybuzz.compiler.parser import NESTED_FUNCTION_MESSAGE
from pybuzz.errors import BuzzCompileError

SYN = "Syntax error: "
CMP = "== != < <= > >="


@pytest.mark.parametrize("src,message,line,col", [
    ("x = a == b", f"expected identifier, found {CMP}", 1, 6),
    ("if (x < 3) or (x > 3) { }", "expected identifier, found logic and/or", 1, 11),
    ("if (a and not b) {}", "expected identifier, found logic not", 1, 10),
    ("x\ny = 1", "expected function call or assignment", 2, 0),
    ("t.y x = 1", "expected function call or assignment", 1, 4),
    ("f() = 1", "can't have a function call as lvalue", 1, 4),
    ("f(a)(b) = 2", "can't have a function call as lvalue", 1, 8),
    ("1 + 2", "expected identifier, found numeric constant", 1, 0),
    ('"s" = 1', "expected identifier, found string", 1, 0),
    ('log("a" "b")', "expected ), found string", 1, 8),
    ("t = {.x = 1 .y = 2}", "expected }, found .", 1, 12),
    ("t = {.x 1}", "expected =, found numeric constant", 1, 8),
    ("t = {x = 1}", "expected ., found identifier", 1, 5),
    ("t = {.if = 1}", "expected id or numeric constant, found if", 1, 6),
    ("t = {.nil = 1}", "expected id or numeric constant, found nil", 1, 6),
    ("t = {.-1 = 2}", "expected id or numeric constant, found + or -", 1, 6),
    ('t = {."s" = 2}', "expected id or numeric constant, found string", 1, 6),
    ("t = {.x = 1,}", "expected ., found }", 1, 12),
    ("t = {.x = a < b}", f"expected }}, found {CMP}", 1, 12),
    ("var 5", "expected identifier, found numeric constant", 1, 4),
    ("var ok = n > 3", f"expected identifier, found {CMP}", 1, 11),
    ("x = not y", "expected identifier, found logic not", 1, 4),
    ("t[a < b] = 1", f"expected ], found {CMP}", 1, 4),
    ("function f x", "expected (, found identifier", 1, 11),
    ("function (x) {}", "expected identifier, found (", 1, 9),
    ("x = function f() {}", "expected (, found identifier", 1, 13),
    ('function f() "doc" log(1)', "expected {, found identifier", 1, 19),
    ('x = function() "doc" {}', "expected {, found string", 1, 15),
    ("function f(a, 1) {}", "expected identifier, found numeric constant", 1, 14),
    ("function f(a,) {}", "expected identifier, found )", 1, 13),
    ("if x {}", "expected (, found identifier", 1, 3),
    ("while x {}", "expected (, found identifier", 1, 6),
    ("for (i = 0; i < 3; i = i + 1) {}", "expected ,, found identifier", 1, 12),
    ("for (var i = 0, i < 3, i = i + 1) {}", "expected identifier, found var", 1, 5),
    ("t.1 = 2", "expected identifier, found numeric constant", 1, 2),
    ("x = .5", "expected identifier, found .", 1, 4),
    ("else x = 1", "expected identifier, found else", 1, 0),
    ("}", "expected identifier, found }", 1, 0),
    ("{ x = 1 }", "expected identifier, found {", 1, 0),
    ("(f)(1)", "expected identifier, found (", 1, 0),
    ("x = (f)(1)", "expected identifier, found (", 1, 7),
    ("while (1) }", "expected identifier, found }", 1, 10),
    ("if (a < b < c) {}", f"expected ), found {CMP}", 1, 10),
    ("x = 3 + {}", "expected identifier, found {", 1, 8),
    ("x = {} + 1", "expected identifier, found + or -", 1, 7),
    ("x = 1 !", "expected identifier, found !", 1, 6),
    ("x = 2 % * 3", "expected identifier, found * or /", 1, 8),
    ("x = a ^ ^", "expected identifier, found ^", 1, 8),
    ("x = a << >>", "expected identifier, found << or >>", 1, 9),
    ("x = a & |", "expected identifier, found & or |", 1, 8),
    ("log(1,)", "expected identifier, found )", 1, 6),
    ("x = [1]", "expected identifier, found [", 1, 4),
    ("x = ]", "expected identifier, found ]", 1, 4),
    ("x = ,", "expected identifier, found ,", 1, 4),
    ("x = =", "expected identifier, found =", 1, 4),
    ("x = var", "expected identifier, found var", 1, 4),
    ("x = while", "expected identifier, found while", 1, 4),
    ("x = return", "expected identifier, found return", 1, 4),
    ("x = for", "expected identifier, found for", 1, 4),
    ("x = if", "expected identifier, found if", 1, 4),
    ("x = else", "expected identifier, found else", 1, 4),
    ("a and b", "expected function call or assignment", 1, 2),
    ("function f() { if (x) return else y = 1 else z = 2 }", "expected identifier, found else", 1, 40),
    ("x = 1\n  y", "expected function call or assignment", None, None),
])
def test_syntax_errors(src: str, message: str, line: int, col: int) -> None:
    e = error(src)
    assert (e.message, e.file, e.line, e.col) == (SYN + message, "<string>", line, col)


@pytest.mark.parametrize("src,message", [
    ("x", "expected function call or assignment"),       # TRAILING-REF: no crash, the normal error
    ("t.y", "expected function call or assignment"),
    ("x[1]", "expected function call or assignment"),
    ("x = 1 +", "expected identifier, found end of file"),
    ("log(1", "expected ), found end of file"),
    ("x = (1", "expected ), found end of file"),
    ("x = t[1", "expected ], found end of file"),
    ("function f() { x = 1", "expected }, found end of file"),
    ("if (1) {", "expected }, found end of file"),
    ("if (1", "expected ), found end of file"),
    ("var", "expected identifier, found end of file"),
    ("x =", "expected identifier, found end of file"),
    ("t = {.x = 1", "expected }, found end of file"),
    ("function", "expected identifier, found end of file"),
    ("if (1) x = 1 else", "expected identifier, found end of file"),
])
def test_errors_at_end_of_input_have_no_position(src: str, message: str) -> None:
    e = error(src)
    assert (e.message, e.line, e.col) == (SYN + message, None, None)
    assert str(e) == f"<string>: {SYN}{message}"


@pytest.mark.parametrize("src,char,octal,hexa,line,col", [
    ("@", "@", "100", "40", 1, 0),                 # UNKNOWN-CHAR-COL: the real column, not col - 1
    ("x = (1 + @)", "@", "100", "40", 1, 9),
    ("_x = 1", "_", "137", "5f", 1, 0),
    ("\tx = $", "$", "44", "24", 1, 5),
    ("x = 1\n  ~y", "~", "176", "7e", 2, 2),
    ("a = b ? c : d", "?", "77", "3f", 1, 6),
    ("x = `", "`", "140", "60", 1, 4),
])
def test_unknown_character(src: str, char: str, octal: str, hexa: str, line: int, col: int) -> None:
    e = error(src)
    assert e.message == f"{SYN}unknown character '{char}' (octal: {octal}; hex: {hexa})"
    assert (e.line, e.col) == (line, col)


@pytest.mark.parametrize("src,col", [('x = "abc', 4), ("x = 'abc\"", 4), ('log(1)\n y = "a\\"', 5)])
def test_unterminated_string(src: str, col: int) -> None:
    e = error(src)
    assert e.message == SYN + "string closing quote not found"
    assert e.col == col


@pytest.mark.parametrize("src,name,line,col", [
    ("function f(a) { var a }", "a", 1, 20),
    ("function f(a, a) {}", "a", 1, 14),
    ("function f() { var x var x }", "x", 1, 25),
    ("function f() { var x if (1) { var x } }", "x", 1, 34),
    ("function f(a) { return function() { var a } }", "a", 1, 40),
    ("function f() { var b = 1 return function(a) { var b } }", "b", 1, 50),
    ("function f() { var self }", "self", 1, 19),
    ("function f(self) {}", "self", 1, 11),
    ("x = function(y, y) {}", "y", 1, 16),
    ("if (1) { var x if (1) { var x } }", "x", 1, 28),
    ("while (1) { var q var q }", "q", 1, 22),
])
def test_duplicated_symbol(src: str, name: str, line: int, col: int) -> None:
    e = error(src)
    assert (e.message, e.line, e.col) == (f"Duplicated symbol '{name}'", line, col)


@pytest.mark.parametrize("src", [
    "var x var x",                                   # top level: globals, redeclaring is fine
    "function f(a) { return function(a) { return a } }",   # PARAM-SHADOW fixed: params shadow captures
    "function f() { if (1) { var a } if (1) { var a } }",  # sibling blocks
    "if (1) { var x } if (1) { var x }",
    "function f(x) {} function g(x) { var y }",
    "var self self = 1",
])
def test_not_duplicated(src: str) -> None:
    module(src)


@pytest.mark.parametrize("src,col", [
    ("function f() { function g() {} }", 15),
    ("x = function() { function g() {} }", 17),
    ("if (1) { function g() {} }", 9),
    ("while (0) { function g() {} }", 12),
])
def test_nested_named_function(src: str, col: int) -> None:
    e = error(src)
    assert (e.message, e.line, e.col) == (NESTED_FUNCTION_MESSAGE, 1, col)
    assert "lambda" in NESTED_FUNCTION_MESSAGE


def test_error_rendering_with_source_line_and_caret() -> None:
    e = error("x = 1\n\ty = (2 + @)\n")
    assert str(e) == ("<string>:2:10: Syntax error: unknown character '@' (octal: 100; hex: 40)\n"
                      "\ty = (2 + @)\n\t         ^")


def test_error_file_is_canonical_path(tmp_path: "object") -> None:
    import os
    e = error("x = )", filename=os.path.join(str(tmp_path), ".", "s.bzz"))
    assert e.file == os.path.realpath(os.path.join(str(tmp_path), "s.bzz"))


@pytest.mark.parametrize("src", ["", "\n\n", "# nothing\n", ";;;", "  \t\r\n"])
def test_empty_script_is_valid_empty_program(src: str) -> None:
    m = module(src)
    assert len(m.code) == 1 and m.funcs[0].end == 1


def test_compile_source_raises_compile_error_type() -> None:
    with pytest.raises(BuzzCompileError):
        compile_source("x = = 1")


def test_unknown_non_ascii_byte_is_shown_escaped() -> None:
    e = error("x = é")
    assert (e.message, e.col) == ("Syntax error: unknown character '\\xc3' (octal: 303; hex: c3)", 4)


def test_nul_in_string_is_rejected() -> None:
    assert error('x = "a\0b"').message == "Syntax error: string closing quote not found"
