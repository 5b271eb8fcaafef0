"""Module format (docs/bytecode.md): layout, round trip, verification, disassembler."""
from __future__ import annotations

import re
import struct
from pathlib import Path

import pytest

from compiler_helpers import module
from pybuzz.compiler import Module, compile_source, disassemble
from pybuzz.compiler.bytecode import Const, DebugEntry, FuncInfo
from pybuzz.compiler.opcodes import OPS, Op, encode
from pybuzz.errors import BuzzBytecodeError

REPO = Path(__file__).resolve().parents[2]
SAMPLE = ('function f(a) { return a + 1.5 }\nx = f("s")\nt = {.k = 100000000}\n'
          'g = function(b) { return b }\nif (x) { var q = 1 }\n')


def test_header_layout() -> None:
    b = compile_source(SAMPLE)
    magic, major, minor, nstr, ncon, nfun, nhoist, ncode, nfiles, ndebug, flags = \
        struct.unpack_from("<4sHHIIIIIIII", b, 0)
    m = Module.from_bytes(b)
    assert (magic, major, minor, flags) == (b"\x89BZC", 1, 0, 0)
    assert (nstr, ncon, nfun, nhoist, ncode, nfiles, ndebug) == (
        len(m.strings), len(m.consts), len(m.funcs), len(m.hoist), len(m.code), len(m.files), len(m.debug))
    # first string right after the 40-byte header: u32 length + bytes
    assert struct.unpack_from("<I", b, 40)[0] == 1 and b[44:45] == b"f"


def test_exact_bytes_of_small_module() -> None:
    b = compile_source("x = 1")
    expected = (struct.pack("<4sHHIIIIIIII", b"\x89BZC", 1, 0, 1, 0, 1, 0, 3, 1, 3, 0)
                + struct.pack("<I", 1) + b"x"
                + struct.pack("<IIHHHHII", 0, 3, 0, 1, 1, 1, 0xFFFFFFFF, 0)
                + struct.pack("<III", encode(Op.PUSHI, 1), encode(Op.GSTORE, 0), encode(Op.DONE))
                + struct.pack("<I", 8) + b"<string>"
                + struct.pack("<IIII", 0, 0, 1, 4) + struct.pack("<IIII", 1, 0, 1, 2)
                + struct.pack("<IIII", 2, 0, 1, 4))
    assert b == expected
    assert len(b) == 141


def test_round_trip() -> None:
    b = compile_source(SAMPLE)
    m = Module.from_bytes(b)
    assert m.to_bytes() == b
    m.verify()
    assert [c.value for c in m.consts] == [100000000, 1.5]  # main is generated first


def test_negative_pushi_encoding() -> None:
    m = module("x = -5")
    assert m.code[0] == (Op.PUSHI | ((-5 & 0xFFFFFF) << 8))


def test_const_nan_bits_preserved() -> None:
    m = Module(strings=[], consts=[Const(2, 0x7FC00001)], funcs=[FuncInfo(0, 1, 0, 1, 1, 0)],
               code=[encode(Op.DONE)])
    assert Module.from_bytes(m.to_bytes()).consts[0].bits == 0x7FC00001


@pytest.mark.parametrize("mutate,msg", [
    (lambda b: b[:39], "truncated module: header"),
    (lambda b: b"XBZC" + b[4:], "bad magic"),
    (lambda b: b[:4] + struct.pack("<H", 2) + b[6:], "unsupported module version 2.0"),
    (lambda b: b + b"\0", "1 trailing bytes"),
    (lambda b: b[:-1], "truncated module: debug information"),
    (lambda b: b[:50], "truncated module"),
])
def test_from_bytes_rejects_malformed(mutate: "object", msg: str) -> None:
    b = compile_source(SAMPLE)
    with pytest.raises(BuzzBytecodeError, match=re.escape(msg)):
        Module.from_bytes(mutate(b))  # type: ignore[operator]


def test_from_bytes_accepts_newer_minor() -> None:
    b = bytearray(compile_source("x = 1"))
    b[6] = 3
    assert Module.from_bytes(bytes(b)).version_minor == 3


def _tiny(code: list[int], **kw: object) -> Module:
    f = FuncInfo(0, len(code), 0, 1, 1, 4)
    m = Module(strings=[b"s"], consts=[], funcs=[f], code=code, files=["<string>"],
               debug=[DebugEntry(0, 0, 1, 0)])
    for k, v in kw.items():
        setattr(m, k, v)
    return m


@pytest.mark.parametrize("code,msg", [
    ([encode(Op.PUSHI, 1)], "control falls off the end"),
    ([encode(Op.POP), encode(Op.DONE)], "stack underflow"),
    ([encode(Op.JUMP, 5)], "jump out of the function"),
    ([encode(Op.PUSHS, 9), encode(Op.DONE)], "bad string index"),
    ([encode(Op.PUSHK, 0), encode(Op.DONE)], "bad constant index"),
    ([encode(Op.LLOAD, 1), encode(Op.DONE)], "bad slot"),
    ([encode(Op.RET0)], "return in function 0"),
    ([0x77], "unknown opcode"),
    ([encode(Op.NOP, 1), encode(Op.DONE)], "non-zero argument"),
    ([encode(Op.PUSHI, 1), encode(Op.JUMPZ, 3), encode(Op.PUSHI, 2), encode(Op.DONE)],
     "inconsistent stack depth"),
    ([encode(Op.PUSHT)] * 5 + [encode(Op.DONE)], "exceeds maxstack"),
])
def test_verify_rejects_bad_code(code: list[int], msg: str) -> None:
    with pytest.raises(BuzzBytecodeError, match=msg):
        _tiny(code).verify()


def test_verify_rejects_duplicate_strings_and_bad_debug() -> None:
    with pytest.raises(BuzzBytecodeError, match="duplicate string"):
        _tiny([encode(Op.DONE)], strings=[b"a", b"a"]).verify()
    with pytest.raises(BuzzBytecodeError, match="bad debug entry"):
        _tiny([encode(Op.DONE)], debug=[DebugEntry(0, 1, 1, 0)]).verify()
    with pytest.raises(BuzzBytecodeError, match="NUL"):
        _tiny([encode(Op.DONE)], strings=[b"a\0"]).verify()


def test_compiled_modules_verify() -> None:
    module(SAMPLE)


def test_disassembler_output() -> None:
    text = disassemble(compile_source('function f(a) { return a + 1.5 }\nx = f("s")\n'))
    assert text == '''; module version 1.0: 3 strings, 1 constants, 2 functions, 10 words
; strings
;      0 "f"
;      1 "x"
;      2 "s"
; constants
;      0 float 1.5
; hoist
;   "f" -> function 1

function 0 <main>: words 0..4, nparams=0 ncaptured=1 nslots=1 maxstack=2 line=0
       0  GLOAD    0 "f"                         ; <string>:2:4
       1  PUSHS    2 "s"                         ; <string>:2:6
       2  CALL     1                             ; <string>:2:4
       3  GSTORE   1 "x"                         ; <string>:2:2
       4  DONE                                   ; <string>:2:9

function 1 f: words 5..9, nparams=1 ncaptured=1 nslots=2 maxstack=2 line=1
       5  LLOAD    1                             ; <string>:1:23
       6  PUSHK    0 (float 1.5)                 ; <string>:1:27
       7  ADD                                    ; <string>:1:25
       8  RET1                                   ; <string>:1:16
       9  RET0                                   ; <string>:1:31
'''


def test_disassembler_decodes_jumps_lambdas_imm_and_escapes() -> None:
    text = disassemble(module('if (x) { g = function() { return -3 } }\nlog("a\\tb")'))
    assert "JUMPZ    -> 4" in text
    assert "CLOSURE  function 1" in text
    assert "PUSHI    -3" in text
    assert '"a\\tb"' in text
    assert "function 1 <lambda>:" in text


def test_opcode_table_matches_c_header() -> None:
    header = (REPO / "csrc" / "bvm" / "bvm_opcodes.h").read_text()
    rows = re.findall(r"X\((\w+),\s*(\w+),\s*(\w+|-?\d+),\s*(\d+)\)", header)
    rows = [r for r in rows if r[0] != "name"]
    assert [(r[0], r[1]) for r in rows] == [(o.name, o.arg.value) for o in OPS]
    pops = [-1 if r[2] == "BVM_POP_ARGC1" else int(r[2]) for r in rows]
    assert pops == [o.pop for o in OPS]
    assert [int(r[3]) for r in rows] == [o.push for o in OPS]
    assert [o.code for o in OPS] == [int(Op[o.name]) for o in OPS]


def test_program_too_large_is_a_compile_error() -> None:
    from pybuzz.errors import BuzzCompileError
    with pytest.raises(BuzzCompileError, match="program too large for the bytecode format"):
        compile_source("log(" + ",".join(["1"] * 70000) + ")")
