"""Abstract syntax tree of a Buzz program.

The parser resolves names while parsing (so that the string table is built in
source order, as upstream), so the tree already distinguishes local slots
from globals and holds string-table indices instead of names.  Every node
carries the source position used for its debug information
(docs/bytecode.md, "Debug information").
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Union

from .lexer import Pos


# ---------------------------------------------------------------- expressions

@dataclass
class Nil:
    pos: Pos


@dataclass
class Int:
    value: int
    pos: Pos


@dataclass
class Float:
    value: float  # exactly representable as float32
    pos: Pos


@dataclass
class Str:
    sid: int  # string-table index
    pos: Pos


@dataclass
class LocalVar:
    slot: int
    name: str
    pos: Pos


@dataclass
class GlobalVar:
    sid: int
    name: str
    pos: Pos


@dataclass
class Index:
    """``obj.name`` (``dot=True``, key is a :class:`Str`) or ``obj[key]``."""

    obj: "Expr"
    key: "Expr"
    pos: Pos
    dot: bool = False


@dataclass
class Call:
    callee: "Expr"
    args: list["Expr"]
    pos: Pos


@dataclass
class Unary:
    op: str  # "-", "+", "!", "not"
    operand: "Expr"
    pos: Pos


@dataclass
class Binary:
    op: str  # "+", "-", "*", "/", "%", "^", "<<", ">>", "&", "|", "==", ..., "and", "or"
    left: "Expr"
    right: "Expr"
    pos: Pos


@dataclass
class TableLit:
    """``{.k = v, ...}``: (key, value, position of the field's ``=``) per field."""

    fields: list[tuple["Expr", "Expr", Pos]]
    pos: Pos


@dataclass
class Lambda:
    func: int  # function-table index
    pos: Pos


Expr = Union[Nil, Int, Float, Str, LocalVar, GlobalVar, Index, Call, Unary, Binary, TableLit, Lambda]


# ---------------------------------------------------------------- statements

@dataclass
class Assign:
    """``target = value``; ``target`` is a LocalVar, GlobalVar or Index.

    ``preclear`` (local ``var`` declarations only): set the slot to nil before
    evaluating the initialiser, which may observe it.
    """

    target: Expr
    value: Expr
    pos: Pos
    preclear: bool = False


@dataclass
class CallStmt:
    call: Call


@dataclass
class If:
    cond: Expr
    then: list["Stmt"]
    orelse: Optional[list["Stmt"]]
    pos: Pos


@dataclass
class While:
    cond: Expr
    body: list["Stmt"]
    pos: Pos


@dataclass
class For:
    init: "Stmt"
    cond: Expr
    step: "Stmt"
    body: list["Stmt"]
    pos: Pos


@dataclass
class Return:
    value: Optional[Expr]
    pos: Pos


Stmt = Union[Assign, CallStmt, If, While, For, Return]


# ---------------------------------------------------------------- functions

@dataclass
class Function:
    """One function of the module (index 0 is the top level)."""

    index: int
    name: Optional[int]  # string index of a named function's name
    nparams: int
    ncaptured: int
    line: int
    pos: Pos
    body: list[Stmt] = field(default_factory=list)
    nslots: int = 1
    end_pos: Optional[Pos] = None  # position of the implicit return / DONE


@dataclass
class Program:
    functions: list[Function]
    strings: list[str]  # latin-1 decoded byte strings, in registration order
    hoist: list[tuple[int, int]]  # (name string index, function index)
    files: list[str]
