"""Property tests: arbitrary or mutated source only ever raises BuzzCompileError.

Whatever compiles must produce a module that passes the load-time verifier
and survives a to_bytes/from_bytes round trip.
"""
from __future__ import annotations

import pytest

import contextlib
import os
import tempfile
from typing import Iterator

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pybuzz.compiler import Module, compile_module
from pybuzz.compiler.includes import STDLIB_DIR
from pybuzz.errors import BuzzCompileError

pytestmark = [pytest.mark.fuzz]

SETTINGS = settings(max_examples=300, deadline=2000, suppress_health_check=[HealthCheck.too_slow])

TOKENS = [
    "x", "y", "t", "f", "self", "log", "var", "nil", "if", "else", "function", "return", "for",
    "while", "and", "or", "not", "include", "included", "0", "1", "2.5", "1.2.3", "4294967301",
    '"s"', "'q'", '"a\\"b"', "+", "-", "*", "/", "%", "^", "<<", ">>", "&", "|", "!", "==", "!=",
    "<", "<=", ">", ">=", "=", ".", ",", "(", ")", "[", "]", "{", "}", ";", "\n", " ", "#c\n",
    '"vec2.bzz"', '"nofile.bzz"', "@", "_", "\t",
]

SAMPLES = [
    "x = 1\nfunction f(a, b) { var c = a + b return function(d) { return c * d } }\n",
    "t = {.x = 1, .2 = 5.6}\nfor (i = 0, i < 3, i = i + 1) { t[i] = -i ^ 2 }\nlog(t.x, t[2])\n",
    "if (not a and b) { var z = 3 g = function() { return z } } else while (x < 3) x = x + 1\n",
    'function g() "doc" { if (self) return self.tag return "nobody" }\nq.who = g\n',
]
for _name in sorted(os.listdir(STDLIB_DIR)):
    if _name.endswith(".bzz"):
        with open(os.path.join(STDLIB_DIR, _name)) as _fh:
            SAMPLES.append(_fh.read())


@contextlib.contextmanager
def in_empty_dir() -> Iterator[None]:
    old = os.getcwd()
    with tempfile.TemporaryDirectory() as d:
        os.chdir(d)
        try:
            yield
        finally:
            os.chdir(old)


def check(src: str) -> None:
    with in_empty_dir():
        try:
            m = compile_module(src)
        except BuzzCompileError as e:
            assert e.message
            str(e)
            return
    m.verify()
    b = m.to_bytes()
    assert Module.from_bytes(b).to_bytes() == b


@SETTINGS
@given(st.text(max_size=200))
def test_arbitrary_text(src: str) -> None:
    check(src)


@SETTINGS
@given(st.lists(st.sampled_from(TOKENS), max_size=60))
def test_token_soup(toks: list[str]) -> None:
    check(" ".join(toks))


@SETTINGS
@given(st.lists(st.sampled_from(TOKENS), max_size=60))
def test_token_soup_no_spaces(toks: list[str]) -> None:
    check("".join(toks))


@st.composite
def mutated(draw: st.DrawFn) -> str:
    src = draw(st.sampled_from(SAMPLES))
    for _ in range(draw(st.integers(1, 4))):
        if not src:
            break
        i = draw(st.integers(0, len(src) - 1))
        j = min(len(src), i + draw(st.integers(0, 8)))
        kind = draw(st.sampled_from(["delete", "insert", "replace", "duplicate"]))
        if kind == "delete":
            src = src[:i] + src[j:]
        elif kind == "insert":
            src = src[:i] + draw(st.sampled_from(TOKENS)) + src[i:]
        elif kind == "replace":
            src = src[:i] + draw(st.sampled_from(TOKENS)) + src[j:]
        else:
            src = src[:j] + src[i:j] + src[j:]
    return src


@SETTINGS
@given(mutated())
def test_mutated_programs(src: str) -> None:
    check(src)


@SETTINGS
@given(st.binary(max_size=200))
def test_arbitrary_bytes(data: bytes) -> None:
    with in_empty_dir():
        try:
            m = compile_module(data)
        except BuzzCompileError:
            return
    m.verify()


@settings(max_examples=50, deadline=5000)
@given(st.integers(1, 3000), st.sampled_from(["(", "-", "!", "not ", "{.a = ", "if (1) "]))
def test_deep_nesting_is_a_compile_error_or_compiles(depth: int, opener: str) -> None:
    check("x = " + opener * depth + "1")


def test_deep_nesting_example() -> None:
    check("x = " + "(" * 5000 + "1" + ")" * 5000)
    check("log(" + "not " * 20000 + "1)")
