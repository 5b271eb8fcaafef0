"""The Buzz VM instruction table, mirrored from ``csrc/bvm/bvm_opcodes.h``.

Each instruction is one 32-bit little-endian word: the opcode in bits 0-7 and
a 24-bit argument in bits 8-31 (see ``docs/bytecode.md``).  The numbering is
the row order of the C X-macro; ``tests`` check that both tables agree.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

#: ``pop`` value meaning "argument + 1" (``CALL``: callee and its arguments).
POP_ARGC1 = -1


class Arg(enum.Enum):
    """Kind of an instruction's 24-bit argument."""

    NONE = "NONE"    #: must be 0
    IMM = "IMM"      #: signed 24-bit integer
    CONST = "CONST"  #: constant-pool index
    STR = "STR"      #: string-table index
    SLOT = "SLOT"    #: local slot
    FUNC = "FUNC"    #: function-table index
    ADDR = "ADDR"    #: absolute code word index (same function)
    ARGC = "ARGC"    #: number of call arguments


@dataclass(frozen=True)
class OpInfo:
    code: int
    name: str
    arg: Arg
    pop: int
    push: int


_TABLE = [
    ("NOP", Arg.NONE, 0, 0),
    ("DONE", Arg.NONE, 0, 0),
    ("PUSHNIL", Arg.NONE, 0, 1),
    ("PUSHI", Arg.IMM, 0, 1),
    ("PUSHK", Arg.CONST, 0, 1),
    ("PUSHS", Arg.STR, 0, 1),
    ("POP", Arg.NONE, 1, 0),
    ("DUP", Arg.NONE, 1, 2),
    ("ADD", Arg.NONE, 2, 1),
    ("SUB", Arg.NONE, 2, 1),
    ("MUL", Arg.NONE, 2, 1),
    ("DIV", Arg.NONE, 2, 1),
    ("MOD", Arg.NONE, 2, 1),
    ("POW", Arg.NONE, 2, 1),
    ("UNM", Arg.NONE, 1, 1),
    ("LAND", Arg.NONE, 2, 1),
    ("LOR", Arg.NONE, 2, 1),
    ("LNOT", Arg.NONE, 1, 1),
    ("BAND", Arg.NONE, 2, 1),
    ("BOR", Arg.NONE, 2, 1),
    ("BNOT", Arg.NONE, 1, 1),
    ("SHL", Arg.NONE, 2, 1),
    ("SHR", Arg.NONE, 2, 1),
    ("EQ", Arg.NONE, 2, 1),
    ("NEQ", Arg.NONE, 2, 1),
    ("LT", Arg.NONE, 2, 1),
    ("LTE", Arg.NONE, 2, 1),
    ("GT", Arg.NONE, 2, 1),
    ("GTE", Arg.NONE, 2, 1),
    ("GLOAD", Arg.STR, 0, 1),
    ("GSTORE", Arg.STR, 1, 0),
    ("LLOAD", Arg.SLOT, 0, 1),
    ("LSTORE", Arg.SLOT, 1, 0),
    ("PUSHT", Arg.NONE, 0, 1),
    ("TPUT", Arg.NONE, 3, 0),
    ("TLIT", Arg.NONE, 3, 1),
    ("TGET", Arg.NONE, 2, 1),
    ("CLOSURE", Arg.FUNC, 0, 1),
    ("CALL", Arg.ARGC, POP_ARGC1, 1),
    ("RET0", Arg.NONE, 0, 0),
    ("RET1", Arg.NONE, 1, 0),
    ("JUMP", Arg.ADDR, 0, 0),
    ("JUMPZ", Arg.ADDR, 1, 0),
    ("JUMPNZ", Arg.ADDR, 1, 0),
]

#: All instructions, indexed by opcode.
OPS: tuple[OpInfo, ...] = tuple(OpInfo(i, n, a, p, q) for i, (n, a, p, q) in enumerate(_TABLE))
#: Instructions by name.
BY_NAME: dict[str, OpInfo] = {o.name: o for o in OPS}


class Op(enum.IntEnum):
    """Opcode numbers (``Op.ADD`` ...)."""

    NOP = 0
    DONE = 1
    PUSHNIL = 2
    PUSHI = 3
    PUSHK = 4
    PUSHS = 5
    POP = 6
    DUP = 7
    ADD = 8
    SUB = 9
    MUL = 10
    DIV = 11
    MOD = 12
    POW = 13
    UNM = 14
    LAND = 15
    LOR = 16
    LNOT = 17
    BAND = 18
    BOR = 19
    BNOT = 20
    SHL = 21
    SHR = 22
    EQ = 23
    NEQ = 24
    LT = 25
    LTE = 26
    GT = 27
    GTE = 28
    GLOAD = 29
    GSTORE = 30
    LLOAD = 31
    LSTORE = 32
    PUSHT = 33
    TPUT = 34
    TLIT = 35
    TGET = 36
    CLOSURE = 37
    CALL = 38
    RET0 = 39
    RET1 = 40
    JUMP = 41
    JUMPZ = 42
    JUMPNZ = 43


#: Instructions after which control does not fall through.
TERMINATORS = frozenset({Op.DONE, Op.RET0, Op.RET1, Op.JUMP})
IMM_MIN = -(1 << 23)
IMM_MAX = (1 << 23) - 1
ARG_MAX = (1 << 24) - 1


def encode(op: int, arg: int = 0) -> int:
    """One instruction word (``arg`` may be negative for ``IMM``)."""
    return (op & 0xFF) | ((arg & 0xFFFFFF) << 8)


def decode(word: int) -> tuple[int, int]:
    """``(opcode, raw unsigned 24-bit argument)`` of an instruction word."""
    return word & 0xFF, (word >> 8) & 0xFFFFFF


def stack_effect(op: int, arg: int) -> tuple[int, int]:
    """``(popped, pushed)`` for an instruction."""
    info = OPS[op]
    pop = arg + 1 if info.pop == POP_ARGC1 else info.pop
    return pop, info.push
