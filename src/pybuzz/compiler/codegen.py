"""Code generation: resolved AST -> :class:`~pybuzz.compiler.bytecode.Module`.

Instruction shapes (docs/bytecode.md; upstream's code shapes adapted to this VM):

* ``if``: cond; JUMPZ else; then; [JUMP end; else: orelse]; end
* ``while``: top: cond; JUMPZ end; body; JUMP top; end
* ``for (i, c, s) b``: i; top: c; JUMPZ end; b; s; JUMP top; end
* ``and``/``or`` evaluate both sides (LAND/LOR); ``not`` is LNOT
* calls: callee; args; CALL n (no receiver placeholder); statements POP the result
* table literals: PUSHT, then key; value; TLIT per field
* ``t.f = v``: t; PUSHS f; v; TPUT
* top-level ``return`` is DONE; functions end with RET0, the top level with DONE

Every instruction gets a source position (never "null", defect EOF-POSITION fixed);
a debug entry is written whenever the position changes.
"""
from __future__ import annotations

from typing import Optional

from ..errors import BuzzCompileError
from . import ast as A
from .bytecode import NO_NAME, Const, DebugEntry, FuncInfo, Module, max_stack
from .lexer import Pos
from .opcodes import ARG_MAX, IMM_MAX, IMM_MIN, Op, encode

_BINOPS: dict[str, Op] = {
    "+": Op.ADD, "-": Op.SUB, "*": Op.MUL, "/": Op.DIV, "%": Op.MOD, "^": Op.POW,
    "<<": Op.SHL, ">>": Op.SHR, "&": Op.BAND, "|": Op.BOR,
    "==": Op.EQ, "!=": Op.NEQ, "<": Op.LT, "<=": Op.LTE, ">": Op.GT, ">=": Op.GTE,
    "and": Op.LAND, "or": Op.LOR,
}
_UNOPS: dict[str, Op] = {"-": Op.UNM, "!": Op.BNOT, "not": Op.LNOT}
_JUMPS = (Op.JUMP, Op.JUMPZ, Op.JUMPNZ)


class _FuncGen:
    """Instructions of one function, with symbolic labels."""

    def __init__(self, cg: "CodeGen", fn: A.Function) -> None:
        self.cg = cg
        self.fn = fn
        self.is_main = fn.index == 0
        self.ops: list[tuple[Op, int, Pos]] = []
        self.labels: list[int] = []

    def emit(self, op: Op, arg: int, pos: Pos) -> None:
        self.ops.append((op, arg, pos))

    def new_label(self) -> int:
        self.labels.append(-1)
        return len(self.labels) - 1

    def mark(self, label: int) -> None:
        self.labels[label] = len(self.ops)

    # ------------------------------------------------------------ expressions

    def expr(self, e: A.Expr) -> None:
        t = type(e)
        if t is A.GlobalVar:
            self.emit(Op.GLOAD, e.sid, e.pos)  # type: ignore[union-attr]
        elif t is A.LocalVar:
            self.emit(Op.LLOAD, e.slot, e.pos)  # type: ignore[union-attr]
        elif t is A.Int:
            v = e.value  # type: ignore[union-attr]
            if IMM_MIN <= v <= IMM_MAX:
                self.emit(Op.PUSHI, v, e.pos)
            else:
                self.emit(Op.PUSHK, self.cg.const(Const.int(v)), e.pos)
        elif t is A.Float:
            self.emit(Op.PUSHK, self.cg.const(Const.float(e.value)), e.pos)  # type: ignore[union-attr]
        elif t is A.Str:
            self.emit(Op.PUSHS, e.sid, e.pos)  # type: ignore[union-attr]
        elif t is A.Nil:
            self.emit(Op.PUSHNIL, 0, e.pos)
        elif t is A.Binary:
            assert isinstance(e, A.Binary)
            self.expr(e.left)
            self.expr(e.right)
            self.emit(_BINOPS[e.op], 0, e.pos)
        elif t is A.Unary:
            assert isinstance(e, A.Unary)
            self.expr(e.operand)
            op = _UNOPS.get(e.op)
            if op is not None:
                self.emit(op, 0, e.pos)
        elif t is A.Index:
            assert isinstance(e, A.Index)
            self.expr(e.obj)
            self.expr(e.key)
            self.emit(Op.TGET, 0, e.pos)
        elif t is A.Call:
            assert isinstance(e, A.Call)
            self.expr(e.callee)
            for a in e.args:
                self.expr(a)
            self.emit(Op.CALL, len(e.args), e.pos)
        elif t is A.TableLit:
            assert isinstance(e, A.TableLit)
            self.emit(Op.PUSHT, 0, e.pos)
            for k, v, p in e.fields:
                self.expr(k)
                self.expr(v)
                self.emit(Op.TLIT, 0, p)
        elif t is A.Lambda:
            self.emit(Op.CLOSURE, e.func, e.pos)  # type: ignore[union-attr]
        else:  # pragma: no cover - the parser builds nothing else
            raise TypeError(f"unknown expression node {e!r}")

    # ------------------------------------------------------------ statements

    def block(self, stmts: list[A.Stmt]) -> None:
        for s in stmts:
            self.stmt(s)

    def stmt(self, s: A.Stmt) -> None:
        t = type(s)
        if t is A.Assign:
            assert isinstance(s, A.Assign)
            tgt = s.target
            if isinstance(tgt, A.LocalVar):
                if s.preclear:
                    self.emit(Op.PUSHNIL, 0, tgt.pos)
                    self.emit(Op.LSTORE, tgt.slot, tgt.pos)
                self.expr(s.value)
                self.emit(Op.LSTORE, tgt.slot, s.pos)
            elif isinstance(tgt, A.GlobalVar):
                self.expr(s.value)
                self.emit(Op.GSTORE, tgt.sid, s.pos)
            else:
                assert isinstance(tgt, A.Index)
                self.expr(tgt.obj)
                self.expr(tgt.key)
                self.expr(s.value)
                self.emit(Op.TPUT, 0, s.pos)
        elif t is A.CallStmt:
            assert isinstance(s, A.CallStmt)
            self.expr(s.call)
            self.emit(Op.POP, 0, s.call.pos)
        elif t is A.If:
            assert isinstance(s, A.If)
            self.expr(s.cond)
            l_else = self.new_label()
            self.emit(Op.JUMPZ, l_else, s.pos)
            self.block(s.then)
            if s.orelse is not None:
                l_end = self.new_label()
                self.emit(Op.JUMP, l_end, s.pos)
                self.mark(l_else)
                self.block(s.orelse)
                self.mark(l_end)
            else:
                self.mark(l_else)
        elif t is A.While:
            assert isinstance(s, A.While)
            l_top = self.new_label()
            l_end = self.new_label()
            self.mark(l_top)
            self.expr(s.cond)
            self.emit(Op.JUMPZ, l_end, s.pos)
            self.block(s.body)
            self.emit(Op.JUMP, l_top, s.pos)
            self.mark(l_end)
        elif t is A.For:
            assert isinstance(s, A.For)
            self.stmt(s.init)
            l_top = self.new_label()
            l_end = self.new_label()
            self.mark(l_top)
            self.expr(s.cond)
            self.emit(Op.JUMPZ, l_end, s.pos)
            self.block(s.body)
            self.stmt(s.step)
            self.emit(Op.JUMP, l_top, s.pos)
            self.mark(l_end)
        elif t is A.Return:
            assert isinstance(s, A.Return)
            if self.is_main:
                if s.value is not None:
                    self.expr(s.value)
                    self.emit(Op.POP, 0, s.pos)
                self.emit(Op.DONE, 0, s.pos)
            elif s.value is not None:
                self.expr(s.value)
                self.emit(Op.RET1, 0, s.pos)
            else:
                self.emit(Op.RET0, 0, s.pos)
        else:  # pragma: no cover
            raise TypeError(f"unknown statement node {s!r}")

    def generate(self) -> None:
        self.block(self.fn.body)
        end = self.fn.end_pos or self.fn.pos
        self.emit(Op.DONE if self.is_main else Op.RET0, 0, end)


class CodeGen:
    """Builds a module from a parsed program."""

    def __init__(self, prog: A.Program, files: list[str]) -> None:
        self.prog = prog
        self.files = list(files)
        self.file_index = {f: i for i, f in enumerate(self.files)}
        self.consts: list[Const] = []
        self.const_index: dict[tuple[int, int], int] = {}

    def const(self, c: Const) -> int:
        key = (c.type, c.bits)
        i = self.const_index.get(key)
        if i is None:
            i = len(self.consts)
            self.const_index[key] = i
            self.consts.append(c)
        return i

    def file(self, path: str) -> int:
        i = self.file_index.get(path)
        if i is None:
            i = len(self.files)
            self.file_index[path] = i
            self.files.append(path)
        return i

    def _check_limits(self, code: list[int], funcs: list[FuncInfo], strings: list[bytes]) -> None:
        """The format's field widths (docs/bytecode.md) bound the program size."""
        too_big = (len(code) >= 1 << 24 or len(strings) > ARG_MAX + 1 or len(self.consts) > ARG_MAX + 1
                   or len(funcs) > ARG_MAX + 1
                   or any(max(f.nparams, f.ncaptured, f.nslots, f.maxstack) > 0xFFFF for f in funcs))
        if too_big:
            main = self.files[0] if self.files else None
            raise BuzzCompileError("program too large for the bytecode format", main)

    def build(self) -> Module:
        code: list[int] = []
        funcs: list[FuncInfo] = []
        debug: list[DebugEntry] = []
        last: Optional[tuple[int, int, int]] = None
        for fn in self.prog.functions:
            g = _FuncGen(self, fn)
            g.generate()
            start = len(code)
            for op, arg, pos in g.ops:
                if op in _JUMPS:
                    arg = start + g.labels[arg]
                p = (self.file(pos.file), pos.line, pos.col)
                if p != last:
                    debug.append(DebugEntry(len(code), *p))
                    last = p
                code.append(encode(op, arg))
            end = len(code)
            funcs.append(FuncInfo(
                start=start, end=end, nparams=fn.nparams, ncaptured=fn.ncaptured,
                nslots=max(fn.nslots, fn.ncaptured + fn.nparams, 1),
                maxstack=max_stack(code, start, end),
                name=NO_NAME if fn.name is None else fn.name, line=fn.line))
        strings = [s.encode("latin-1") for s in self.prog.strings]
        self._check_limits(code, funcs, strings)
        return Module(strings=strings, consts=self.consts, funcs=funcs,
                      hoist=list(self.prog.hoist), code=code, files=self.files, debug=debug)
