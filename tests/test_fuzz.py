"""Fuzz and property tests of the compiler and the VM (hypothesis).

(a) random bytes and mutated valid modules are loaded into a VM: they must run
    or raise a :class:`pybuzz.BuzzError` (``BuzzBytecodeError`` for modules the
    verifier rejects) -- never crash, hang or raise anything else;
(b) random and mutated Buzz source only ever raises ``BuzzCompileError`` or a
    ``BuzzRuntimeError``;
(c) generated well-typed arithmetic expressions print exactly what a model of
    Buzz arithmetic (int32 wrap-around, float32, the reference's ``/`` and
    ``%`` rules, shift counts masked with 31) predicts;
(d) random sequences of table writes, deletions and reads agree with a model
    of the reference's table (10 buckets, insertion order, key unification,
    string identifiers), including the iteration order of ``foreach`` and
    ``clone``;
(e) ``string.sub/length/toint/tofloat/concat`` agree with a model built on the
    C library's ``strtol``/``strtof``;
(f) the six comparison operators agree with the three-way ``cmp`` over
    nil, numbers, strings and tables;
(g) float literals are rounded to the nearest float32 exactly like ``strtof``
    (no double rounding through a Python float).

The default run is short; set ``PYBUZZ_FUZZ_EXAMPLES=N`` for N examples per test.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import decimal
import math
import os
import struct
from pathlib import Path
from typing import Callable, Optional, Union

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import pybuzz
import pybuzz.compiler
from pybuzz.compiler.opcodes import OPS

pytestmark = [pytest.mark.fuzz]

EXAMPLES = int(os.environ.get("PYBUZZ_FUZZ_EXAMPLES", "400"))
#: The default run is reproducible (CI); a run with PYBUZZ_FUZZ_EXAMPLES explores new inputs.
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                derandomize="PYBUZZ_FUZZ_EXAMPLES" not in os.environ,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])

CASES_DIR = Path(__file__).resolve().parent / "lang" / "cases"
#: Corpus scripts used as fuzzing seeds.  None of them touches the file system.
SEED_CASES = ["ex07_table_keys", "ex09_capture_by_value", "ex10_self_binding", "ex12_core_functions",
              "ex13_math", "ex15_swarm_single", "ex22_closures_misc", "ex23_constructor",
              "ex24_stigmergy_single", "lib_queue", "lib_table", "rec_mutual_hoisted", "stmt_for",
              "closure_nested_transitive", "arith_modulo", "bitwise_ops", "table_negative_int_buckets",
              "string_sub", "math_rng_sequences", "scope_toplevel_block_var"]

MAGIC = b"\x89BZC"


@pytest.fixture(autouse=True)
def _in_tmp_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Whatever a mutated program does to the working directory stays in a tmp dir."""
    monkeypatch.chdir(tmp_path)


def _seed_sources() -> list[str]:
    return [(CASES_DIR / f"{name}.bzz").read_text() for name in SEED_CASES]


SEED_SOURCES = _seed_sources()
SEED_MODULES = [pybuzz.compiler.compile_source(src, filename=f"{name}.bzz")
                for name, src in zip(SEED_CASES, SEED_SOURCES)]


def _quiet(_line: str) -> None:
    """A ``log`` that drops everything (fuzzed programs print a lot)."""


def _load(x: Union[bytes, str]) -> Optional[pybuzz.BuzzError]:
    """Load ``x`` into a fresh VM with a small budget; the BuzzError raised, if any."""
    vm = pybuzz.BuzzVM(robot_id=1, log=_quiet, budget=100_000, max_depth=200,
                       memory_limit=64 << 20)
    try:
        vm.load(x)
        # a module that ran may also be called into, like a robot host does
        for name in ("init", "step"):
            try:
                vm.call(name)
            except pybuzz.BuzzRuntimeError:
                pass
    except pybuzz.BuzzError as exc:
        return exc
    finally:
        vm.close()
    return None


# ----------------------------------------------------------- module layout
def _sections(mod: bytes) -> dict[str, tuple[int, int]]:
    """Byte ranges ``name -> (start, end)`` of the sections of a valid module."""
    (nstrings, nconsts, nfuncs, nhoist, ncode, nfiles, ndebug, _flags) = struct.unpack_from("<8I", mod, 8)
    pos = 40
    out: dict[str, tuple[int, int]] = {"header": (0, 40)}
    start = pos
    for _ in range(nstrings):
        (n,) = struct.unpack_from("<I", mod, pos)
        pos += 4 + n
    out["strings"] = (start, pos)
    for name, size in (("consts", 8 * nconsts), ("funcs", 24 * nfuncs), ("hoist", 8 * nhoist),
                       ("code", 4 * ncode)):
        out[name] = (pos, pos + size)
        pos += size
    start = pos
    for _ in range(nfiles):
        (n,) = struct.unpack_from("<I", mod, pos)
        pos += 4 + n
    out["files"] = (start, pos)
    out["debug"] = (pos, pos + 16 * ndebug)
    assert pos + 16 * ndebug == len(mod)
    return out


def test_seed_modules_are_valid() -> None:
    for mod in SEED_MODULES:
        assert mod[:4] == MAGIC
        _sections(mod)
        assert _load(mod) is None


# ------------------------------------------------------------ (a) bytecode
@FUZZ
@given(st.binary(max_size=600))
def test_random_bytes_are_rejected(data: bytes) -> None:
    exc = _load(data)
    assert isinstance(exc, pybuzz.BuzzBytecodeError), repr(exc)


@FUZZ
@given(st.tuples(st.integers(0, 3), st.integers(0, 3)),
       st.lists(st.integers(0, 2 ** 32 - 1), min_size=8, max_size=8),
       st.binary(max_size=400))
def test_random_module_bodies(version: tuple[int, int], counts: list[int], body: bytes) -> None:
    """A correct magic and plausible header followed by garbage."""
    counts = [c % 12 if i != 4 else c % 64 for i, c in enumerate(counts)]  # small counts get further
    data = MAGIC + struct.pack("<HH", 1 if version[0] else version[1], 0) + struct.pack("<8I", *counts) + body
    exc = _load(data)
    assert exc is None or isinstance(exc, (pybuzz.BuzzBytecodeError, pybuzz.BuzzRuntimeError)), repr(exc)


def _check_mutant(data: bytes) -> None:
    exc = _load(bytes(data))
    assert exc is None or isinstance(exc, (pybuzz.BuzzBytecodeError, pybuzz.BuzzRuntimeError)), repr(exc)


@FUZZ
@given(st.sampled_from(range(len(SEED_MODULES))),
       st.lists(st.tuples(st.integers(0, 2 ** 31), st.integers(0, 7)), min_size=1, max_size=8))
def test_bit_flipped_modules(which: int, flips: list[tuple[int, int]]) -> None:
    data = bytearray(SEED_MODULES[which])
    for pos, bit in flips:
        data[pos % len(data)] ^= 1 << bit
    _check_mutant(data)


@FUZZ
@given(st.sampled_from(range(len(SEED_MODULES))), st.integers(0, 2 ** 31))
def test_truncated_modules(which: int, cut: int) -> None:
    data = SEED_MODULES[which]
    cut %= len(data)
    exc = _load(data[:cut])
    assert isinstance(exc, pybuzz.BuzzBytecodeError), repr(exc)


@FUZZ
@given(st.sampled_from(range(len(SEED_MODULES))), st.sampled_from(range(len(SEED_MODULES))),
       st.integers(0, 2 ** 31), st.integers(0, 2 ** 31))
def test_spliced_modules(a: int, b: int, cut_a: int, cut_b: int) -> None:
    x, y = SEED_MODULES[a], SEED_MODULES[b]
    _check_mutant(x[:cut_a % len(x)] + y[cut_b % len(y):])


@FUZZ
@given(st.sampled_from(range(len(SEED_MODULES))),
       st.lists(st.tuples(st.integers(0, 2 ** 31), st.integers(0, len(OPS) + 2),
                          st.one_of(st.integers(-4, 64), st.integers(0, 2 ** 24 - 1))),
                min_size=1, max_size=6))
def test_code_word_mutations(which: int, edits: list[tuple[int, int, int]]) -> None:
    """Replace instruction words by other (mostly well-formed) instructions."""
    data = bytearray(SEED_MODULES[which])
    start, end = _sections(bytes(data))["code"]
    nwords = (end - start) // 4
    for pos, op, arg in edits:
        word = (op & 0xFF) | ((arg & 0xFFFFFF) << 8)
        struct.pack_into("<I", data, start + 4 * (pos % nwords), word)
    _check_mutant(data)


@FUZZ
@given(st.sampled_from(range(len(SEED_MODULES))), st.sampled_from(["funcs", "hoist", "consts", "debug", "header"]),
       st.lists(st.tuples(st.integers(0, 2 ** 31), st.one_of(st.integers(0, 70), st.integers(0, 2 ** 32 - 1))),
                min_size=1, max_size=4))
def test_table_field_mutations(which: int, section: str, edits: list[tuple[int, int]]) -> None:
    """Overwrite u32 fields of the function table, hoist list, constants, debug entries or header."""
    data = bytearray(SEED_MODULES[which])
    start, end = _sections(bytes(data))[section]
    nfields = (end - start) // 4
    assume(nfields > 0)
    for pos, value in edits:
        struct.pack_into("<I", data, start + 4 * (pos % nfields), value)
    _check_mutant(data)


# -------------------------------------------------------------- (b) source
SOURCE_TOKENS = ["x", "y", "t", "f", "g", "self", "log", "size", "foreach", "map", "math", "string",
                 "swarm", "stigmergy", "neighbors", "var", "nil", "if", "else", "function", "return",
                 "for", "while", "and", "or", "not", "0", "1", "-1", "2147483647", "2.5", "0.0",
                 '"s"', "'q'", "+", "-", "*", "/", "%", "^", "<<", ">>", "&", "|", "!", "==", "!=",
                 "<", "<=", ">", ">=", "=", ".", ",", "(", ")", "[", "]", "{", "}", ";", "\n",
                 ".x", ".0", "sqrt", "concat", "create", "put", "get", "@", "#c\n", '"', "_"]


def _check_source(text: str) -> None:
    exc = _load(text + "\n")  # a trailing newline keeps load() from taking it for a path
    assert exc is None or isinstance(exc, (pybuzz.BuzzCompileError, pybuzz.BuzzRuntimeError)), repr(exc)


@FUZZ
@given(st.text(alphabet=st.characters(min_codepoint=1, max_codepoint=0x2FF), max_size=200))
def test_random_text(text: str) -> None:
    _check_source(text)


@FUZZ
@given(st.lists(st.sampled_from(SOURCE_TOKENS), max_size=60))
def test_random_token_soup(tokens: list[str]) -> None:
    _check_source(" ".join(tokens))


@FUZZ
@given(st.sampled_from(range(len(SEED_SOURCES))),
       st.lists(st.tuples(st.integers(0, 2 ** 31), st.integers(0, 3), st.sampled_from(SOURCE_TOKENS)),
                min_size=1, max_size=5))
def test_mutated_sources(which: int, edits: list[tuple[int, int, str]]) -> None:
    text = SEED_SOURCES[which]
    for pos, kind, tok in edits:
        pos %= len(text) + 1
        if kind == 0:            # delete a character
            text = text[:pos] + text[pos + 1:]
        elif kind == 1:          # insert a token
            text = text[:pos] + " " + tok + " " + text[pos:]
        elif kind == 2:          # replace a character by a token
            text = text[:pos] + tok + text[pos + 1:]
        else:                    # duplicate a slice
            text = text[:pos] + text[pos:pos + 40] + text[pos:]
    _check_source(text)


@pytest.mark.parametrize("depth", [50, 400, 3000])
def test_deep_nesting(depth: int) -> None:
    """Deeply nested expressions and blocks compile and run, or give a clean compile error."""
    _check_source("x = " + "(" * depth + "1" + ")" * depth + "\nlog(x)")
    _check_source("x = " + "-" * depth + "1\nlog(x)")
    _check_source("if (1) { " * depth + "x = 1" + " }" * depth)
    _check_source("x = " + "{.a = " * depth + "1" + "}" * depth)
    _check_source("x = 1" + " + 1" * (depth * 4) + "\nlog(x)")


# ------------------------------------------------- (c) arithmetic property
_libm = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
_libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
for _fn in ("powf", "fmodf"):
    getattr(_libm, _fn).restype = ctypes.c_float
    getattr(_libm, _fn).argtypes = [ctypes.c_float, ctypes.c_float]
_libc.strtof.restype = ctypes.c_float
_libc.strtof.argtypes = [ctypes.c_char_p, ctypes.c_void_p]

def F32(x: float) -> float:
    """``x`` rounded to float32, kept as a Python float.

    Buzz floats are float32.  Rounding the double result of ``+ - * /`` of two
    float32 values to float32 gives exactly the float32 operation's result
    (53 >= 2 * 24 + 2 bits), so the model needs no float32 library.
    """
    return ctypes.c_float(x).value


#: Model values: ``int`` for Buzz integers, ``float`` (float32-valued) for Buzz floats.
Value = Union[int, float]


class DivisionByZero(Exception):
    """The model's integer division or modulo by zero."""


class Unmodelled(Exception):
    """A NaN appeared: its sign is hardware-specific, so the example is skipped."""


def wrap(x: int) -> int:
    x &= 0xFFFFFFFF
    return x - (1 << 32) if x & 0x80000000 else x


def _f(v: Value) -> float:
    return v if isinstance(v, float) else F32(v)


def _chk(v: float) -> float:
    if math.isnan(v):
        raise Unmodelled
    return F32(v)


def _fdiv(x: float, y: float) -> float:
    """IEEE division (Python raises on a zero divisor)."""
    if y == 0:
        if x == 0 or math.isnan(x):
            return math.nan
        return math.copysign(math.inf, x) * math.copysign(1.0, y)
    return x / y


def _cmp(a: Value, b: Value) -> int:
    if isinstance(a, int) and isinstance(b, int):
        return (a > b) - (a < b)
    x, y = _f(a), _f(b)
    return 1 if x > y else (-1 if x < y else 0)


def _truthy(v: Value) -> bool:
    return not (isinstance(v, int) and v == 0)


def _binop(op: str, a: Value, b: Value) -> Value:
    both_int = isinstance(a, int) and isinstance(b, int)
    if op in ("+", "-", "*"):
        if both_int:
            return wrap(a + b if op == "+" else a - b if op == "-" else a * b)
        x, y = _f(a), _f(b)
        return _chk(x + y if op == "+" else x - y if op == "-" else x * y)
    if op == "/":
        if both_int:
            if b == 0:
                raise DivisionByZero
            q = abs(a) // abs(b)
            return wrap(q if (a < 0) == (b < 0) else -q)
        return _chk(_fdiv(_f(a), _f(b)))
    if op == "%":
        if both_int:
            if b == 0:
                raise DivisionByZero
            r = abs(a) % abs(b)
            r = -r if a < 0 else r
            return wrap(r + b) if r < 0 else r
        r = _chk(F32(_libm.fmodf(_f(a), _f(b))))
        return _chk(F32(r + _f(b))) if r < 0 else r
    if op == "^":
        return _chk(F32(_libm.powf(_f(a), _f(b))))
    if op == "&":
        return a & b
    if op == "|":
        return a | b
    if op == "<<":
        return wrap(a << (b & 31))
    if op == ">>":
        return a >> (b & 31)
    c = _cmp(a, b)
    return int({"==": c == 0, "!=": c != 0, "<": c < 0, "<=": c <= 0, ">": c > 0, ">=": c >= 0,
                "and": _truthy(a) and _truthy(b), "or": _truthy(a) or _truthy(b)}[op])


Expr = tuple  # ("lit", text, value) | ("neg", e) | ("bnot", e) | ("not", e) | ("bin", op, a, b)


def evaluate(e: Expr) -> Value:
    kind = e[0]
    if kind == "lit":
        return e[2]
    if kind == "neg":
        v = evaluate(e[1])
        return wrap(-v) if isinstance(v, int) else -v
    if kind == "bnot":
        return ~evaluate(e[1])
    if kind == "not":
        return int(not _truthy(evaluate(e[1])))
    a = evaluate(e[2])
    b = evaluate(e[3])
    return _binop(e[1], a, b)


def render(e: Expr, name_of: Optional[Callable[[Expr], str]] = None) -> str:
    kind = e[0]
    if kind == "lit":
        return name_of(e) if name_of else (f"({e[1]})" if e[1].startswith("-") else e[1])
    if kind == "neg":
        return f"(-{render(e[1], name_of)})"
    if kind == "bnot":
        return f"(!{render(e[1], name_of)})"
    if kind == "not":
        return f"(not {render(e[1], name_of)})"
    return f"({render(e[2], name_of)} {e[1]} {render(e[3], name_of)})"


def fmt(v: Value) -> str:
    """``log``'s formatting: ``%d`` for integers, C's ``%f`` of the float32 for floats."""
    if isinstance(v, int):
        return str(v)
    return "%f" % float(v)  # NaNs never get here (Unmodelled)


INT_LITS = st.one_of(st.integers(-9, 9), st.integers(-2 ** 31, 2 ** 31 - 1),
                     st.sampled_from([0, 1, -1, 31, 32, 33, -2 ** 31, 2 ** 31 - 1, 65536, 46341]))


@st.composite
def float_lits(draw: st.DrawFn) -> Expr:
    whole = draw(st.one_of(st.integers(0, 20), st.integers(0, 10 ** 9), st.sampled_from([16777216, 16777217])))
    frac = draw(st.one_of(st.just(""), st.from_regex(r"[0-9]{1,8}", fullmatch=True)))
    text = f"{whole}.{frac}"
    if draw(st.booleans()):
        text = "-" + text
    return ("lit", text, F32(_libc.strtof(text.encode(), None)))


def int_lit(v: int) -> Expr:
    return ("lit", str(v), v)


INT_OPS = ["+", "-", "*", "/", "%", "&", "|", "<<", ">>"]
NUM_OPS = ["+", "-", "*", "/", "%", "^"]
TEST_OPS = ["==", "!=", "<", "<=", ">", ">=", "and", "or"]


@st.composite
def int_expr(draw: st.DrawFn, depth: int = 3) -> Expr:
    if depth == 0 or draw(st.integers(0, 3)) == 0:
        return int_lit(draw(INT_LITS))
    choice = draw(st.integers(0, 9))
    if choice == 0:
        return ("neg", draw(int_expr(depth - 1)))
    if choice == 1:
        return ("bnot", draw(int_expr(depth - 1)))
    if choice == 2:
        return ("bin", draw(st.sampled_from(TEST_OPS)), draw(num_expr(depth - 1)), draw(num_expr(depth - 1)))
    if choice == 3:
        return ("not", draw(num_expr(depth - 1)))
    return ("bin", draw(st.sampled_from(INT_OPS)), draw(int_expr(depth - 1)), draw(int_expr(depth - 1)))


@st.composite
def num_expr(draw: st.DrawFn, depth: int = 3) -> Expr:
    if depth == 0 or draw(st.integers(0, 3)) == 0:
        return draw(st.one_of(float_lits(), INT_LITS.map(int_lit)))
    choice = draw(st.integers(0, 5))
    if choice == 0:
        return draw(int_expr(depth))
    if choice == 1:
        return ("neg", draw(num_expr(depth - 1)))
    return ("bin", draw(st.sampled_from(NUM_OPS)), draw(num_expr(depth - 1)), draw(num_expr(depth - 1)))


def _literals(e: Expr, acc: list[Expr]) -> list[Expr]:
    if e[0] == "lit":
        acc.append(e)
    else:
        for sub in e[1:]:
            if isinstance(sub, tuple):
                _literals(sub, acc)
    return acc


def _program(e: Expr) -> str:
    """The expression twice: with inline literals (foldable) and over globals (run time)."""
    lits = _literals(e, [])
    names = {id(lit): f"v{i}" for i, lit in enumerate(lits)}
    setup = "".join(f"v{i} = {lit[1]}\n" for i, lit in enumerate(lits))
    return (f"log({render(e)})\n{setup}"
            f"log({render(e, lambda lit: names[id(lit)])})\n")


def _check_expression(e: Expr) -> None:
    try:
        expected: Optional[str] = fmt(evaluate(e))
    except Unmodelled:
        assume(False)
        return
    except DivisionByZero:
        expected = None
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append, budget=100_000)
    src = _program(e)
    try:
        if expected is None:
            with pytest.raises(pybuzz.BuzzRuntimeError) as info:
                vm.load(src)
            assert info.value.message == "division by zero", src
            assert lines == [], src
        else:
            vm.load(src)
            assert lines == [expected, expected], src
    finally:
        vm.close()


@FUZZ
@given(int_expr(4))
def test_integer_expressions_match_model(e: Expr) -> None:
    _check_expression(e)


@FUZZ
@given(num_expr(4))
def test_numeric_expressions_match_model(e: Expr) -> None:
    _check_expression(e)


@pytest.mark.parametrize("text,expected", [
    ("(2147483647 + 1)", "-2147483648"), ("(-9 % -4)", "-5"), ("(-9.5 % 4)", "2.500000"),
    ("(-7 % 2.5)", "0.500000"), ("(1 << 33)", "2"), ("(16777216.0 + 1)", "16777216.000000"),
    ("(-2147483648 / -1)", "-2147483648"), ("(2 ^ 0.5)", "1.414214"), ("(0.0 and 1)", "1"),
])
def test_model_agrees_with_reference_examples(text: str, expected: str) -> None:
    """The model itself reproduces values stated in the reference (sanity of (c))."""
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append)
    try:
        vm.load(f"log{text}\n")
    finally:
        vm.close()
    assert lines == [expected]


def test_model_examples() -> None:
    """Direct checks of the Python model against the reference document."""
    lit = int_lit
    assert evaluate(("bin", "%", lit(-9), lit(4))) == 3
    assert evaluate(("bin", "%", lit(-9), lit(-4))) == -5
    assert evaluate(("bin", "/", lit(-9), lit(2))) == -4
    assert evaluate(("bin", "<<", lit(1), lit(32))) == 1
    assert evaluate(("bin", ">>", lit(-16), lit(2))) == -4
    assert fmt(evaluate(("bin", "%", ("lit", "-9.5", F32(-9.5)), lit(4)))) == "2.500000"
    assert fmt(evaluate(("bin", "^", lit(2), lit(10)))) == "1024.000000"
    assert evaluate(("bin", "==", ("lit", "2.0", F32(2.0)), lit(2))) == 1
    with pytest.raises(DivisionByZero):
        evaluate(("bin", "%", lit(1), lit(0)))


# ------------------------------------------- (d) table operations property
# A model of upstream's table order: 10 buckets visited in order,
# insertion order inside a bucket, overwrite = remove + append with the new key
# object, int and float keys with equal values are one entry, string keys are
# distinct from numbers and land in bucket (string id mod 10), where string ids
# follow the order of first appearance in the program.
TableKey = Union[int, float, str]


def _c_rem10(k: int) -> int:
    r = abs(k) % 10
    return -r if k < 0 else r


class TableModel:
    def __init__(self, string_ids: dict[str, int]) -> None:
        self.buckets: list[list[tuple[TableKey, int]]] = [[] for _ in range(10)]
        self.string_ids = string_ids

    def bucket(self, k: TableKey) -> int:
        if isinstance(k, str):
            return self.string_ids[k] % 10
        if isinstance(k, int):
            return (_c_rem10(k) & 0xFFFFFFFF) % 10
        return (int(k) & 0xFFFFFFFF) % 10  # truncation toward zero to 64 bits, low 32 bits

    @staticmethod
    def same(a: TableKey, b: TableKey) -> bool:
        if isinstance(a, str) or isinstance(b, str):
            return isinstance(a, str) and isinstance(b, str) and a == b
        if isinstance(a, int) and isinstance(b, int):
            return a == b
        return bool(_f(a) == _f(b))

    def _find(self, k: TableKey) -> tuple[list[tuple[TableKey, int]], Optional[int]]:
        entries = self.buckets[self.bucket(k)]
        for i, (key, _) in enumerate(entries):
            if self.same(key, k):
                return entries, i
        return entries, None

    def put(self, k: TableKey, v: Optional[int]) -> None:
        entries, i = self._find(k)
        if i is not None:
            del entries[i]
        if v is not None:
            entries.append((k, v))

    def get(self, k: TableKey) -> Optional[int]:
        entries, i = self._find(k)
        return None if i is None else entries[i][1]

    def items(self) -> list[tuple[TableKey, int]]:
        return [e for b in self.buckets for e in b]


def _key_text(k: tuple[str, str]) -> str:
    kind, text = k
    if kind == "s":
        return f'"{text}"'
    return f"({text})" if text.startswith("-") else text


def _key_value(k: tuple[str, str]) -> TableKey:
    kind, text = k
    if kind == "s":
        return text
    if kind == "i":
        return int(text)
    return F32(_libc.strtof(text.encode(), None))


def _key_print(k: TableKey) -> str:
    return k if isinstance(k, str) else fmt(k)


INT_KEYS = st.one_of(st.integers(-25, 25), st.integers(-2 ** 31, 2 ** 31 - 1)).map(lambda i: ("i", str(i)))
FLOAT_KEYS = st.one_of(
    st.integers(-25, 25).map(lambda i: ("f", f"{i}.0")),
    st.tuples(st.integers(-30, 30), st.sampled_from(["5", "25", "75", "1"])).map(lambda p: ("f", f"{p[0]}.{p[1]}")),
    st.sampled_from(["10000000000.0", "-10000000000.0", "2147483648.0", "-2147483648.0", "3000000000.5",
                     "0.0", "-0.0", "16777217.0"]).map(lambda t: ("f", t)))
STR_KEYS = st.integers(0, 14).map(lambda i: ("s", f"s{i}"))
KEYS = st.one_of(INT_KEYS, FLOAT_KEYS, STR_KEYS)
TABLE_OPS = st.lists(st.tuples(st.sampled_from(["put", "put", "put", "del", "get"]), KEYS,
                               st.integers(-1000, 1000)), min_size=1, max_size=40)


@FUZZ
@given(TABLE_OPS)
def test_table_operations_match_model(ops: list[tuple[str, tuple[str, str], int]]) -> None:
    strings: dict[str, int] = {}

    def reg(*texts: str) -> None:
        for s in texts:
            strings.setdefault(s, len(strings))

    lines_src: list[str] = ["t = {}"]
    reg("t")
    for op, key, val in ops:
        if op == "get":
            reg("log", "t")
            lines_src.append(f"log(t[{_key_text(key)}])")
        else:
            reg("t")
            lines_src.append(f"t[{_key_text(key)}] = {val if op == 'put' else 'nil'}")
        if key[0] == "s":
            reg(key[1])
    lines_src.append("log(size(t))")
    lines_src.append('foreach(t, function(k, v) { log(k, "=", v) })')
    lines_src.append('foreach(clone(t), function(k, v) { log(k, "=", v) })')
    reg("log", "size", "t", "foreach", "t", "log", "=", "foreach", "clone", "t")

    model = TableModel(strings)
    expected: list[str] = []
    for op, key, val in ops:
        k = _key_value(key)
        if op == "get":
            got = model.get(k)
            expected.append("[nil]" if got is None else str(got))
        else:
            model.put(k, val if op == "put" else None)
    items = model.items()
    expected.append(str(len(items)))
    listing = [f"{_key_print(k)}={v}" for k, v in items]
    expected += listing + listing

    src = "\n".join(lines_src) + "\n"
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append, budget=1_000_000)
    try:
        vm.load(src)
    finally:
        vm.close()
    assert lines == expected, src


# --------------------------------------------------- (e) string functions
_libc.strtol.restype = ctypes.c_long
_libc.strtol.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_char_p), ctypes.c_int]
_libc.strtof.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_char_p)]


def _c_parse(fn: Callable[..., object], text: str, *extra: int) -> Optional[object]:
    """``fn(text, &end, ...)``; None when nothing was parsed (end == text)."""
    buf = ctypes.create_string_buffer(text.encode())
    end = ctypes.c_char_p()
    value = fn(buf, ctypes.byref(end), *extra)
    consumed = ctypes.cast(end, ctypes.c_void_p).value - ctypes.addressof(buf)  # type: ignore[operator]
    return None if consumed == 0 else value


def _fmt_any(v: object) -> str:
    if v is None:
        return "[nil]"
    if isinstance(v, str):
        return v
    if isinstance(v, float) and math.isnan(v):
        return "-nan" if math.copysign(1.0, v) < 0 else "nan"
    return fmt(v)  # type: ignore[arg-type]


def _sub_model(s: str, n: int, m: Optional[int]) -> Optional[str]:
    if m is None:
        return None if n < 0 or n >= len(s) else s[n:]
    if n < 0 or n >= len(s) or m < n:
        return None
    return s[n:min(m, len(s))]


STRING_CHARS = st.sampled_from(list("0123456789 +-.eExXaAfinNtyb\t,;_%#'"))
STRING_OPS = st.lists(st.tuples(st.text(STRING_CHARS, max_size=12), st.integers(-3, 14),
                                st.one_of(st.none(), st.integers(-3, 16))), min_size=1, max_size=12)


@FUZZ
@given(STRING_OPS)
def test_string_functions_match_c_library(items: list[tuple[str, int, Optional[int]]]) -> None:
    src: list[str] = []
    expected: list[str] = []
    for text, n, m in items:
        lit = f'"{text}"'
        sub_call = f"string.sub({lit}, {n})" if m is None else f"string.sub({lit}, {n}, {m})"
        src.append(f'log({sub_call}, "|", string.length({lit}), "|", string.toint({lit}), "|", '
                   f'string.tofloat({lit}), "|", string.concat({lit}, {lit}, "!"))')
        toint = _c_parse(_libc.strtol, text, 10)
        tofloat = _c_parse(_libc.strtof, text)
        expected.append("|".join([
            _fmt_any(_sub_model(text, n, m)), str(len(text)),
            _fmt_any(None if toint is None else wrap(int(toint))),  # type: ignore[call-overload]
            _fmt_any(None if tofloat is None else F32(tofloat)),   # type: ignore[arg-type]
            text + text + "!"]))
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append, budget=1_000_000)
    try:
        vm.load("\n".join(src) + "\n")
    finally:
        vm.close()
    assert lines == expected, "\n".join(src)


# ------------------------------------------------------ (f) comparisons
# upstream's cmp: nil smallest; numbers numerically (mixed via float32);
# strings byte-wise; a string against a number through the number's %d / %f
# text; a table greater than every other non-nil value.
Operand = tuple  # ("nil",) | ("int", v) | ("float", text, f32) | ("str", s) | ("table",)


def _num_text(o: Operand) -> str:
    return str(o[1]) if o[0] == "int" else "%f" % float(o[2])


def _sign(x: int) -> int:
    return (x > 0) - (x < 0)


def _cmp_model(a: Operand, b: Operand) -> int:
    ka, kb = a[0], b[0]
    if ka == "nil" or kb == "nil":
        return 0 if ka == kb else (-1 if ka == "nil" else 1)
    if ka == "table" and kb == "table":
        return 1  # two distinct table literals: unequal (their order is by address)
    if ka == "table" or kb == "table":
        return 1 if ka == "table" else -1
    if ka == "str" or kb == "str":
        x = a[1] if ka == "str" else _num_text(a)
        y = b[1] if kb == "str" else _num_text(b)
        xb, yb = x.encode(), y.encode()
        return _sign((xb > yb) - (xb < yb))
    va = a[1] if ka == "int" else a[2]
    vb = b[1] if kb == "int" else b[2]
    return _cmp(va, vb)


def _operand_text(o: Operand) -> str:
    if o[0] == "nil":
        return "nil"
    if o[0] == "table":
        return "{}"
    if o[0] == "str":
        return f'"{o[1]}"'
    text = str(o[1]) if o[0] == "int" else o[1]
    return f"({text})" if text.startswith("-") else text


OPERANDS = st.one_of(
    st.just(("nil",)), st.just(("table",)),
    st.one_of(st.integers(-20, 20), st.integers(-2 ** 31, 2 ** 31 - 1)).map(lambda i: ("int", i)),
    float_lits().map(lambda e: ("float", e[1], e[2])),
    st.text(st.sampled_from(list("0123456789.-aZ ")), max_size=6).map(lambda s: ("str", s)),
    st.sampled_from(["7", "7.000000", "10", "9", "-1", "2.500000", "0"]).map(lambda s: ("str", s)))
CMP_OPS = {"==": lambda c: c == 0, "!=": lambda c: c != 0, "<": lambda c: c < 0,
           "<=": lambda c: c <= 0, ">": lambda c: c > 0, ">=": lambda c: c >= 0}


@FUZZ
@given(st.lists(st.tuples(OPERANDS, st.sampled_from(sorted(CMP_OPS)), OPERANDS), min_size=1, max_size=20))
def test_comparisons_match_model(triples: list[tuple[Operand, str, Operand]]) -> None:
    src: list[str] = []
    expected: list[str] = []
    for a, op, b in triples:
        if a[0] == "table" and b[0] == "table":
            op = "==" if op in ("==", "<", "<=") else "!="  # two distinct tables: order is by address
        src.append(f"log(({_operand_text(a)} {op} {_operand_text(b)}))")
        expected.append(str(int(CMP_OPS[op](_cmp_model(a, b)))))
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append, budget=1_000_000)
    try:
        vm.load("\n".join(src) + "\n")
    finally:
        vm.close()
    assert lines == expected, "\n".join(src)


# ---------------------------------------------- (g) float literal rounding
def _decimal_text(d: "decimal.Decimal") -> str:
    text = format(d, "f")
    return text if "." in text else text + ".0"


@st.composite
def float_literal_texts(draw: st.DrawFn) -> str:
    """Decimal literals exactly at, just below or just above the midpoint of two float32 values."""
    bits = draw(st.integers(0x00800000, 0x7F7FFFFE))  # positive normal floats below FLT_MAX
    a = struct.unpack("<f", struct.pack("<I", bits))[0]
    b = struct.unpack("<f", struct.pack("<I", bits + 1))[0]  # the next float32 up
    with decimal.localcontext() as ctx:
        ctx.prec = 200
        mid = (decimal.Decimal(float(a)) + decimal.Decimal(float(b))) / 2
        shift = draw(st.sampled_from([0, 1, -1]))
        mid += shift * mid * decimal.Decimal(10) ** -30
        return _decimal_text(mid) if draw(st.booleans()) else _decimal_text(decimal.Decimal(float(a)))


@FUZZ
@given(st.lists(float_literal_texts(), min_size=1, max_size=10))
def test_float_literals_round_like_strtof(texts: list[str]) -> None:
    """1.6: a float literal is the nearest float32 (correct rounding, no double rounding)."""
    src = "".join(f"log({t}, \" \", -{t}, \" \", {t} == {t})\n" for t in texts)
    expected = []
    for t in texts:
        v = F32(_libc.strtof(t.encode(), None))
        expected.append(f"{fmt(v)} {fmt(-v)} 1")
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append, budget=1_000_000)
    try:
        vm.load(src)
    finally:
        vm.close()
    assert lines == expected, src


# ------------------------------------- (h) random well-formed programs
# Grammar-based generation reaches much deeper into the VM than token soup:
# the programs always compile, and then must run or stop with a runtime error
# (type errors, missing functions, budget...), identically from source and
# from bytecode.
NAMES = ["a", "b", "t", "f", "s", "self"]
BUILTIN_CALLS = ["size", "type", "int", "float", "clone", "isnil", "isint", "istable", "math.abs",
                 "math.sqrt", "math.min", "math.max", "math.floor", "string.length", "string.concat",
                 "string.sub", "string.tostring", "string.toint", "foreach", "map", "reduce", "filter",
                 "math.rng.uniform", "neighbors.count", "swarm.create", "stigmergy.create"]


def _gen_expr(draw: st.DrawFn, depth: int) -> str:
    if depth <= 0:
        return draw(st.one_of(st.sampled_from(NAMES + ["nil", "0", "1", "-3", "2.5", '"x"', '"7"', "({})"]),
                              st.integers(-100, 100).map(str)))
    kind = draw(st.integers(0, 9))
    sub = lambda: _gen_expr(draw, depth - 1)  # noqa: E731
    if kind <= 2:
        return f"({sub()} {draw(st.sampled_from(['+', '-', '*', '/', '%', '^', '&', '|', '<<', '>>']))} {sub()})"
    if kind == 3:
        return f"({sub()} {draw(st.sampled_from(['==', '!=', '<', '>=', 'and', 'or']))} {sub()})"
    if kind == 4:
        return f"{draw(st.sampled_from(BUILTIN_CALLS))}({', '.join(sub() for _ in range(draw(st.integers(0, 3))))})"
    if kind == 5:
        return f"({{.k = {sub()}, .2 = {sub()}, .m = function(x) {{ return {sub()} }}}})"
    if kind == 6:
        return f"{draw(st.sampled_from(['t', 'a', 'f']))}{draw(st.sampled_from(['.k', '[2]', '.m(1)', '[a]', '(b)']))}"
    if kind == 7:
        return f"function(a, b) {{ {_gen_block(draw, depth - 1)} return {sub()} }}"
    if kind == 8:
        return f"(-{sub()})"
    return f"(not {sub()})"


def _gen_stmt(draw: st.DrawFn, depth: int) -> str:
    kind = draw(st.integers(0, 7))
    e = lambda: _gen_expr(draw, depth)  # noqa: E731
    if kind <= 2:
        return f"{draw(st.sampled_from(NAMES[:-1] + ['t.k', 't[a]', 'a.m']))} = {e()}"
    if kind == 3:
        return f"if ({e()}) {{ {_gen_block(draw, depth - 1)} }} else {{ {_gen_block(draw, depth - 1)} }}"
    if kind == 4:
        return f"for (i = 0, i < {draw(st.integers(0, 4))}, i = i + 1) {{ {_gen_block(draw, depth - 1)} }}"
    if kind == 5:
        return f"log({e()})"
    if kind == 6:
        return f"foreach({e()}, function(k, v) {{ {_gen_block(draw, depth - 1)} }})"
    return f"{draw(st.sampled_from(['f', 't.m', 'a.m']))}({e()})"


def _gen_block(draw: st.DrawFn, depth: int) -> str:
    if depth <= 0:
        return ""
    return " ".join(_gen_stmt(draw, depth) for _ in range(draw(st.integers(0, 3))))


@st.composite
def programs(draw: st.DrawFn) -> str:
    head = "a = 1 b = 2 t = {.k = 3} s = \"str\"\nfunction f(x) { return x }\n"
    body = "\n".join(_gen_stmt(draw, 3) for _ in range(draw(st.integers(1, 8))))
    return head + body + "\n"


@FUZZ
@given(programs())
@pytest.mark.slow
def test_random_programs(src: str) -> None:
    runs = []
    for load_bytes in (False, True):
        lines: list[str] = []
        vm = pybuzz.BuzzVM(robot_id=1, log=lines.append, budget=200_000, max_depth=200,
                           memory_limit=64 << 20)
        err: Optional[str] = None
        try:
            vm.load(pybuzz.compiler.compile_source(src) if load_bytes else src)
        except pybuzz.BuzzRuntimeError as exc:
            err = exc.message
        finally:
            vm.close()
        runs.append((lines, err))
    assert runs[0] == runs[1], src
