"""Lexer: tokens, numbers, strings, escapes, comments, columns."""
from __future__ import annotations

import math

import pytest

from pybuzz.compiler.lexer import T, float_literal, int_literal, tokenize


def kinds(src: str) -> list[tuple[str, str]]:
    return [(t.kind.name, t.text) for t in tokenize(src)[:-1]]


def test_simple_tokens_and_columns() -> None:
    toks = tokenize("a = 4 b = a * 2; log(a, \"/\", b)")
    assert [(t.text, t.pos.line, t.pos.col) for t in toks[:7]] == [
        ("a", 1, 0), ("=", 1, 2), ("4", 1, 4), ("b", 1, 6), ("=", 1, 8), ("a", 1, 10), ("*", 1, 12)]
    assert toks[-1].kind is T.EOF


def test_columns_are_zero_based_tabs_count_one_and_lines_one_based() -> None:
    toks = tokenize("x\n\tyy = 1\r\n  z")
    assert [(t.text, t.pos.line, t.pos.col) for t in toks[:-1]] == [
        ("x", 1, 0), ("yy", 2, 1), ("=", 2, 4), ("1", 2, 6), ("z", 3, 2)]


def test_operators() -> None:
    assert kinds("<< >> <= >= == != < > = ! + - * / % ^ & | . , ( ) [ ] { }") == [
        ("SHIFT", "<<"), ("SHIFT", ">>"), ("CMP", "<="), ("CMP", ">="), ("CMP", "=="), ("CMP", "!="),
        ("CMP", "<"), ("CMP", ">"), ("ASSIGN", "="), ("BNOT", "!"), ("ADDSUB", "+"), ("ADDSUB", "-"),
        ("MULDIV", "*"), ("MULDIV", "/"), ("MOD", "%"), ("POW", "^"), ("BANDOR", "&"), ("BANDOR", "|"),
        ("DOT", "."), ("COMMA", ","), ("LPAREN", "("), ("RPAREN", ")"), ("LBRACKET", "["),
        ("RBRACKET", "]"), ("LBRACE", "{"), ("RBRACE", "}")]


def test_keywords_and_identifiers() -> None:
    assert kinds("var nil if else function return for while and or not true self x_1 included") == [
        ("VAR", "var"), ("NIL", "nil"), ("IF", "if"), ("ELSE", "else"), ("FUNCTION", "function"),
        ("RETURN", "return"), ("FOR", "for"), ("WHILE", "while"), ("LANDOR", "and"), ("LANDOR", "or"),
        ("LNOT", "not"), ("ID", "true"), ("ID", "self"), ("ID", "x_1"), ("ID", "included")]


def test_numbers_are_digits_and_dots() -> None:
    assert kinds("1e5 .5 1.2.5 3. 007") == [
        ("NUMBER", "1"), ("ID", "e5"), ("DOT", "."), ("NUMBER", "5"), ("NUMBER", "1.2.5"),
        ("NUMBER", "3."), ("NUMBER", "007")]


@pytest.mark.parametrize("text,neg,value", [
    ("0", False, 0), ("007", False, 7), ("2147483647", False, 2147483647),
    ("2147483648", False, -2147483648), ("4294967301", False, 5), ("4294967295", False, -1),
    ("18446744073709551615", False, -1), ("18446744073709551616", False, -1),
    ("99999999999999999999999", False, -1), ("2147483648", True, -2147483648),
    ("5", True, -5), ("0", True, 0), ("4294967301", True, -5),
])
def test_int_literal_wraps_to_32_bits(text: str, neg: bool, value: int) -> None:
    assert int_literal(text, neg) == value


@pytest.mark.parametrize("text,value", [
    ("3.", 3.0), ("0.25", 0.25), ("1.2.5", 1.2000000476837158), ("1..2", 1.0),
    ("16777217.0", 16777216.0), ("0.1", 0.10000000149011612), ("123456789.0", 123456792.0),
    ("16777219.0", 16777220.0), ("340282356779733661637539395458142568447.0", 3.4028234663852886e38),
])
def test_float_literal_rounds_to_float32(text: str, value: float) -> None:
    assert float_literal(text) == value


def test_float_literal_overflow_and_sign() -> None:
    assert float_literal("1" * 40 + ".0") == math.inf
    assert float_literal("340282366920938463463374607431768211456.0") == math.inf
    assert float_literal("2.5", True) == -2.5
    assert math.copysign(1.0, float_literal("0.0", True)) == -1.0


def test_float_literal_subnormal_and_tiny() -> None:
    assert float_literal("0." + "0" * 44 + "1") == 1.401298464324817e-45
    assert float_literal("0." + "0" * 50 + "1") == 0.0


def test_strings_both_quotes_and_escapes() -> None:
    toks = tokenize("'it\"s' \"a\\tb\" \"q\\\"q\" 'x\\\\' \"\\z\\n\"")
    assert [t.value for t in toks[:-1]] == ['it"s', "a\tb", 'q"q', "x\\", "z\n"]


def test_string_with_raw_newline_is_allowed_and_lines_continue() -> None:
    toks = tokenize('s = "a\nb" t')
    assert toks[2].value == "a\nb"
    assert (toks[3].text, toks[3].pos.line, toks[3].pos.col) == ("t", 2, 3)


def test_string_closing_rule_backslash_backslash_closes() -> None:
    toks = tokenize(r'"a\\" x')
    assert toks[0].value == "a\\"
    assert toks[1].text == "x"


def test_comments_run_to_end_of_line() -> None:
    assert kinds("a # comment \"x\" @\nb") == [("ID", "a"), ("ID", "b")]
    assert kinds('s = "#not a comment"') == [("ID", "s"), ("ASSIGN", "="), ("STRING", '"#not a comment"')]


def test_statement_end_flags() -> None:
    toks = tokenize("a b\nc;d # x\ne")
    assert [t.nl_before for t in toks] == [False, False, True, True, True, True]


def test_utf8_source_columns_count_bytes() -> None:
    toks = tokenize('s = "é" x')
    assert toks[2].value.encode("latin-1").decode("utf-8") == "é"
    assert toks[3].pos.col == 9


def test_crlf_source_positions_and_values() -> None:
    toks = tokenize('x = "a"\r\ny = 2\r\n')
    assert [(t.text, t.pos.line, t.pos.col) for t in toks[:-1]] == [
        ("x", 1, 0), ("=", 1, 2), ('"a"', 1, 4), ("y", 2, 0), ("=", 2, 2), ("2", 2, 4)]


def test_compile_restores_recursion_limit() -> None:
    import sys

    from pybuzz.compiler import compile_source
    before = sys.getrecursionlimit()
    compile_source("x = ((1))")
    assert sys.getrecursionlimit() == before
